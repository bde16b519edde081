"""The observation's base layout in compiled code (observation.observe per follower)."""

from __future__ import annotations

import math

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, clip, njit, wrap


@njit(**JIT_OPTIONS)
def observe_block(
    limit: float,
    D: float,
    tau: float,
    distance: np.ndarray,
    desired_distance: np.ndarray,
    bearing: np.ndarray,
    desired_bearing: np.ndarray,
    heading_diff: np.ndarray,
    v: np.ndarray,
    omega: np.ndarray,
    leader_v: np.ndarray,
    leader_omega: np.ndarray,
    connected: np.ndarray,
    o_dist: np.ndarray,
    o_bear: np.ndarray,
    o_rad: np.ndarray,
    o_mask: np.ndarray,
    inner_torque: np.ndarray,
    out: np.ndarray,
) -> None:
    """observation.observe's base layout per (env, follower) into ``out[..., :n]``
    (B, F, obs) float32 (n = 15 + 5 K; the rest is left as it is)."""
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
