"""Eq. (3)-(4) and the disturbance in compiled code (faults.py per wheel).

The per-episode arrays (:class:`FaultArrays`, :class:`DisturbanceArrays`) are those of
``faults.FaultSchedule`` and ``faults.Disturbance``: (B, F, 2, M) intervals and (B, F, 2, C)
sinusoid components, wheel order [right, left].
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, contiguous, njit


class FaultArrays(NamedTuple):
    """faults.FaultSchedule: (B, F, 2, M) interval starts/ends [s], effectiveness, bias
    [N m], bias amplitude [N m] and frequency [rad/s]."""

    start: np.ndarray
    end: np.ndarray
    effectiveness: np.ndarray
    bias: np.ndarray
    bias_amplitude: np.ndarray
    bias_frequency: np.ndarray


class DisturbanceArrays(NamedTuple):
    """faults.Disturbance: (B, F, 2, C) amplitude [N m], frequency [rad/s], phase [rad]."""

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray


def fault_arrays(faults: Any) -> FaultArrays:
    return FaultArrays(
        contiguous(faults.start),
        contiguous(faults.end),
        contiguous(faults.effectiveness),
        contiguous(faults.bias),
        contiguous(faults.bias_amplitude),
        contiguous(faults.bias_frequency),
    )


def disturbance_arrays(disturbance: Any) -> DisturbanceArrays:
    return DisturbanceArrays(
        contiguous(disturbance.amplitude),
        contiguous(disturbance.frequency),
        contiguous(disturbance.phase),
    )


@njit(inline="always", **JIT_OPTIONS)
def wheel_fault(b: int, f: int, wheel: int, t: float, faults: FaultArrays) -> tuple[float, float]:
    """faults.FaultSchedule.evaluate of one wheel at time t: (effectiveness, bias [N m])."""
    loss = 0.0
    zeta = 0.0
    for m in range(faults.start.shape[3]):
        if t >= faults.start[b, f, wheel, m] and t < faults.end[b, f, wheel, m]:
            loss += 1.0 - faults.effectiveness[b, f, wheel, m]
            zeta += faults.bias[b, f, wheel, m] + faults.bias_amplitude[b, f, wheel, m] * math.sin(
                faults.bias_frequency[b, f, wheel, m] * t
            )
    return 1.0 - loss, zeta


@njit(**JIT_OPTIONS)
def fault_state(
    time: np.ndarray, faults: FaultArrays, out_eff: np.ndarray, out_bias: np.ndarray
) -> None:
    """faults.FaultSchedule.evaluate of every wheel at ``time`` (B,) into ``out_eff``,
    ``out_bias`` (B, F, 2)."""
    for b in range(faults.start.shape[0]):
        for f in range(faults.start.shape[1]):
            for wheel in range(2):
                out_eff[b, f, wheel], out_bias[b, f, wheel] = wheel_fault(
                    b, f, wheel, time[b], faults
                )


__all__ = [
    "DisturbanceArrays",
    "FaultArrays",
    "disturbance_arrays",
    "fault_arrays",
    "fault_state",
    "wheel_fault",
]
