"""One factory per reference controller, registered with the simulator by name.

Each is ``factory(context, **overrides) -> InnerController``; ``overrides`` are fields of the
controller's config dataclass (unknown names raise ValueError naming the allowed ones).
``pyproject.toml`` lists them in the entry-point group ``formation_env.controllers``, so
``FormationSim(config, controller="ppc")`` finds them without the simulator importing this
package (:mod:`formation_env.registry`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from baselines.classical import ClassicalConfig, ClassicalController
from baselines.obstacle_strategy import ObstacleStrategyConfig
from baselines.potential_field import PotentialFieldConfig, PotentialFieldController
from baselines.ppc import PPCConfig, PPCController
from baselines.safety_filter import SafetyFilterConfig, SafetyFilteredController
from formation_env.controller import ControllerContext, InnerController


def build_config(cls: type, base: dict[str, Any], overrides: dict[str, Any]) -> Any:
    """``cls(**base, **overrides)``; unknown field names raise ValueError."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} field(s) {unknown}; allowed: {sorted(names)}")
    return cls(**{**base, **overrides})


def _ppc(
    context: ControllerContext, base: dict[str, Any], overrides: dict[str, Any]
) -> PPCController:
    overrides = dict(overrides)
    if isinstance(overrides.get("obstacle"), dict):
        overrides["obstacle"] = build_config(ObstacleStrategyConfig, {}, overrides["obstacle"])
    return PPCController(context, build_config(PPCConfig, base, overrides))


def ppc(context: ControllerContext, **overrides: Any) -> InnerController:
    """The paper's adaptive PPC, regularised variant."""
    return _ppc(context, {}, overrides)


