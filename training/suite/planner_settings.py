"""The settings of the privileged receding-horizon planner (:mod:`training.suite.planner`, whose
docstring describes the search), validated on construction.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

SHAPES = ("hold", "linear")


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """The planner's settings (module docstring). Steps are env steps (``sim.env_dt``).

    Attributes:
        horizon: H, env steps planned ahead.
        candidates: M sequences scored per episode and iteration.
        iterations: CEM iterations per replan.
        replan_every: env steps applied from a plan before replanning.
        knot_every: env steps per knot of the sampled noise.
        elites: candidates that set the next mean and std.
        init_std: std of iteration 0 [action units]; ``min_std``: its floor later.
        shape: ``"hold"`` (piecewise-constant noise) or ``"linear"`` (interpolated).
        constant_fraction: share of the sampled candidates whose noise is one value over
            the whole horizon (a sustained offset change, which the reference's rate
            limits make slow to build).
        w_*: cost weights [m per follower-step; ``w_torque_variation`` m per N m];
            ``*_margin`` [m].
        planner_seed: seeds the sampling with the episode seed.
        controller: the inner loop tracked (a registered name).
        seed_policy: a constant-offset policy file (a ladder rung,
            :mod:`training.evaluation.offset_policy`) or ``""``: its constant offset is the search's
            first mean and a candidate of every replan, and its ``scenario_overrides``
            (the rung's interface, e.g. a faster rate limit) apply to the episodes, so
            the chosen plan is never worse than that rung by the planner's own score.
    """

    horizon: int = 300
    candidates: int = 64
    iterations: int = 3
    replan_every: int = 25
    knot_every: int = 25
    elites: int = 8
    init_std: float = 0.5
    min_std: float = 0.05
    shape: str = "hold"
    constant_fraction: float = 0.25
    w_slot: float = 1.0
    w_robot_collision: float = 1000.0
    w_obstacle_collision: float = 1000.0
    w_disconnect: float = 1000.0
    w_clearance: float = 10.0
    clearance_margin: float = 0.2
    w_proximity: float = 10.0
    proximity_margin: float = 0.2
    w_action_change: float = 0.05
    w_torque_variation: float = 0.01
    planner_seed: int = 0
    controller: str = "ppc"
    seed_policy: str = ""

    def __post_init__(self) -> None:
        for name in ("horizon", "candidates", "iterations", "replan_every", "knot_every", "elites"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"planner: {name} must be an integer >= 1; got {value!r}")
        if self.candidates < 3 + bool(self.seed_policy):
            raise ValueError(
                "planner: candidates must be >= 3 (zero, previous plan, a sample; "
                "one more with a seed_policy)"
            )
        if self.elites > self.candidates:
            raise ValueError(
                f"planner: elites ({self.elites}) must be <= candidates ({self.candidates})"
            )
        if self.replan_every > self.horizon:
            raise ValueError("planner: replan_every must be <= horizon")
        if not 0.0 <= self.constant_fraction <= 1.0:
            raise ValueError(
                f"planner: constant_fraction must be in [0, 1]; got {self.constant_fraction!r}"
            )
        if self.shape not in SHAPES:
            raise ValueError(f"planner: shape must be one of {SHAPES}; got {self.shape!r}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"planner: {f.name} must be finite and >= 0; got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


__all__ = ["SHAPES", "PlannerSettings"]
