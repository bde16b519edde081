"""The leader-follower geometry in compiled code (geometry.distance_bearing per follower)."""

from __future__ import annotations

import math

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, njit, wrap


@njit(**JIT_OPTIONS)
def distance_bearing_block(
    poses: np.ndarray,
    parents: np.ndarray,
    axle_offset: float,
    distance: np.ndarray,
    bearing: np.ndarray,
) -> None:
    """d_ij [m] and psi_ij [rad] of every follower into ``distance``, ``bearing`` (B, F),
    from ``poses`` (B, N, 3) (robot 0 the root leader, follower f is robot f + 1) and the
    leader index of each follower ``parents`` (F,) int64; the formulas and the order of
    operations of :func:`formation_env.geometry.distance_bearing`."""
    for b in range(poses.shape[0]):
        for f in range(parents.shape[0]):
            p = parents[f]
            theta = poses[b, p, 2]
            dx = (poses[b, p, 0] - axle_offset * math.cos(theta)) - poses[b, f + 1, 0]
            dy = (poses[b, p, 1] - axle_offset * math.sin(theta)) - poses[b, f + 1, 1]
            distance[b, f] = math.hypot(dx, dy)
            bearing[b, f] = wrap(theta - math.atan2(dy, dx))


@njit(**JIT_OPTIONS)
def follower_poses(
    poses: np.ndarray, parents: np.ndarray, pose: np.ndarray, leader_pose: np.ndarray
) -> None:
    """Every follower's pose and its leader's pose into ``pose``, ``leader_pose`` (B, F, 3),
    headings wrapped to (-pi, pi] (geometry.wrap_angle), from ``poses`` (B, N, 3)
    (robot 0 the root leader) and ``parents`` (F,) int64."""
    for b in range(poses.shape[0]):
        for f in range(parents.shape[0]):
            p = parents[f]
            for j in range(2):
                pose[b, f, j] = poses[b, f + 1, j]
                leader_pose[b, f, j] = poses[b, p, j]
            pose[b, f, 2] = wrap(poses[b, f + 1, 2])
            leader_pose[b, f, 2] = wrap(poses[b, p, 2])


__all__ = ["distance_bearing_block", "follower_poses"]
