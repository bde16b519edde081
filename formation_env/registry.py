"""Inner-loop controllers by name: register, build (make_controller), list; the one list of
controller names.

The simulator never imports a controller package. A name maps to a factory
``factory(context, **overrides) -> InnerController`` given as an object or as a
``"module:function"`` string, loaded on first use. Packages register their controllers
through the entry-point group :data:`ENTRY_POINT_GROUP` (this project's ``baselines`` does,
in ``pyproject.toml``), each entry point named after the controller::

    [project.entry-points."formation_env.controllers"]
    my-controller = "my_package.controllers:make_my_controller"

or at run time with :func:`register`. :func:`controller_names` is every name, and every
layer that takes a controller name checks it against that list: ``FormationSim(config,
controller=NAME)``, ``formation_env.make(..., controller=NAME)``, ``formation eval --policy
NAME``, a run config's ``env.controller``, sweep files, the suite's ladder. So a controller
of an installed package is usable everywhere a built-in one is (proved end to end by
``tests/env/test_controller_plugins.py`` with a real entry point).

Names come in order: those given to :func:`register` (``baselines`` registers its own at
import, in its order), then the entry points not registered that way, in the order the
installed distributions list them. A name given to :func:`register` shadows an entry point
of the same name. The entry points are read once, lazily, without importing anything
(:func:`refresh` reads them again); a factory is imported when it is first used. A
distribution whose entry points cannot be read, or an entry point that is not
``module:attribute``, is skipped with a warning naming it; a factory that cannot be
imported is a ValueError naming it when used, and a warning when described.

:func:`describe` (one name) and :func:`controllers` (all) give a name's row: its one-line
description (given to :func:`register`, else the first line of the factory's docstring)
and its default config where known (given to :func:`register`, else the factory's
``default_config`` attribute: a mapping, a dataclass instance, or a function of no
arguments returning one), plus where it was registered.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import inspect
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import metadata
from typing import Any

ENTRY_POINT_GROUP = "formation_env.controllers"


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: its name, factory (object or ``"module:function"``), a
    one-line description, its default config (a mapping of the overrides it takes with
    their defaults, or None when unknown) and where it was registered (``source``)."""

    name: str
    factory: Callable[..., Any] | str
    description: str = ""
    default_config: Mapping[str, Any] | None = None
    source: str = "register()"

    def load(self) -> Callable[..., Any]:
        """The factory (imported on first use); ValueError naming the controller otherwise."""
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        if not module or not attr:
            raise ValueError(
                f"controller {self.name!r}: factory must be 'module:function'; got {self.factory!r}"
            )
        try:
            found: Any = importlib.import_module(module)
            for part in attr.split("."):  # "module:Class.method" too
                found = getattr(found, part)
        except Exception as exc:  # an import error of any kind inside a plug-in
            raise ValueError(
                f"controller {self.name!r} ({self.source}): its factory "
                f"{self.factory!r} could not be loaded "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        if not callable(found):
            raise ValueError(
                f"controller {self.name!r} ({self.source}): its factory "
                f"{self.factory!r} is not callable"
            )
        return found


_REGISTERED: dict[str, ControllerSpec] = {}
_ENTRY_POINTS: dict[str, ControllerSpec] | None = None


def register(
    name: str,
    factory: Callable[..., Any] | str,
    description: str = "",
    override: bool = False,
    default_config: Mapping[str, Any] | None = None,
    exist_ok: bool = False,
) -> None:
    """Register controller ``name``. A name registered here before raises ValueError unless
    ``override`` (replace it) or ``exist_ok`` (keep the earlier one); an entry point of the
    same name is shadowed."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"controller name must be a non-empty string; got {name!r}")
    if not (callable(factory) or isinstance(factory, str)):
        raise ValueError(f"controller {name!r}: factory must be callable or 'module:function'")
    if name in _REGISTERED and not override:
        if exist_ok:
            return
        raise ValueError(f"controller {name!r} is already registered (override=True replaces it)")
    module = getattr(factory, "__module__", None) if callable(factory) else factory
    source = f"registered by {str(module).partition(':')[0]}" if module else "register()"
    _REGISTERED[name] = ControllerSpec(
        name, factory, description, None if default_config is None else dict(default_config), source
    )


def _distribution_name(dist: Any) -> str:
    try:
        name = dist.metadata["Name"]
    except Exception:
        name = None
    return str(name) if name else "(a distribution without a name)"


def read_entry_points(
    group: str, what: str = "controllers", who: str = "formation_env.registry"
) -> list[tuple[str, str, str]]:
    """Every entry point of ``group`` as ``(name, "module:attribute", distribution name)``,
    distribution by distribution, in the order they are installed, none imported. A
    distribution whose entry points cannot be read, or an entry point that is not
    ``module:attribute``, is skipped with a RuntimeWarning naming it (``who`` opens the
    message, ``what`` names what is skipped). The scenario registry reads its group with it."""
    found: list[tuple[str, str, str]] = []
    try:
        dists = list(metadata.distributions())
    except Exception as exc:
        warnings.warn(
            f"{who}: the installed distributions cannot be listed "
            f"({type(exc).__name__}: {exc}); no entry-point {what}",
            RuntimeWarning,
            stacklevel=4,
        )
        return found
    for dist in dists:
        label = _distribution_name(dist)
        try:
            eps = [ep for ep in dist.entry_points if ep.group == group]
        except Exception as exc:
            warnings.warn(
                f"{who}: the entry points of distribution "
                f"{label!r} cannot be read ({type(exc).__name__}: {exc}); its "
                f"{what} are skipped",
                RuntimeWarning,
                stacklevel=4,
            )
            continue
        for ep in eps:
            module, sep, attr = ep.value.partition(":")
            attr = attr.split("[")[0].strip()  # "module:attr [extra]" (legacy extras)
            if not ep.name.strip() or not sep or not module.strip() or not attr:
                warnings.warn(
                    f"{who}: entry point {ep.name!r} = "
                    f"{ep.value!r} of distribution {label!r} (group "
                    f"{group!r}) is not 'module:function'; skipped",
                    RuntimeWarning,
                    stacklevel=4,
                )
                continue
            found.append((ep.name, f"{module.strip()}:{attr}", label))
    return found


def _scan() -> dict[str, ControllerSpec]:
    """Every entry point of :data:`ENTRY_POINT_GROUP` (:func:`read_entry_points`); a name
    declared by two distributions with different factories is a warning, the first used."""
    found: dict[str, ControllerSpec] = {}
    for name, target, label in read_entry_points(ENTRY_POINT_GROUP):
        known = found.get(name)
        if known is None:
            found[name] = ControllerSpec(name, target, source=f"entry point of {label}")
        elif known.factory != target:  # the same distribution twice is no conflict
            warnings.warn(
                f"formation_env.registry: controller {name!r} is declared "
                f"by {known.source} ({known.factory}) and by distribution "
                f"{label!r} ({target}); the first is used",
                RuntimeWarning,
                stacklevel=3,
            )
    return found


def _entry_points() -> dict[str, ControllerSpec]:
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:
        _ENTRY_POINTS = _scan()
    return _ENTRY_POINTS


def refresh() -> None:
    """Read the entry points again at the next look-up (after installing a package, or
    putting one on ``sys.path``, in a running process); run-time registrations stay."""
    global _ENTRY_POINTS
    _ENTRY_POINTS = None
    importlib.invalidate_caches()


def controller_names() -> tuple[str, ...]:
    """Every registered controller name: :func:`register`'s, then the entry points'."""
    return tuple(_REGISTERED) + tuple(n for n in _entry_points() if n not in _REGISTERED)


names = controller_names
"""The same as :func:`controller_names` (its older name)."""


def unknown_message(name: Any, what: str = "controller") -> str:
    """The one-line error of an unknown controller name, listing the registered ones."""
    known = ", ".join(controller_names()) or "none"
    return (
        f"unknown {what} {name!r}; registered: {known} (controllers register through "
        f"the entry-point group {ENTRY_POINT_GROUP!r} of an installed package, or "
        "formation_env.registry.register)"
    )


def spec(name: str) -> ControllerSpec:
    """The :class:`ControllerSpec` of ``name`` as registered (nothing imported)."""
    if isinstance(name, str):
        if name in _REGISTERED:
            return _REGISTERED[name]
        if name in _entry_points():
            return _entry_points()[name]
    raise ValueError(unknown_message(name))


def _first_line(doc: str | None) -> str:
    text = inspect.cleandoc(doc or "")
    return " ".join(text.split("\n\n")[0].split()) if text else ""


def _defaults_of(value: Any) -> dict[str, Any] | None:
    if value is None:
        return None
    if callable(value) and not dataclasses.is_dataclass(value):
        value = value()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return copy.deepcopy(dict(value))
    raise TypeError(
        f"default_config must be a mapping or a dataclass instance; got {type(value).__name__}"
    )


def describe(name: str) -> ControllerSpec:
    """The row of ``name`` with its description and default config filled in (its factory
    imported for that); a factory that cannot be loaded or a default config that cannot
    be built is a warning naming the controller, and the row says so."""
    row = spec(name)
    try:
        factory = row.load()
    except ValueError as exc:
        warnings.warn(str(exc), RuntimeWarning, stacklevel=2)
        return dataclasses.replace(
            row, description=row.description or "(cannot be loaded; see the warning)"
        )
    description = row.description or _first_line(getattr(factory, "__doc__", None))
    default = copy.deepcopy(dict(row.default_config)) if row.default_config is not None else None
    if default is None:
        try:
            default = _defaults_of(getattr(factory, "default_config", None))
        except Exception as exc:
            warnings.warn(
                f"controller {name!r} ({row.source}): its default_config cannot "
                f"be built ({type(exc).__name__}: {exc})",
                RuntimeWarning,
                stacklevel=2,
            )
    return dataclasses.replace(row, description=description, default_config=default)


def controllers() -> tuple[ControllerSpec, ...]:
    """:func:`describe` of every name of :func:`controller_names`, in that order."""
    return tuple(describe(n) for n in controller_names())


def make_controller(name: str, context: Any, **overrides: Any) -> Any:
    """Build controller ``name`` for a ControllerContext; ``overrides`` go to its factory."""
    return spec(name).load()(context, **overrides)


__all__ = [
    "ENTRY_POINT_GROUP",
    "ControllerSpec",
    "controller_names",
    "controllers",
    "describe",
    "make_controller",
    "names",
    "read_entry_points",
    "refresh",
    "register",
    "spec",
    "unknown_message",
]
