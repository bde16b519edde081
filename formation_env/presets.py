"""Named scenarios, and loading scenarios from YAML/JSON files.

``get_preset(name)`` returns a validated :class:`EnvConfig`; every preset's
``random_per_seed`` lists what is drawn from the episode seed. The names are the built-in
presets below and the scenarios of :mod:`formation_env.scenario_registry` (registered with
``formation_env.register_scenario`` or by an installed package's entry point in the group
``formation_env.scenarios``): every function here takes any of them. A config file is a
mapping with an optional ``preset`` (the base, any scenario name) and any sections to
override, e.g.::

    preset: obstacles
    sim: {physics_dt: 0.001, controller_dt: 0.002}
    faults: {kind: random, max_bias: 2.0}
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from formation_env import scenario_registry, yamlio
from formation_env.config import (
    EnvConfig,
    FaultConfig,
    FormationConfig,
    LeaderConfig,
    Obstacle,
    ObstacleConfig,
    SimConfig,
    _merge,
    from_dict,
    to_dict,
)

_COMMON_RANDOM = (
    "initial follower offsets (distance, bearing, heading)",
    "true mass/inertia/damping of each follower (+-20 %)",
    "disturbance phases",
    "leader speed, turn rate and phase (+-20 %)",
)


def wedge(num_followers: int, distance: float = 3.0, angle: float = math.pi / 4) -> FormationConfig:
    """Two chains behind the leader: even followers on the left, odd on the right; each
    follows the one before it on its side at bearing +-angle."""
    parents, bearings = [], []
    for k in range(num_followers):
        parents.append(0 if k < 2 else k - 1)  # robot k - 1 is follower k - 2, same side
        bearings.append(angle if k % 2 == 0 else -angle)
    return FormationConfig(
        parents=tuple(parents), distance=(distance,) * num_followers, bearing=tuple(bearings)
    )


def chain(num_followers: int, distance: float = 3.0) -> FormationConfig:
    """Each follower directly behind the previous one (bearing 0)."""
    return FormationConfig(
        parents=tuple(range(num_followers)),
        distance=(distance,) * num_followers,
        bearing=(0.0,) * num_followers,
    )


def _default() -> EnvConfig:
    return EnvConfig(
        name="default",
        description="3 followers (tree leader->0, leader->1, 0->2), paper-like intermittent "
        "faults, disturbance, parameter uncertainty, no obstacles",
        random_per_seed=_COMMON_RANDOM,
    )


def _obstacles() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "obstacles",
            "description": "default, 40 s, plus one obstacle (r = 0.5 m) on the "
            "path of follower 0 (slot there at 12-14 s) and one on "
            "follower 1's (24-26 s), 1 m outboard of the slot centre",
            "obstacles": ObstacleConfig(
                on_paths=(0, 1), encounter_time=(12.0, 14.0), stagger=12.0, lateral_offset=1.0
            ),
            "sim": SimConfig(duration=40.0),
            "random_per_seed": _COMMON_RANDOM + ("obstacle position along each path",),
        }
    )


def _faults_heavy() -> EnvConfig:
    base = _obstacles()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "faults-heavy",
            "description": "random intermittent faults (effectiveness 0.4-0.9, "
            "bias +-1.5 N m, up to 3 per wheel) plus obstacles",
            "faults": FaultConfig(kind="random"),
            "random_per_seed": base.random_per_seed
            + ("fault intervals, effectiveness and bias on every wheel",),
        }
    )


def _large() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "large",
            "description": "16 followers in a wedge (two chains at +-pi/4), "
            "paper-like faults cycled over the followers",
            "formation": wedge(16),
        }
    )


def _no_faults() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "no-faults",
            "description": "default without faults (the fault-free baseline)",
            "faults": FaultConfig(kind="none"),
        }
    )


def _dead_wheel() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "dead-wheel",
            "description": "STRESS: follower 0's right wheel dead (effectiveness 0) "
            "for the middle third; failure is expected",
            "faults": FaultConfig(kind="dead_wheel"),
        }
    )


def _obstacles_simultaneous() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "obstacles-simultaneous",
            "description": "STRESS: obstacles on the paths of followers 0 and 1 met "
            "at about the same time; both swing inboard (eq. (6)) "
            "and only tree edges are protected",
            "obstacles": ObstacleConfig(on_paths=(0, 1), encounter_time=(15.0, 18.0)),
            "random_per_seed": _COMMON_RANDOM + ("obstacle position along each path",),
        }
    )


def _obstacle_behind() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "obstacle-behind",
            "description": "STRESS: an obstacle on follower 2's slot, directly "
            "behind its leader (psi_d = 0), where eq. (6) aims at it",
            "obstacles": ObstacleConfig(on_paths=(2,), encounter_time=(15.0, 22.0)),
            "random_per_seed": _COMMON_RANDOM + ("obstacle position along the path",),
        }
    )


def _obstacle_inboard() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "obstacle-inboard",
            "description": "STRESS: an obstacle 0.6 m inboard of follower 0's slot "
            "(the slot lies outboard of it); the paper's side rule "
            "(sign of varpi) turns the follower inboard, through it",
            "obstacles": ObstacleConfig(
                on_paths=(0,), lateral_offset=-0.6, encounter_time=(15.0, 22.0)
            ),
            "random_per_seed": _COMMON_RANDOM + ("obstacle position along the path",),
        }
    )


def _formation_switch() -> EnvConfig:
    base = _default()
    f = base.formation
    return EnvConfig(
        **{
            **_fields(base),
            "name": "formation-switch",
            "description": "time-varying formation: the wedge widens to +-pi/3 "
            "and 3.5 m from t = 12 s over 5 s",
            "formation": FormationConfig(
                parents=f.parents,
                distance=f.distance,
                bearing=f.bearing,
                switch_time=12.0,
                switch_duration=5.0,
                switch_distance=(3.5, 3.5, 3.0),
                switch_bearing=(math.pi / 3, -math.pi / 3, 0.0),
            ),
            "leader": LeaderConfig(kind="straight"),
        }
    )


def _chain_4() -> EnvConfig:
    base = _default()
    return EnvConfig(
        **{
            **_fields(base),
            "name": "chain-4",
            "description": "a chain of 4 followers, each 3 m directly behind the "
            "one before (tree depth 4), paper-like faults cycled "
            "over the followers",
            "formation": chain(4),
        }
    )


def _fields(cfg: EnvConfig) -> dict[str, Any]:
    return {name: getattr(cfg, name) for name in cfg.__dataclass_fields__}


_PRESETS: dict[str, Callable[[], EnvConfig]] = {
    "default": _default,
    "obstacles": _obstacles,
    "faults-heavy": _faults_heavy,
    "large": _large,
    "no-faults": _no_faults,
    "dead-wheel": _dead_wheel,
    "obstacles-simultaneous": _obstacles_simultaneous,
    "obstacle-behind": _obstacle_behind,
    "obstacle-inboard": _obstacle_inboard,
    "formation-switch": _formation_switch,
    "chain-4": _chain_4,
}


def builtin_presets() -> dict[str, Callable[[], EnvConfig]]:
    """The built-in presets: name -> function of no arguments returning its EnvConfig."""
    return dict(_PRESETS)


def list_presets() -> dict[str, str]:
    """Built-in preset name -> one-line description (:func:`list_scenarios` adds the
    registered and entry-point scenarios)."""
    return {name: make().description for name, make in _PRESETS.items()}


def list_scenarios() -> dict[str, str]:
    """Every scenario name :func:`get_preset` takes -> its one-line description: the
    built-in presets, then the registered ones, then those of installed packages' entry
    points (one that cannot be built is a warning, and its description says so)."""
    return {row.name: row.description for row in scenario_registry.scenarios()}


def get_preset(name: str, **overrides: Any) -> EnvConfig:
    """A named scenario (a built-in preset, a registered or an entry-point scenario),
    optionally with dotted overrides (``**{"sim.physics_dt": 0.001}``)."""
    cfg = scenario_registry.build(name)
    return cfg.replace(**overrides) if overrides else cfg


def load_config(path: str | Path) -> EnvConfig:
    """Load a scenario from a ``.yaml``/``.yml``/``.json`` file (see module docstring)."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml", ".json"):
        raise ValueError(f"config file must end in .yaml, .yml or .json; got {path.name!r}")
    if path.suffix.lower() == ".json":
        data = yamlio.load_json_file(path)  # names the file; the limits of YAML files
    else:
        data = yamlio.load_file(path)  # names the file; 1e-3 is a float
    if not isinstance(data, dict):
        raise ValueError(
            f"{path}: a config file must hold a mapping (sections such as "
            f"'sim:' or 'preset:'); got {type(data).__name__}"
        )
    try:
        base_name = data.pop("preset", None)
        base = to_dict(get_preset(base_name)) if base_name else {}
        return from_dict(_merge(base, data))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def resolve(scenario: str | EnvConfig | dict | Path) -> EnvConfig:
    """A scenario name (:func:`get_preset`), a config file path, a plain dict (optionally
    with ``preset``) or an EnvConfig -> EnvConfig."""
    if isinstance(scenario, EnvConfig):
        return scenario
    if isinstance(scenario, dict):
        data = dict(scenario)
        base_name = data.pop("preset", None)
        base = to_dict(get_preset(base_name)) if base_name else {}
        return from_dict(_merge(base, data))
    text = str(scenario)
    if text in scenario_registry.scenario_names():
        return get_preset(text)
    if Path(text).suffix.lower() in (".yaml", ".yml", ".json"):
        return load_config(text)
    raise ValueError(
        f"scenario must be one of {scenario_registry.scenario_names()} or a "
        f".yaml/.json file; got {text!r} (scenarios register with "
        "formation_env.register_scenario or through the entry-point group "
        f"{scenario_registry.ENTRY_POINT_GROUP!r} of an installed package)"
    )


register_scenario = scenario_registry.register
"""Register a scenario by name (:func:`formation_env.scenario_registry.register`)."""

__all__ = [
    "builtin_presets",
    "get_preset",
    "list_presets",
    "list_scenarios",
    "load_config",
    "register_scenario",
    "resolve",
    "wedge",
    "chain",
    "Obstacle",
]
