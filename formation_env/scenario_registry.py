"""Scenarios by name: the built-in presets, those registered at run time and those of other
installed packages. The one list of scenario names.

A name maps to an :class:`~formation_env.config.EnvConfig` through one of:

- a built-in preset of :mod:`formation_env.presets`;
- :func:`register` (``formation_env.register_scenario``): a callable of no arguments
  returning an EnvConfig, an EnvConfig, or the path of a ``.yaml``/``.yml``/``.json``
  scenario file (read when the name is used, so its ``preset:`` base may be any name here);
- an entry point of the group :data:`ENTRY_POINT_GROUP` of an installed package, naming a
  callable that returns an EnvConfig::

      [project.entry-points."formation_env.scenarios"]
      my-scene = "my_package.scenes:my_scene"

Every layer that takes a preset name asks :func:`build` (through
``formation_env.presets.get_preset`` / ``resolve``): ``formation_env.make(name, ...)``,
``parallel_env(name)``, ``gymnasium.make(ENV_ID, scenario=name)``, a scenario file's
``preset: name``, ``formation eval --scenario name``, a run config's ``env.scenario``,
sweep files. ``formation scenarios`` lists :func:`scenarios` (description and source).

Names come in order: the built-in presets, then :func:`register`'s, then the entry points,
in the order the installed distributions list them. A name is declared once: registering a
built-in name, a name registered before (unless ``override``/``exist_ok``) or a name an entry
point declares is a ValueError naming both; an entry point whose name is declared elsewhere
too (a built-in, another distribution, :func:`register`) is a warning when the entry points
are read and a ValueError naming both whenever the name is used. The entry points are read
once, lazily, without importing anything (:func:`refresh` reads them again); a factory is
imported and called when its name is used. An entry point that is not ``module:attribute``
is skipped with a warning; one whose module does not import, whose factory raises or returns
something other than an EnvConfig is a ValueError naming the entry point and its
distribution when that name is used (listing it is a warning), the other names unaffected.

:func:`build` returns the factory's EnvConfig (validated when it was constructed) with its
``name`` set to the registered name and, if it has none, the registered description.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_env import registry
from formation_env.config import EnvConfig

ENTRY_POINT_GROUP = "formation_env.scenarios"
BUILTIN_SOURCE = "built-in preset"
FILE_SUFFIXES = (".yaml", ".yml", ".json")
_WHO = "formation_env.scenario_registry"


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: its factory (a callable returning an EnvConfig, an EnvConfig, a
    scenario file's Path, or an entry point's ``"module:attribute"`` string until used), a
    one-line description, where it was declared (``source``: ``built-in preset``,
    ``registered by <module>``, ``entry point of <distribution>``) and, for an entry point,
    its distribution."""

    name: str
    factory: Callable[[], EnvConfig] | EnvConfig | Path | str
    description: str = ""
    source: str = "register_scenario()"
    distribution: str | None = None

    @property
    def origin(self) -> str:
        """Where it was declared, for messages (the entry point and distribution, the file)."""
        if self.distribution is not None:
            return (
                f"entry point {self.name} = {self.factory!r} of distribution {self.distribution!r}"
            )
        where = self.source
        if where.startswith("registered by "):
            where = f"register_scenario in {where[len('registered by ') :]}"
        elif where == BUILTIN_SOURCE:
            where = f"the {BUILTIN_SOURCE} of formation_env"
        return f"{where}, file {self.factory}" if isinstance(self.factory, Path) else where

    def load(self) -> Callable[[], EnvConfig] | EnvConfig | Path:
        """The factory, an entry point's imported on first use; ValueError naming it."""
        if not isinstance(self.factory, str):
            return self.factory
        module, _, attr = self.factory.partition(":")
        try:
            found: Any = importlib.import_module(module)
            for part in attr.split("."):  # "module:Class.method" too
                found = getattr(found, part)
        except Exception as exc:  # an import error of any kind inside a plug-in
            raise ValueError(
                f"scenario {self.name!r} ({self.origin}): its factory could not "
                f"be loaded ({type(exc).__name__}: {exc})"
            ) from exc
        if not (callable(found) or isinstance(found, EnvConfig)):
            raise ValueError(
                f"scenario {self.name!r} ({self.origin}): {self.factory!r} is "
                f"a {type(found).__name__}, not a callable returning an EnvConfig"
            )
        return found

    def build(self) -> EnvConfig:
        """The EnvConfig the factory makes, named :attr:`name`; ValueError naming where the
        scenario was declared if it cannot be made or is not an EnvConfig."""
        made = self.load()
        try:
            if isinstance(made, Path):
                from formation_env.presets import load_config

                cfg: Any = load_config(made)
            else:
                cfg = made if isinstance(made, EnvConfig) else made()
        except Exception as exc:  # plug-in code: any failure is the scenario's
            what = "its file" if isinstance(made, Path) else "its factory"
            raise ValueError(
                f"scenario {self.name!r} ({self.origin}): {what} failed "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        if not isinstance(cfg, EnvConfig):
            raise ValueError(
                f"scenario {self.name!r} ({self.origin}): its factory returned "
                f"a value of type {type(cfg).__name__}, not an EnvConfig (make "
                "one with formation_env.get_preset(...).replace(...) or "
                "EnvConfig.from_dict)"
            )
        changes: dict[str, Any] = {}
        if cfg.name != self.name:
            changes["name"] = self.name
        if not cfg.description and self.description:
            changes["description"] = self.description
        return dataclasses.replace(cfg, **changes) if changes else cfg


_REGISTERED: dict[str, ScenarioSpec] = {}
_ENTRY_POINTS: dict[str, list[ScenarioSpec]] | None = None
_BUILDING = threading.local()  # .names: the scenarios being built in this thread


def _builtins() -> dict[str, ScenarioSpec]:
    from formation_env.presets import builtin_presets

    return {
        name: ScenarioSpec(name, make, source=BUILTIN_SOURCE)
        for name, make in builtin_presets().items()
    }


def _target(factory: Any) -> str | None:
    """``"module:qualname"`` of a callable, to recognise a registered factory that is the
    same object as an entry point's (a package registering its own scenario at import)."""
    module, qual = getattr(factory, "__module__", None), getattr(factory, "__qualname__", None)
    return f"{module}:{qual}" if module and qual else None


def _caller_module() -> str | None:
    frame = inspect.currentframe()
    try:
        outer = frame.f_back.f_back if frame is not None and frame.f_back else None
        return outer.f_globals.get("__name__") if outer is not None else None
    finally:
        del frame


def register(
    name: str,
    factory: Callable[[], EnvConfig] | EnvConfig | str | os.PathLike[str],
    description: str = "",
    override: bool = False,
    exist_ok: bool = False,
) -> None:
    """Register scenario ``name``: ``factory`` is a callable of no arguments returning an
    EnvConfig, an EnvConfig, or the path of a .yaml/.yml/.json scenario file (it must
    exist; it is read when the name is used). The name of a built-in preset or of an entry
    point, or one registered here before, is a ValueError naming both, unless ``override``
    (replace an earlier registration) or ``exist_ok`` (keep it)."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"scenario name must be a non-empty string; got {name!r}")
    if not isinstance(description, str):
        raise ValueError(
            f"scenario {name!r}: description must be a string; got {type(description).__name__}"
        )
    if isinstance(factory, (str, os.PathLike)):
        path = Path(factory).expanduser().resolve()
        if path.suffix.lower() not in FILE_SUFFIXES:
            raise ValueError(
                f"scenario {name!r}: a scenario file must end in .yaml, .yml or "
                f".json; got {str(factory)!r}"
            )
        if not path.is_file():
            raise ValueError(f"scenario {name!r}: no scenario file {str(path)!r}")
        factory = path
    elif not (callable(factory) or isinstance(factory, EnvConfig)):
        raise ValueError(
            f"scenario {name!r}: factory must be a callable returning an "
            "EnvConfig, an EnvConfig or a .yaml/.json file; got "
            f"{type(factory).__name__}"
        )
    module = _caller_module() or (
        getattr(factory, "__module__", None) if callable(factory) else None
    )
    row = ScenarioSpec(
        name, factory, description, f"registered by {module}" if module else "register_scenario()"
    )
    builtin = _builtins().get(name)
    if builtin is not None:
        raise _taken(name, builtin, row, "choose another name")
    if name in _REGISTERED and not override:
        if exist_ok:
            return
        raise _taken(name, _REGISTERED[name], row, "override=True replaces it")
    same = _target(factory) if callable(factory) else None
    for ep in _entry_points().get(name, ()):
        if ep.factory != same:
            raise _taken(name, ep, row, "choose another name")
    _REGISTERED[name] = row


def _taken(name: str, first: ScenarioSpec, row: ScenarioSpec, hint: str) -> ValueError:
    return ValueError(
        f"scenario {name!r} is already declared by {first.origin}; "
        f"{row.origin} cannot declare it too ({hint})"
    )


def unregister(name: str) -> None:
    """Forget a scenario given to :func:`register` (built-ins and entry points stay)."""
    if name not in _REGISTERED:
        raise ValueError(f"scenario {name!r} was not given to register_scenario")
    del _REGISTERED[name]


def _scan() -> dict[str, list[ScenarioSpec]]:
    """Every entry point of :data:`ENTRY_POINT_GROUP` (none imported), the declarations of
    each name; a name declared more than once is a warning naming every declaration."""
    found: dict[str, list[ScenarioSpec]] = {}
    for name, target, dist in registry.read_entry_points(ENTRY_POINT_GROUP, "scenarios", _WHO):
        decls = found.setdefault(name, [])
        if all(d.factory != target for d in decls):  # the same distribution twice is one
            decls.append(
                ScenarioSpec(name, target, source=f"entry point of {dist}", distribution=dist)
            )
    builtins = _builtins()
    for name in found:
        origins = _declarations(name, builtins, found)
        if len(origins) > 1:
            warnings.warn(f"{_WHO}: {clash_message(name, origins)}", RuntimeWarning, stacklevel=4)
    return found


def _entry_points() -> dict[str, list[ScenarioSpec]]:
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


def _declarations(
    name: str, builtins: dict[str, ScenarioSpec], eps: dict[str, list[ScenarioSpec]]
) -> list[str]:
    """Where ``name`` is declared (one entry each); more than one is a clash."""
    out = [builtins[name].origin] if name in builtins else []
    reg = _REGISTERED.get(name)
    if reg is not None:
        out.append(reg.origin)
    same = _target(reg.factory) if reg is not None and callable(reg.factory) else None
    out += [ep.origin for ep in eps.get(name, ()) if ep.factory != same]
    return out


def clash_message(name: str, origins: list[str]) -> str:
    """The one-line error of a name declared more than once, naming every declaration."""
    return (
        f"scenario {name!r} is declared by {' and by '.join(origins)}; a scenario name "
        "must be declared once (rename or uninstall one of them)"
    )


def scenario_names() -> tuple[str, ...]:
    """Every scenario name: the built-in presets', :func:`register`'s, the entry points'."""
    builtins = tuple(_builtins())
    return (
        builtins
        + tuple(n for n in _REGISTERED if n not in builtins)
        + tuple(n for n in _entry_points() if n not in builtins and n not in _REGISTERED)
    )


def unknown_message(name: Any) -> str:
    """The one-line error of an unknown scenario name, listing the known ones."""
    return (
        f"scenario must be one of {scenario_names()}; got {name!r} (scenarios register "
        "with formation_env.register_scenario or through the entry-point group "
        f"{ENTRY_POINT_GROUP!r} of an installed package)"
    )


def spec(name: str) -> ScenarioSpec:
    """The :class:`ScenarioSpec` of ``name`` (nothing imported); ValueError if ``name`` is
    unknown or declared more than once (naming every declaration)."""
    if not isinstance(name, str):
        raise ValueError(unknown_message(name))
    builtins, eps = _builtins(), _entry_points()
    origins = _declarations(name, builtins, eps)
    if len(origins) > 1:
        raise ValueError(clash_message(name, origins))
    if name in builtins:
        return builtins[name]
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in eps:
        return eps[name][0]
    raise ValueError(unknown_message(name))


def build(name: str) -> EnvConfig:
    """The validated EnvConfig of scenario ``name`` (a built-in, registered or entry-point
    one); ValueError naming the scenario and where it was declared otherwise."""
    row = spec(name)
    building: list[str] = _BUILDING.__dict__.setdefault("names", [])
    if name in building:  # e.g. a registered file whose ``preset:`` is its own name
        chain = " -> ".join([*building[building.index(name) :], name])
        raise ValueError(f"scenario {name!r} is defined in terms of itself ({chain})")
    building.append(name)
    try:
        return row.build()
    finally:
        building.pop()


def _first_line(doc: str | None) -> str:
    text = inspect.cleandoc(doc or "")
    return " ".join(text.split("\n\n")[0].split()) if text else ""


def describe(name: str) -> ScenarioSpec:
    """The row of ``name`` with its description: the one given to :func:`register`, else
    the first line of the factory's docstring, else the built config's description. A name
    declared more than once, or one that cannot be built, is a warning naming it, and the
    row says so; an unknown name is a ValueError."""
    origins = _declarations(name, _builtins(), _entry_points()) if isinstance(name, str) else []
    if len(origins) > 1:
        warnings.warn(clash_message(name, origins), RuntimeWarning, stacklevel=2)
        return ScenarioSpec(
            name, "", "(declared more than once; see the warning)", " and ".join(origins)
        )
    row = spec(name)
    if row.description:
        return row
    try:
        made = row.load()
        doc = (
            ""
            if isinstance(made, (EnvConfig, Path)) or row.source == BUILTIN_SOURCE
            else _first_line(getattr(made, "__doc__", None))
        )
        return dataclasses.replace(row, description=doc or build(name).description)
    except ValueError as exc:
        warnings.warn(str(exc), RuntimeWarning, stacklevel=2)
        return dataclasses.replace(row, description="(cannot be built; see the warning)")


def scenarios() -> tuple[ScenarioSpec, ...]:
    """:func:`describe` of every name of :func:`scenario_names`, in that order."""
    return tuple(describe(n) for n in scenario_names())


__all__ = [
    "BUILTIN_SOURCE",
    "ENTRY_POINT_GROUP",
    "FILE_SUFFIXES",
    "ScenarioSpec",
    "build",
    "clash_message",
    "describe",
    "refresh",
    "register",
    "scenario_names",
    "scenarios",
    "spec",
    "unknown_message",
    "unregister",
]
