"""The root leader's (v, omega)(t) in compiled code (leader.leader_velocity per environment).

Leader kinds are the names of :data:`formation_env.config.LEADER_KINDS`; the kernels branch
on their index in that tuple, named here once (:data:`STRAIGHT` .. :data:`STRAIGHT_TURN`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, PI, contiguous, njit
from formation_env.config import LEADER_KINDS

STRAIGHT, CIRCLE, SINUSOID, FIGURE_EIGHT, RANDOM, STRAIGHT_TURN = (
    LEADER_KINDS.index(k)
    for k in ("straight", "circle", "sinusoid", "figure_eight", "random", "straight_turn")
)
_FIGURE_EIGHT = 2.0 * np.pi**2  # as in leader.leader_velocity


class LeaderArrays(NamedTuple):
    """leader.LeaderParams as the kernels take them: (B,) arrays, ``random_*`` (B, 3)."""

    kind: np.ndarray  # int64 index into LEADER_KINDS
    speed: np.ndarray
    ramp_time: np.ndarray
    turn_rate: np.ndarray
    period: np.ndarray
    phase: np.ndarray
    turn_time: np.ndarray
    random_amplitude: np.ndarray
    random_frequency: np.ndarray
    random_phase: np.ndarray


def leader_arrays(params: Any) -> LeaderArrays:
    """:class:`LeaderArrays` of a ``leader.LeaderParams``."""
    return LeaderArrays(
        contiguous(params.kind, np.int64),
        contiguous(params.speed),
        contiguous(params.ramp_time),
        contiguous(params.turn_rate),
        contiguous(params.period),
        contiguous(params.phase),
        contiguous(params.turn_time),
        contiguous(params.random_amplitude),
        contiguous(params.random_frequency),
        contiguous(params.random_phase),
    )


@njit(inline="always", **JIT_OPTIONS)
def leader_velocity(b: int, t: float, lead: LeaderArrays) -> tuple[float, float]:
    """leader.leader_velocity (v [m/s], omega [rad/s]) of environment b at time t [s]."""
    v = lead.speed[b] * (1.0 - math.exp(-max(t, 0.0) / lead.ramp_time[b]))
    k = lead.kind[b]
    w = 0.0
    if k == CIRCLE:
        w = lead.turn_rate[b]
    elif k == SINUSOID:
        w = lead.turn_rate[b] * math.sin(2.0 * PI * t / lead.period[b] + lead.phase[b])
    elif k == FIGURE_EIGHT:
        w = (_FIGURE_EIGHT / lead.period[b]) * math.sin(2.0 * PI * t / lead.period[b])
    elif k == RANDOM:
        s = 0.0
        for c in range(lead.random_amplitude.shape[1]):
            s += lead.random_amplitude[b, c] * math.sin(
                lead.random_frequency[b, c] * t + lead.random_phase[b, c]
            )
        w = s
    elif k == STRAIGHT_TURN:
        w = lead.turn_rate[b] * (1.0 - math.exp(-max(t - lead.turn_time[b], 0.0)))
    return v, w


__all__ = [
    "CIRCLE",
    "FIGURE_EIGHT",
    "LeaderArrays",
    "RANDOM",
    "SINUSOID",
    "STRAIGHT",
    "STRAIGHT_TURN",
    "leader_arrays",
    "leader_velocity",
]
