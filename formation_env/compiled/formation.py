"""The formation's desired shape as the kernels take it (formation.desired's data)."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from formation_env.config import FormationConfig


class FormationArrays(NamedTuple):
    """formation.desired's data: desired distance/bearing (F,) before and after an optional
    switch, the switch flag, its time and duration [s]."""

    distance: np.ndarray
    bearing: np.ndarray
    switch_distance: np.ndarray
    switch_bearing: np.ndarray
    has_switch: bool
    switch_time: float
    switch_duration: float


@functools.lru_cache(maxsize=64)
def formation_arrays(formation: FormationConfig) -> FormationArrays:
    """:class:`FormationArrays` of a formation (cached: configs are frozen)."""
    d0 = np.asarray(formation.distance, dtype=np.float64)
    p0 = np.asarray(formation.bearing, dtype=np.float64)
    if formation.switch_time is None:
        return FormationArrays(d0, p0, d0, p0, False, 0.0, 1.0)
    d1 = np.asarray(formation.switch_distance, dtype=np.float64)
    p1 = np.asarray(formation.switch_bearing, dtype=np.float64)
    return FormationArrays(
        d0, p0, d1, p1, True, float(formation.switch_time), float(formation.switch_duration)
    )


__all__ = ["FormationArrays", "formation_arrays"]
