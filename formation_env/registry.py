"""Inner-loop controllers by name: register, make, list.

The simulator never imports a controller package. A name maps to a factory
``factory(context, **overrides) -> InnerController`` given as an object or as a
``"module:function"`` string, loaded on first use. Packages register their controllers
through the entry-point group :data:`ENTRY_POINT_GROUP` (this project's ``baselines`` does,
in ``pyproject.toml``), each entry point named after the controller::

    [project.entry-points."formation_env.controllers"]
    my-controller = "my_package.controllers:make_my_controller"

or at run time with :func:`register`. ``FormationSim(config, controller="ppc")`` and
``formation eval --policy NAME`` look names up here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Callable

ENTRY_POINT_GROUP = "formation_env.controllers"


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: its name, factory (object or ``"module:function"``) and a
    one-line description."""

    name: str
    factory: Callable[..., Any] | str
    description: str = ""

    def load(self) -> Callable[..., Any]:
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        if not module or not attr:
            raise ValueError(f"controller {self.name!r}: factory must be 'module:function'; "
                             f"got {self.factory!r}")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"controller {self.name!r}: its factory {self.factory!r} could "
                             f"not be loaded ({exc})") from exc


_REGISTRY: dict[str, ControllerSpec] = {}
_PLUGINS_LOADED = False


def register(name: str, factory: Callable[..., Any] | str, description: str = "",
             override: bool = False) -> None:
    """Register controller ``name``; an existing name raises ValueError unless ``override``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"controller name must be a non-empty string; got {name!r}")
    if not (callable(factory) or isinstance(factory, str)):
        raise ValueError(f"controller {name!r}: factory must be callable or 'module:function'")
    if name in _REGISTRY and not override:
        raise ValueError(f"controller {name!r} is already registered (override=True replaces it)")
    _REGISTRY[name] = ControllerSpec(name, factory, description)


def _load_plugins() -> None:
    """Register every entry point of :data:`ENTRY_POINT_GROUP` not registered yet (once)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = ControllerSpec(ep.name, ep.value)


def names() -> tuple[str, ...]:
    """Every registered controller name (entry points included), in registration order."""
    _load_plugins()
    return tuple(_REGISTRY)


def spec(name: str) -> ControllerSpec:
    """The :class:`ControllerSpec` of ``name``."""
    _load_plugins()
    if name not in _REGISTRY:
        known = ", ".join(_REGISTRY) or "none"
        raise ValueError(f"unknown controller {name!r}; registered: {known} (controllers "
                         f"register through the entry-point group {ENTRY_POINT_GROUP!r} of an "
                         "installed package, or formation_env.registry.register)")
    return _REGISTRY[name]


def make(name: str, context: Any, **overrides: Any) -> Any:
    """Build controller ``name`` for a ControllerContext; ``overrides`` go to its factory."""
    return spec(name).load()(context, **overrides)


__all__ = ["ENTRY_POINT_GROUP", "ControllerSpec", "make", "names", "register", "spec"]
