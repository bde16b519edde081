"""Reference inner-loop controllers for formation_env.

``make_controller(name, context, **overrides)`` builds one by name; ``CONTROLLERS`` lists
the names. Overrides are fields of the controller's config dataclass (unknown names raise
ValueError):

- ``ppc``: the paper's adaptive PPC, regularised variant (:mod:`baselines.ppc`).
- ``ppc-nonadaptive``: the same with zeta_hat = 0, rho_hat = 1 frozen.
- ``ppc-printed``: the PPC law as printed (exact 1/eps terms), documented to fail.
- ``classical``: l-psi tracker + PI velocity loop (:mod:`baselines.classical`).
- ``potential-field``: classical + potential-field obstacle repulsion.

Beyond the paper (options measured against it, docs/results.md):

- ``ppc-own``: ``ppc`` with the obstacle strategy's side chosen from the follower's own
  side of the obstacle (``obstacle={"avoid_side": "own"}``).
- ``ppc-safe``, ``ppc-own-safe``, ``classical-safe``: that controller wrapped in the
  collision-avoidance safety filter of :mod:`baselines.safety_filter` (PPC: a clamp of
  the desired bearing so that no follower aims through a sensed neighbour; classical:
  that clamp plus a CBF on the wheel torques bounding the approach speed to every sensed
  robot). Overrides: the inner controller's fields, plus ``safety`` = a dict of
  :class:`SafetyFilterConfig` fields.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from baselines.classical import ClassicalConfig, ClassicalController
from baselines.obstacle_strategy import ObstacleStrategyConfig
from baselines.potential_field import PotentialFieldConfig, PotentialFieldController
from baselines.ppc import PPCConfig, PPCController
from baselines.safety_filter import SafetyFilterConfig, SafetyFilteredController
from formation_env.controller import ControllerContext, InnerController

__all__ = [
    "CONTROLLERS",
    "ClassicalConfig",
    "ClassicalController",
    "ObstacleStrategyConfig",
    "PPCConfig",
    "PPCController",
    "PotentialFieldConfig",
    "PotentialFieldController",
    "SafetyFilterConfig",
    "SafetyFilteredController",
    "make_controller",
]

CONTROLLERS = ("ppc", "ppc-nonadaptive", "ppc-printed", "classical", "potential-field",
               "ppc-own", "ppc-safe", "ppc-own-safe", "classical-safe")

_PPC_PRESETS: dict[str, dict[str, Any]] = {
    "ppc": {},
    "ppc-nonadaptive": {"adaptive": False},
    "ppc-printed": {"variant": "printed"},
}

_SAFE_INNER = {"ppc-safe": "ppc", "ppc-own-safe": "ppc-own", "classical-safe": "classical"}
_SAFE_MODE = {"ppc-safe": "bearing", "ppc-own-safe": "bearing", "classical-safe": "both"}
"""Default filter mode per name (measured, docs/results.md): the torque-level CBF pushes the
PPC's velocity errors out of their funnels, the bearing clamp does not; the classical
tracker has no funnels and takes both (bearing clamp, torque CBF as the last resort)."""


def _build(cls: type, base: dict[str, Any], overrides: dict[str, Any]) -> Any:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; allowed: {sorted(names)}")
    return cls(**{**base, **overrides})


def make_controller(name: str, context: ControllerContext, **overrides: Any) -> InnerController:
    """Controller ``name`` (one of :data:`CONTROLLERS`) for ``context``.

    ``overrides`` replace fields of its config (``PPCConfig``, ``ClassicalConfig`` or
    ``PotentialFieldConfig``); the PPC's ``obstacle`` may be given as a dict of
    :class:`ObstacleStrategyConfig` fields, the potential field's ``tracker`` as a dict of
    :class:`ClassicalConfig` fields.
    """
    if name in _SAFE_INNER:
        overrides = dict(overrides)
        safety = overrides.pop("safety", None) or {}
        if isinstance(safety, SafetyFilterConfig):
            safety_cfg = safety
        else:
            safety_cfg = _build(SafetyFilterConfig, {"mode": _SAFE_MODE[name]}, dict(safety))
        inner = make_controller(_SAFE_INNER[name], context, **overrides)
        return SafetyFilteredController(inner, context, safety_cfg)
    if name == "ppc-own":
        overrides = dict(overrides)
        obstacle = overrides.get("obstacle", {})
        if isinstance(obstacle, ObstacleStrategyConfig):
            overrides["obstacle"] = dataclasses.replace(obstacle, avoid_side="own")
        else:
            overrides["obstacle"] = {**dict(obstacle), "avoid_side": "own"}
        return make_controller("ppc", context, **overrides)
    if name in _PPC_PRESETS:
        overrides = dict(overrides)
        if isinstance(overrides.get("obstacle"), dict):
            overrides["obstacle"] = _build(ObstacleStrategyConfig, {}, overrides["obstacle"])
        return PPCController(context, _build(PPCConfig, _PPC_PRESETS[name], overrides))
    if name == "classical":
        return ClassicalController(context, _build(ClassicalConfig, {}, overrides))
    if name == "potential-field":
        overrides = dict(overrides)
        if isinstance(overrides.get("tracker"), dict):
            overrides["tracker"] = _build(ClassicalConfig, {}, overrides["tracker"])
        return PotentialFieldController(context, _build(PotentialFieldConfig, {}, overrides))
    raise ValueError(f"unknown controller {name!r}; choose one of {CONTROLLERS}")
