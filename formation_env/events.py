"""Constraint events checked at every physics sub-step, and the range graph.

Robots are indexed 0 = root leader, k + 1 = follower k; positions (B, N, 2) are centres
of mass. Pairwise checks are one vectorised (B, N, N) computation: no Python loop over
pairs, so large formations stay cheap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_env.compiled import jit
from formation_env.compiled.events import lambda2_jacobi
from formation_env.geometry import rear_axle_point

JACOBI_MAX_ROBOTS = 24
"""algebraic_connectivity(fast=True) uses the compiled Jacobi solver up to this many
robots; larger graphs go to LAPACK (numpy.linalg.eigvalsh)."""


@dataclass(frozen=True)
class Events:
    """One sub-step's constraint state.

    edge_distance: (B, F) d_ij, leader rear-axle point to follower CoM [m].
    connected: (B, F) d_ij < D.
    robot_collision: (B, N) bool, the robot is closer than R_m to any other robot (CoM).
    clearance: (B, N) min over obstacles of centre distance - radius - R_m [m]
        (+inf without obstacles); negative violates objective (3).
    """

    edge_distance: np.ndarray
    connected: np.ndarray
    robot_collision: np.ndarray
    clearance: np.ndarray


def pair_distances(pos: np.ndarray) -> np.ndarray:
    """(B, N, N) centre distances, +inf on the diagonal."""
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    d = np.sqrt(np.sum(diff * diff, axis=-1))
    n = pos.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


def obstacle_geometry(
    pos: np.ndarray, obstacles: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre offsets (B, N, K, 2), centre distances (B, N, K) and surface distances."""
    delta = obstacles[:, None, :, :2] - pos[:, :, None, :]
    centre = np.sqrt(np.sum(delta * delta, axis=-1))
    return delta, centre, centre - obstacles[:, None, :, 2]


def compute_events(
    poses: np.ndarray,
    obstacles: np.ndarray,
    parents: np.ndarray,
    axle_offset: float,
    collision_radius: float,
    comm_range: float,
) -> Events:
    """Events for robot poses (B, N, 3) and obstacles (B, K, 3)."""
    pos = poses[..., :2]
    xb, yb = rear_axle_point(
        poses[:, parents, 0], poses[:, parents, 1], poses[:, parents, 2], axle_offset
    )
    edge = np.hypot(xb - poses[:, 1:, 0], yb - poses[:, 1:, 1])
    collision = np.any(pair_distances(pos) < collision_radius, axis=-1)
    if obstacles.shape[1]:
        _, _, surface = obstacle_geometry(pos, obstacles)
        clearance = np.min(surface, axis=-1) - collision_radius
    else:
        clearance = np.full(pos.shape[:2], np.inf)
    return Events(
        edge_distance=edge,
        connected=edge < comm_range,
        robot_collision=collision,
        clearance=clearance,
    )


def algebraic_connectivity(pos: np.ndarray, comm_range: float, fast: bool = False) -> np.ndarray:
    """lambda_2 of the Laplacian of the range graph (edge where centre distance < D), (B,).

    Positive iff the graph of all robots is connected. ``fast``: the compiled cyclic
    Jacobi eigenvalue solver :func:`formation_env.compiled.events.lambda2_jacobi` for up to
    :data:`JACOBI_MAX_ROBOTS` robots (numba installed; eigenvalues to ~1e-14 of LAPACK's)."""
    n = pos.shape[1]
    if fast and jit.AVAILABLE and 2 <= n <= JACOBI_MAX_ROBOTS:
        out = np.empty(pos.shape[0])
        lambda2_jacobi(jit.contiguous(pos), float(comm_range), out)
        return out
    adjacency = (pair_distances(pos) < comm_range).astype(float)
    laplacian = np.eye(pos.shape[1])[None] * adjacency.sum(axis=-1)[:, :, None] - adjacency
    if pos.shape[1] < 2:
        return np.zeros(pos.shape[0])
    lam2 = np.linalg.eigvalsh(laplacian)[:, 1]
    # round-off leaves ~1e-16 on disconnected graphs; the smallest nonzero lambda_2 of a
    # connected graph on N nodes is far above N * 1e-9
    return np.where(lam2 > 1e-9 * pos.shape[1], lam2, 0.0)