def ppc_nonadaptive(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC with zeta_hat = 0, rho_hat = 1 frozen."""
    return _ppc(context, {"adaptive": False}, overrides)


def ppc_printed(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC law as printed (exact 1/eps terms); documented to fail."""
    return _ppc(context, {"variant": "printed"}, overrides)


def ppc_own(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC with the obstacle strategy's side from the follower's own side."""
    overrides = dict(overrides)
    obstacle = overrides.get("obstacle", {})
    if isinstance(obstacle, ObstacleStrategyConfig):
        overrides["obstacle"] = dataclasses.replace(obstacle, avoid_side="own")
    else:
        overrides["obstacle"] = {**dict(obstacle), "avoid_side": "own"}
    return _ppc(context, {}, overrides)


SMOOTH_START = {"distance_normalisation": "centred", "start_blend_time": 3.0}
"""The start-transient remedy (docs/sensitivity.md): the distance error normalised to zero
at the slot, and the reference blended from the measured start over 3 s (a 5 s blend
smooths more but meets an obstacle on the slot track in the start in 1 of 50 episodes)."""
DEEP_TREE = {**SMOOTH_START, "start_blend_per_level": 1.0, "depth_relax": 2.0}
"""The deep-tree variant (docs/sensitivity.md): the smooth start, 1 s longer per tree level
below the first (3 s for all leaves chains of 7-8 failing in 1-2 of 100 episodes), plus
bearing funnels whose rate is divided by 1 + 2 (depth - 1)."""


TUNED = {"bearing_rate": 0.15}
"""The tuning of the paper's law (no option beyond it) that held objectives (1)-(3) on the
most cells of the sensitivity map's region (docs/sensitivity.md): the bearing funnel
closing at 0.15 1/s instead of 0.3 1/s."""


def ppc_tuned(context: ControllerContext, **overrides: Any) -> InnerController:
    """The paper's PPC with the bearing funnel rate chosen from the sensitivity map."""
    return _ppc(context, TUNED, overrides)


def ppc_smooth_start(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC with the smooth start (beyond the paper): centred distance normalisation and
    a 3 s blend of the reference from the measured initial pose."""
    return _ppc(context, SMOOTH_START, overrides)


def ppc_deep(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC for deep trees (beyond the paper): the smooth start, longer deeper in the
    tree, plus bearing funnels that close more slowly with the follower's depth."""
    return _ppc(context, DEEP_TREE, overrides)


def classical(context: ControllerContext, **overrides: Any) -> InnerController:
    """l-psi tracker + PI velocity loop."""
    return ClassicalController(context, build_config(ClassicalConfig, {}, overrides))


def potential_field(context: ControllerContext, **overrides: Any) -> InnerController:
    """The classical tracker plus potential-field obstacle repulsion."""
    overrides = dict(overrides)
    if isinstance(overrides.get("tracker"), dict):
        overrides["tracker"] = build_config(ClassicalConfig, {}, overrides["tracker"])
    return PotentialFieldController(context, build_config(PotentialFieldConfig, {}, overrides))


def _safe(
    inner: Any, mode: str, context: ControllerContext, overrides: dict[str, Any]
) -> InnerController:
    """``inner`` (a factory) wrapped in the safety filter; ``overrides["safety"]`` = a dict
    of SafetyFilterConfig fields (or one), the rest go to the inner controller."""
    overrides = dict(overrides)
    safety = overrides.pop("safety", None) or {}
    if isinstance(safety, SafetyFilterConfig):
        safety_cfg = safety
    else:
        safety_cfg = build_config(SafetyFilterConfig, {"mode": mode}, dict(safety))
    return SafetyFilteredController(inner(context, **overrides), context, safety_cfg)


# Default filter mode per name (measured, docs/results.md): the torque-level CBF pushes the
# PPC's velocity errors out of their funnels, the bearing clamp does not; the classical
# tracker has no funnels and takes both (bearing clamp, torque CBF as the last resort).
def ppc_safe(context: ControllerContext, **overrides: Any) -> InnerController:
    """The PPC behind the bearing-clamp safety filter."""
    return _safe(ppc, "bearing", context, overrides)


def ppc_own_safe(context: ControllerContext, **overrides: Any) -> InnerController:
    """``ppc-own`` behind the bearing-clamp safety filter."""
    return _safe(ppc_own, "bearing", context, overrides)


def classical_safe(context: ControllerContext, **overrides: Any) -> InnerController:
    """The classical tracker behind the bearing clamp and the torque CBF."""
    return _safe(classical, "both", context, overrides)


FACTORIES = {
    "ppc": ppc,
    "ppc-nonadaptive": ppc_nonadaptive,
    "ppc-printed": ppc_printed,
    "classical": classical,
    "potential-field": potential_field,
    "ppc-own": ppc_own,
    "ppc-safe": ppc_safe,
    "ppc-own-safe": ppc_own_safe,
    "classical-safe": classical_safe,
    "ppc-smooth-start": ppc_smooth_start,
    "ppc-deep": ppc_deep,
    "ppc-tuned": ppc_tuned,
}
"""Name -> factory, the order of ``formation eval``'s policy list (pyproject registers each)."""


def _config_defaults(cls: type, base: dict[str, Any]) -> Callable[[], dict[str, Any]]:
    return lambda: dataclasses.asdict(build_config(cls, base, {}))


def _safe_defaults(inner: Callable[[], dict[str, Any]], mode: str) -> Callable[[], dict[str, Any]]:
    return lambda: {**inner(), "safety": dataclasses.asdict(SafetyFilterConfig(mode=mode))}


_OWN = {"obstacle": ObstacleStrategyConfig(avoid_side="own")}
DEFAULT_CONFIGS: dict[str, Callable[[], dict[str, Any]]] = {
    "ppc": _config_defaults(PPCConfig, {}),
    "ppc-nonadaptive": _config_defaults(PPCConfig, {"adaptive": False}),
    "ppc-printed": _config_defaults(PPCConfig, {"variant": "printed"}),
    "classical": _config_defaults(ClassicalConfig, {}),
    "potential-field": _config_defaults(PotentialFieldConfig, {}),
    "ppc-own": _config_defaults(PPCConfig, _OWN),
    "ppc-safe": _safe_defaults(_config_defaults(PPCConfig, {}), "bearing"),
    "ppc-own-safe": _safe_defaults(_config_defaults(PPCConfig, _OWN), "bearing"),
    "classical-safe": _safe_defaults(_config_defaults(ClassicalConfig, {}), "both"),
    "ppc-smooth-start": _config_defaults(PPCConfig, SMOOTH_START),
    "ppc-deep": _config_defaults(PPCConfig, DEEP_TREE),
    "ppc-tuned": _config_defaults(PPCConfig, TUNED),
}
"""Name -> a function returning the controller's default config as a dict (the overrides
it takes, with their defaults). Each factory carries its own as ``default_config``, which
:func:`formation_env.registry.describe` reads."""
for _name, _factory in FACTORIES.items():
    _factory.default_config = DEFAULT_CONFIGS[_name]  # type: ignore[attr-defined]  # a function attribute
