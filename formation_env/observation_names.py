"""One name per feature of a follower's observation vector, in the layout of
:mod:`formation_env.observation` (every adapter's ``env.observation_names``).

Names, in order (``_norm``: divided by the scale :mod:`formation_env.observation` states:
the communication range D for distances, pi/2 for the desired bearing, tau_max for
torques, the offset band's maxima for reference offsets):

=====================================  ==========================================
names                                  features
=====================================  ==========================================
``distance_error`` .. ``inner_torque_  the 15 base features (index 0-14):
left_norm``                            :data:`BASE_NAMES`
``obstacle_{k}_mask``,                 per obstacle slot k < K (nearest first):
``obstacle_{k}_distance_norm``,        mask, surface distance / D, sin and cos of
``obstacle_{k}_sin_bearing``,          the bearing, radius / D
``obstacle_{k}_cos_bearing``,
``obstacle_{k}_radius_norm``
``neighbor_{j}_mask``, ...             ``observation.neighbors``: per neighbour slot
                                       j < Kn: mask, centre distance / D, sin and
                                       cos of the bearing
``reference_offset_distance_norm``,    ``reference`` mode: the current offsets;
``reference_offset_bearing_norm``      with ``reference_command = "increment"``
(``reference_target_*`` after them)    the commanded offsets after them
``controller_{name}``                  ``observation.controller_state``: the inner
                                       controller's ``feature_names`` if it has
                                       them, else ``controller_0`` ..
=====================================  ==========================================

The centralised observations (Gymnasium's ``(F * obs,)``, the vector env's, the PettingZoo
``state()``, TorchRL's ``"state"``) are F consecutive blocks of these, follower 0 first.

Groups (:func:`observation_groups`, the keys of the dict observations,
``observation_format="dict"``): consecutive runs of these names, in layout order:
``tracking``, ``own_speed``, ``leader``, ``slot``, ``inner_torque`` (the base features,
:data:`BASE_GROUPS`), then ``obstacles``, ``neighbors``, ``reference`` and
``controller_state`` where the layout has them (:data:`PREFIX_GROUPS`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from formation_env.config import EnvConfig
from formation_env.observation import (
    BASE_FEATURES,
    NEIGHBOR_FEATURES,
    OBSTACLE_FEATURES,
    REFERENCE_FEATURES,
    base_size,
    observation_size,
)

BASE_NAMES = (
    "distance_error",
    "sin_bearing_error",
    "cos_bearing_error",
    "sin_heading_diff",
    "cos_heading_diff",
    "v",
    "omega",
    "leader_v",
    "leader_omega",
    "connected",
    "distance_norm",
    "desired_distance_norm",
    "desired_bearing_norm",
    "inner_torque_right_norm",
    "inner_torque_left_norm",
)
"""The base features, index 0-14 (units: m for the distance error, m/s and rad/s for the
speeds, 0/1 for ``connected``, the rest dimensionless)."""
OBSTACLE_NAMES = ("mask", "distance_norm", "sin_bearing", "cos_bearing", "radius_norm")
"""The features of one obstacle slot (``obstacle_{k}_<name>``)."""
NEIGHBOR_NAMES = ("mask", "distance_norm", "sin_bearing", "cos_bearing")
"""The features of one neighbour slot (``neighbor_{j}_<name>``)."""
REFERENCE_NAMES = ("distance_norm", "bearing_norm")
"""The two features of a reference offset (``reference_offset_<name>``,
``reference_target_<name>``)."""

assert len(BASE_NAMES) == BASE_FEATURES and len(OBSTACLE_NAMES) == OBSTACLE_FEATURES
assert len(NEIGHBOR_NAMES) == NEIGHBOR_FEATURES and len(REFERENCE_NAMES) == REFERENCE_FEATURES

BASE_GROUPS: dict[str, tuple[str, ...]] = {
    # d - d_des [m], sin and cos of the bearing error and of the heading difference
    "tracking": (
        "distance_error",
        "sin_bearing_error",
        "cos_bearing_error",
        "sin_heading_diff",
        "cos_heading_diff",
    ),
    "own_speed": ("v", "omega"),  # [m/s], [rad/s]
    # the leader's v [m/s] and omega [rad/s] (0 without its message), connected (0/1)
    "leader": ("leader_v", "leader_omega", "connected"),
    # d / D, d_des / D, psi_des / (pi / 2)
    "slot": ("distance_norm", "desired_distance_norm", "desired_bearing_norm"),
    "inner_torque": ("inner_torque_right_norm", "inner_torque_left_norm"),  # / tau_max
}
"""The groups of the base features, in layout order (together exactly :data:`BASE_NAMES`)."""
PREFIX_GROUPS = (
    ("obstacle_", "obstacles"),
    ("neighbor_", "neighbors"),
    ("reference_", "reference"),
    ("controller_", "controller_state"),
)
"""(name prefix, group) of the optional parts of the layout, in layout order."""

assert sum(BASE_GROUPS.values(), ()) == BASE_NAMES
_BASE_GROUP = {name: group for group, names in BASE_GROUPS.items() for name in names}


def group_of(name: str) -> str:
    """The group of one feature name (module docstring); ValueError for a name outside
    the layout."""
    if name in _BASE_GROUP:
        return _BASE_GROUP[name]
    for prefix, group in PREFIX_GROUPS:
        if name.startswith(prefix):
            return group
    raise ValueError(f"{name!r} is not an observation feature name")


def observation_groups(names: Sequence[str]) -> dict[str, slice]:
    """The groups of a follower's observation, in layout order: group -> the slice of the
    feature axis holding it (``obs[..., groups[g]]``; the names of a group are
    ``names[groups[g]]``). Computed from ``names`` (:func:`observation_names`), so it
    follows every option of the layout; a group whose names are not one consecutive run
    is an AssertionError (the layout and the groups disagree)."""
    out: dict[str, slice] = {}
    for i, name in enumerate(names):
        group = group_of(name)
        if group not in out:
            out[group] = slice(i, i + 1)
        elif out[group].stop == i:
            out[group] = slice(out[group].start, i + 1)
        else:
            raise AssertionError(
                f"observation group {group!r} is not one consecutive run "
                f"of the layout (at {name!r}, index {i})"
            )
    return out


def controller_names(controller: Any, size: int) -> tuple[str, ...]:
    """``controller_<name>`` for each of the ``size`` features of ``controller.features()``:
    its ``feature_names`` when it has ``size`` of them, else ``controller_0`` .."""
    names: Sequence[str] | None = getattr(controller, "feature_names", None)
    if names is not None and len(names) == size and all(isinstance(n, str) for n in names):
        return tuple(f"controller_{n}" for n in names)
    return tuple(f"controller_{i}" for i in range(size))


def observation_names(
    config: EnvConfig, controller_features: int = 0, controller: Any = None
) -> tuple[str, ...]:
    """The names of a follower's observation features (module docstring), one per
    feature: ``len(...) == observation_size(config, controller_features)``.
    ``controller_features``: the inner controller's ``feature_size`` when
    ``observation.controller_state`` is on (``FormationSim.controller_features``)."""
    names = list(BASE_NAMES)
    names += [
        f"obstacle_{k}_{n}" for k in range(config.sensing.max_obstacles) for n in OBSTACLE_NAMES
    ]
    assert len(names) == base_size(config)
    if config.observation.neighbors:
        names += [
            f"neighbor_{j}_{n}" for j in range(config.sensing.max_neighbors) for n in NEIGHBOR_NAMES
        ]
    if config.action.mode == "reference":
        names += [f"reference_offset_{n}" for n in REFERENCE_NAMES]
        if config.action.reference_command == "increment":
            names += [f"reference_target_{n}" for n in REFERENCE_NAMES]
    if config.observation.controller_state:
        names += controller_names(controller, controller_features)
    out = tuple(names)
    if len(out) != observation_size(config, controller_features):
        raise AssertionError(
            f"observation names ({len(out)}) do not match the layout "
            f"({observation_size(config, controller_features)})"
        )
    return out


def sim_observation_names(sim: Any) -> tuple[str, ...]:
    """:func:`observation_names` of a :class:`~formation_env.core.FormationSim` (its
    config, its controller and that controller's feature count)."""
    return observation_names(
        sim.config, sim.controller_features, sim.controller if sim.controller_features else None
    )


__all__ = [
    "BASE_GROUPS",
    "BASE_NAMES",
    "NEIGHBOR_NAMES",
    "OBSTACLE_NAMES",
    "PREFIX_GROUPS",
    "REFERENCE_NAMES",
    "controller_names",
    "group_of",
    "observation_groups",
    "observation_names",
    "sim_observation_names",
]
