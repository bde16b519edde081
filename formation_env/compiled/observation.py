"""The observation's base layout in compiled code (observation.observe per follower)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, clip, njit, wrap


class ObserveInputs(NamedTuple):
    """What the observation reads of the sensing record (the
    :class:`~formation_env.sensing.Sensing` fields of the same names): (B, F) float
    [m, rad, m/s, rad/s], ``connected`` (B, F) bool, the obstacle slots (B, F, K)."""

    distance: np.ndarray
    desired_distance: np.ndarray
    bearing: np.ndarray
    desired_bearing: np.ndarray
    heading_diff: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    leader_v: np.ndarray
    leader_omega: np.ndarray
    connected: np.ndarray  # bool
    obstacle_distance: np.ndarray
    obstacle_bearing: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray  # bool


@njit(**JIT_OPTIONS)
def observe_block(
    limit: float,
    D: float,
    tau: float,
    sensed: ObserveInputs,
    inner_torque: np.ndarray,
    out: np.ndarray,
) -> None:
    """observation.observe's base layout per (env, follower) into ``out[..., :n]``
    (B, F, obs) float32 (n = 15 + 5 K; the rest is left as it is); ``limit`` the clip,
    ``D`` the communication range [m], ``tau`` the torque limit [N m]."""
    distance, desired_distance = sensed.distance, sensed.desired_distance
    bearing, desired_bearing = sensed.bearing, sensed.desired_bearing
    heading_diff, v, omega = sensed.heading_diff, sensed.v, sensed.omega
    leader_v, leader_omega, connected = sensed.leader_v, sensed.leader_omega, sensed.connected
    o_dist, o_bear = sensed.obstacle_distance, sensed.obstacle_bearing
    o_rad, o_mask = sensed.obstacle_radius, sensed.obstacle_mask
    lim = limit
    for b in range(distance.shape[0]):
        for f in range(distance.shape[1]):
            e_psi = wrap(bearing[b, f] - desired_bearing[b, f])
            th = heading_diff[b, f]
            feats = (
                distance[b, f] - desired_distance[b, f],
                math.sin(e_psi),
                math.cos(e_psi),
                math.sin(th),
                math.cos(th),
                v[b, f],
                omega[b, f],
                leader_v[b, f],
                leader_omega[b, f],
                1.0 if connected[b, f] else 0.0,
                distance[b, f] / D,
                desired_distance[b, f] / D,
                desired_bearing[b, f] / (math.pi / 2),
                inner_torque[b, f, 0] / tau,
                inner_torque[b, f, 1] / tau,
            )
            i = 0
            for x in feats:
                out[b, f, i] = clip(x, -lim, lim)
                i += 1
            for k in range(o_dist.shape[2]):
                m = 1.0 if o_mask[b, f, k] else 0.0
                slot = (
                    m,
                    o_dist[b, f, k] / D,
                    math.sin(o_bear[b, f, k]) * m,
                    math.cos(o_bear[b, f, k]) * m,
                    o_rad[b, f, k] / D,
                )
                for x in slot:
                    out[b, f, i] = clip(x, -lim, lim)
                    i += 1


__all__ = ["observe_block"]
