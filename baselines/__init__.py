"""Reference inner-loop controllers for formation_env.

``make_controller(name, context, **overrides)`` builds one by name; ``CONTROLLERS`` lists
the names. Overrides are fields of the controller's config dataclass (unknown names raise
ValueError):

- ``ppc``: the paper's adaptive PPC, regularised variant (:mod:`baselines.ppc`).
- ``ppc-nonadaptive``: the same with zeta_hat = 0, rho_hat = 1 frozen.
- ``ppc-printed``: the PPC law as printed (exact 1/eps terms), documented to fail.
- ``classical``: l-psi tracker + PI velocity loop (:mod:`baselines.classical`).
- ``potential-field``: classical + potential-field obstacle repulsion.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from baselines.classical import ClassicalConfig, ClassicalController
from baselines.obstacle_strategy import ObstacleStrategyConfig
from baselines.potential_field import PotentialFieldConfig, PotentialFieldController
from baselines.ppc import PPCConfig, PPCController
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
    "make_controller",
]

CONTROLLERS = ("ppc", "ppc-nonadaptive", "ppc-printed", "classical", "potential-field")

_PPC_PRESETS: dict[str, dict[str, Any]] = {
    "ppc": {},
    "ppc-nonadaptive": {"adaptive": False},
    "ppc-printed": {"variant": "printed"},
}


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
