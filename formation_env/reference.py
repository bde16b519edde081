"""Reference shaping: the policy offsets the desired distance and bearing that the inner
controller tracks (``action.mode = "reference"``).

Per follower the state is the current offset ``o = [distance offset (m), bearing offset
(rad)]``; a policy action ``a`` (B, F, 2) in [-1, 1] sets the commanded offset
(:func:`target_offsets`), and the offset follows it through a first-order lag (time
constant ``action.reference_time_constant``) whose rate is capped at the configured limits
(:func:`offset_path`): per controller tick of ``dt``,

    o <- o + clip((T - o) (1 - exp(-dt / tau)), -r dt, r dt)

per channel with rate limit r. So the shaped reference d_des(t) + o_d(t),
psi_des(t) + o_psi(t) is continuous with a bounded derivative whatever the policy does (a
jittering command is smoothed, not turned into full-rate bursts): to the inner controller
it is one more time-varying formation (d_ij,d(t), psi_ij,d(t)), which the paper's
controller is designed to track. The band of :func:`offset_bounds` keeps the shaped
desired distance inside (R_m + margin, D - margin) and the shaped desired bearing within
[-pi/2, pi/2] (the paper's Assumption 2) at all times.

A controller sees the offsets in its :class:`~formation_env.sensing.Sensing` record
(``distance_offset``, ``bearing_offset`` and their rates); they are zero in the other
action modes. Arrays are (B, F) or (B, F, 2) with the channel last: [distance, bearing].
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from formation_env.geometry import wrap_angle

if TYPE_CHECKING:
    from formation_env.config import EnvConfig
    from formation_env.sensing import Sensing


def offset_bounds(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper), each (F, 2): the band of allowed offsets per follower and channel.

    Distance: within +-``action.reference_distance`` and such that every desired distance
    the formation takes (its shape and, when set, its switch shape; the blend stays
    between them) plus the offset lies in [R_m + margin, D - margin]. Bearing: within
    +-``action.reference_bearing`` and such that |psi_des + offset| <= pi/2. Raises
    ValueError, naming the field, when zero is not inside a follower's band.
    """
    act, f = config.action, config.formation
    low_d = config.sensing.collision_radius + act.reference_margin
    high_d = config.sensing.comm_range - act.reference_margin
    dist = [np.asarray(f.distance, dtype=float)]
    bear = [np.asarray(f.bearing, dtype=float)]
    if f.switch_time is not None:
        dist.append(np.asarray(f.switch_distance, dtype=float))
        bear.append(np.asarray(f.switch_bearing, dtype=float))
    d_min, d_max = np.min(dist, axis=0), np.max(dist, axis=0)
    p_min, p_max = np.min(bear, axis=0), np.max(bear, axis=0)
    lower = np.stack(
        [
            np.maximum(-act.reference_distance, low_d - d_min),
            np.maximum(-act.reference_bearing, -math.pi / 2 - p_min),
        ],
        axis=-1,
    )
    upper = np.stack(
        [
            np.minimum(act.reference_distance, high_d - d_max),
            np.minimum(act.reference_bearing, math.pi / 2 - p_max),
        ],
        axis=-1,
    )
    bad = np.flatnonzero(~((lower[:, 0] <= 0.0) & (upper[:, 0] >= 0.0)))
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"action.reference_margin must leave every desired distance inside (R_m + margin, "
            f"D - margin) = ({low_d:.3g}, {high_d:.3g}) m; follower {k} has desired distance "
            f"in [{d_min[k]:.3g}, {d_max[k]:.3g}] m; got {act.reference_margin!r}"
        )
    return lower, upper


def target_offsets(action: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Commanded offsets (B, F, 2) of actions (B, F, 2) in [-1, 1]: a = 0 is no offset,
    a = +1 the band's upper edge, a = -1 its lower edge (linear in between)."""
    return np.where(action >= 0.0, action * upper, -action * lower)


def incremented_targets(
    previous: np.ndarray,
    action: np.ndarray,
    steps: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
) -> np.ndarray:
    """``reference_command = "increment"``: the commanded offsets (B, F, 2) moved by
    ``action * steps`` (``steps`` (2,): the most one env step may move them [m, rad]) and
    kept in the band."""
    return np.clip(previous + action * steps, lower, upper)


def offset_path(
    start: np.ndarray, target: np.ndarray, rates: np.ndarray, gain: float, dt: float, n_ticks: int
) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, offset rates), each (n_ticks + 1, B, F, 2): what the controller sees at
    the ticks k = 0 .. n_ticks - 1 of an env step that starts at ``start`` with command
    ``target``, and (index n_ticks) the offsets at its end (rate 0 there: the next command
    decides it). Per tick of ``dt`` [s] the offset moves by
    ``clip((target - o) * gain, -rates * dt, rates * dt)`` (``rates`` (2,) [m/s, rad/s]):
    a first-order lag toward the command (``gain`` = 1 - exp(-dt / tau)) whose rate is
    capped. The compiled fused step computes the same numbers
    (:func:`formation_env.compiled.env_step.reference_into`)."""
    offsets = np.empty((n_ticks + 1,) + start.shape)
    out_rates = np.zeros((n_ticks + 1,) + start.shape)
    reach = rates * dt
    cur = start
    for k in range(n_ticks):
        step = np.clip((target - cur) * gain, -reach, reach)
        offsets[k] = cur
        out_rates[k] = step / dt
        cur = cur + step
    offsets[n_ticks] = cur
    return offsets, out_rates


def lag_gain(config: EnvConfig) -> float:
    """1 - exp(-controller_dt / tau): the per-tick gain of the offsets' first-order lag."""
    return float(-np.expm1(-config.sim.controller_dt / config.action.reference_time_constant))


def shaped_distance(sensing: Sensing) -> np.ndarray:
    """The distance reference a controller tracks, (B, F) [m]: d_ij,d plus the policy's
    offset (zero outside reference mode, and then exactly d_ij,d)."""
    return np.asarray(sensing.desired_distance, dtype=float) + np.asarray(
        sensing.distance_offset, dtype=float
    )


def shaped_bearing(bearing_ref: np.ndarray, sensing: Sensing) -> np.ndarray:
    """A bearing reference (B, F) [rad] after the controller's own modification (e.g. the
    PPC's obstacle rule (6)) plus the policy's bearing offset, wrapped to (-pi, pi];
    exactly ``bearing_ref`` where the offset is zero."""
    off = np.asarray(sensing.bearing_offset, dtype=float)
    return np.where(off != 0.0, wrap_angle(bearing_ref + off), bearing_ref)


def rates_of(config: EnvConfig) -> np.ndarray:
    """(2,) rate limits [m/s, rad/s] of the distance and bearing offsets."""
    return np.array([config.action.reference_distance_rate, config.action.reference_bearing_rate])


__all__ = [
    "incremented_targets",
    "lag_gain",
    "offset_bounds",
    "offset_path",
    "rates_of",
    "shaped_bearing",
    "shaped_distance",
    "target_offsets",
]
