"""Formation shape: the spanning tree, desired (distance, bearing)(t), nominal slots.

Desired values may switch shape at ``switch_time``: a cosine blend over
``switch_duration`` with its analytic time derivative (the controller needs it).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from formation_env.geometry import slot_position

if TYPE_CHECKING:
    from formation_env.config import EnvConfig, FormationConfig


def desired(
    formation: FormationConfig, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(d_des, psi_des, d_des_rate, psi_des_rate), each (B, F), at times ``t`` (B,)."""
    d0 = np.asarray(formation.distance, dtype=float)[None, :]
    p0 = np.asarray(formation.bearing, dtype=float)[None, :]
    t = np.asarray(t, dtype=float)[:, None]
    if formation.switch_time is None:
        shape = np.broadcast_shapes(t.shape, d0.shape)
        zeros = np.zeros(shape)
        return (
            np.broadcast_to(d0, shape).copy(),
            np.broadcast_to(p0, shape).copy(),
            zeros,
            zeros.copy(),
        )
    d1 = np.asarray(formation.switch_distance, dtype=float)[None, :]
    p1 = np.asarray(formation.switch_bearing, dtype=float)[None, :]
    T = formation.switch_duration
    u = np.clip((t - formation.switch_time) / T, 0.0, 1.0)
    s = 0.5 - 0.5 * np.cos(np.pi * u)
    inside = (u > 0.0) & (u < 1.0)
    s_rate = np.where(inside, 0.5 * np.pi / T * np.sin(np.pi * u), 0.0)
    return d0 + (d1 - d0) * s, p0 + (p1 - p0) * s, (d1 - d0) * s_rate, (p1 - p0) * s_rate


def nominal_slots(
    formation: FormationConfig,
    axle_offset: float,
    distance: tuple[float, ...] | None = None,
    bearing: tuple[float, ...] | None = None,
) -> np.ndarray:
    """Centres of mass (F + 1, 2) of every robot in its slot, root leader at the origin
    heading +x, all headings equal (straight motion). Row 0 is the root leader."""
    distance = formation.distance if distance is None else distance
    bearing = formation.bearing if bearing is None else bearing
    n = len(formation.parents)
    pos = np.zeros((n + 1, 2))
    for k in range(n):
        p = formation.parents[k]
        leader_pose = np.array([pos[p, 0], pos[p, 1], 0.0])
        pos[k + 1] = slot_position(
            leader_pose, np.float64(distance[k]), np.float64(bearing[k]), axle_offset
        )
    return pos


def check_slot_spacing(config: EnvConfig) -> None:
    """Raise ValueError if any two robots' nominal slots are within R_m (only leader-follower
    pairs are protected by the funnels, docs/paper_mapping.md):
    only tree edges are protected by the funnels, so such a formation designs a
    collision in."""
    R = config.sensing.collision_radius
    a = config.model.robot.axle_offset
    f = config.formation
    shapes = [("formation", f.distance, f.bearing)]
    if f.switch_time is not None:
        shapes.append(("formation.switch", f.switch_distance, f.switch_bearing))  # type: ignore[arg-type]
    for label, dist, bear in shapes:
        pos = nominal_slots(f, a, dist, bear)
        diff = pos[:, None, :] - pos[None, :, :]
        gap = np.hypot(diff[..., 0], diff[..., 1])
        np.fill_diagonal(gap, math.inf)
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        if gap[i, j] <= R:
            names = ["leader"] + [f"follower_{k}" for k in range(len(f.parents))]
            raise ValueError(
                f"{label}: nominal slots of {names[min(i, j)]} and {names[max(i, j)]} are "
                f"{gap[i, j]:.3f} m apart; every pair must be more than collision_radius = {R} m"
            )
