"""The simulator's batched state arrays and the record one env step returns.

Every array has the batch axis first: (B, ...) environments, robots (B, N, ...) with robot 0
the root leader and robot k + 1 follower k, followers (B, F, ...).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np

from formation_env.events import algebraic_connectivity
from formation_env.metrics import EpisodeStats
from formation_env.perception import HeldMeasurement
from formation_env.scenario import EpisodeBatch


@dataclass
class SimState:
    """Everything that evolves. Robot arrays: leader (B, 3) pose; followers (B, F, 5)."""

    time: np.ndarray  # (B,) [s]
    steps: np.ndarray  # (B,) env steps taken
    ticks: np.ndarray  # (B,) physics sub-steps taken (noise counter)
    leader_pose: np.ndarray  # (B, 3) x, y, theta (CoM)
    followers: np.ndarray  # (B, F, 5) x, y, theta, v, omega
    held: HeldMeasurement
    inner_torque: np.ndarray  # (B, F, 2) last inner-loop output [N m]
    commanded_torque: np.ndarray  # (B, F, 2) last commanded (after saturation) [N m]
    applied_torque: np.ndarray  # (B, F, 2) last applied (after faults) [N m]
    residual: np.ndarray  # (B, F, 2) the residual of the last env step [N m] (residual mode)
    reference_offset: np.ndarray  # (B, F, 2) [distance m, bearing rad] (reference mode)
    reference_target: np.ndarray  # (B, F, 2) the commanded offsets (reference mode)
    done: np.ndarray  # (B,) bool: terminated or truncated, needs reset
    stats: EpisodeStats
    episode: EpisodeBatch


@dataclass
class StepOutput:
    """Result of one env step. (B, F) arrays unless noted."""

    observation: np.ndarray  # (B, F, obs) float32
    reward: np.ndarray
    cost: np.ndarray  # constraints violated this step (0..3), + 1 if the loop diverged
    terminated: np.ndarray  # (B,)
    truncated: np.ndarray  # (B,)
    collision: np.ndarray  # any robot-robot collision this step
    obstacle_collision: np.ndarray
    connected: np.ndarray  # connected at every sub-step of this step
    obstacle_clearance: np.ndarray  # min over this step [m]
    distance: np.ndarray
    bearing: np.ndarray
    distance_error: np.ndarray
    bearing_error: np.ndarray
    fault_effectiveness: np.ndarray  # (B, F, 2) at the end of the step
    fault_bias: np.ndarray  # (B, F, 2)
    funnel_violation: np.ndarray  # controller's sticky flag (False without funnels)
    diverged: np.ndarray  # (B,) numerical blow-up this step: state frozen, env terminated
    extras: dict[str, Any] = field(default_factory=dict)
    poses: np.ndarray | None = None  # (B, N, 3) end-of-step poses (robot 0 the root leader)
    velocities: np.ndarray | None = None  # (B, N, 2) their (v [m/s], omega [rad/s])
    comm_range: float = float("inf")  # D [m]
    connectivity: Callable[[np.ndarray, float], np.ndarray] = algebraic_connectivity
    """(positions (B, N, 2), D) -> lambda_2 (B,): the engine's solver (numpy by default)."""

    @property
    def positions(self) -> np.ndarray | None:
        """(B, N, 2) robot centres at the end of the step [m] (a view of ``poses``)."""
        return None if self.poses is None else self.poses[..., :2]

    @functools.cached_property
    def algebraic_connectivity(self) -> np.ndarray:
        """(B,) lambda_2 of the range graph at the end of the step (events.py), computed
        on first access: an eigenvalue problem per environment that training loops never
        read."""
        positions = self.positions
        if positions is None:
            return np.zeros(self.reward.shape[0])
        return self.connectivity(positions, self.comm_range)


def assign(dst: Any, src: Any, mask: np.ndarray) -> None:
    """Write batched arrays of ``src`` into ``dst`` where ``mask`` (B,) is True."""
    if is_dataclass(dst):
        for f in fields(dst):
            assign_field(dst, f.name, getattr(src, f.name), mask)
    elif isinstance(dst, dict):
        for key in dst:
            dst[key][mask] = src[key]


def assign_field(obj: Any, name: str, src: Any, mask: np.ndarray) -> None:
    cur = getattr(obj, name)
    if isinstance(cur, np.ndarray):
        cur[mask] = src
    else:
        assign(cur, src, mask)


__all__ = ["SimState", "StepOutput", "assign"]
