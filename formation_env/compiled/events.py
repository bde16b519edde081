"""Constraint events and the range graph's algebraic connectivity in compiled code
(events.py per environment)."""

from __future__ import annotations

import math

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, njit


@njit(**JIT_OPTIONS)
def collisions(pos: np.ndarray, collision_radius: float, hit: np.ndarray) -> None:
    """events.pair_distances < R_m, any over the others, for the N robots ``pos`` (N, 3)."""
    n = pos.shape[0]
    r2_hi = collision_radius * collision_radius * (1.0 + 1e-12)
    for i in range(n):
        hit[i] = False
    for i in range(n):
        xi, yi = pos[i, 0], pos[i, 1]
        for j in range(i + 1, n):
            dx = xi - pos[j, 0]
            dy = yi - pos[j, 1]
            s2 = dx * dx + dy * dy
            # sqrt only near the threshold: the comparison is exactly sqrt(s2) < R_m
            if s2 < r2_hi and math.sqrt(s2) < collision_radius:
                hit[i] = True
                hit[j] = True


@njit(inline="always", **JIT_OPTIONS)
def clearance(x: float, y: float, obstacles: np.ndarray, b: int, collision_radius: float) -> float:
    """events.compute_events clearance of one robot (+inf without obstacles)."""
    if obstacles.shape[1] == 0:
        return np.inf
    best = np.inf
    for k in range(obstacles.shape[1]):
        dx = obstacles[b, k, 0] - x
        dy = obstacles[b, k, 1] - y
        surface = math.sqrt(dx * dx + dy * dy) - obstacles[b, k, 2]
        if surface < best or surface != surface:
            best = surface
    return best - collision_radius


@njit(**JIT_OPTIONS)
def lambda2_jacobi(pos: np.ndarray, comm_range: float, out: np.ndarray) -> None:
    """algebraic_connectivity per environment: the range-graph Laplacian's eigenvalues by
    cyclic Jacobi rotations (until the off-diagonal mass is below 1e-30 of the total),
    the second smallest, zeroed below 1e-9 N as in the LAPACK path."""
    n = pos.shape[1]
    lap = np.empty((n, n))
    eig = np.empty(n)
    for b in range(pos.shape[0]):
        for i in range(n):
            lap[i, i] = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                dx = pos[b, i, 0] - pos[b, j, 0]
                dy = pos[b, i, 1] - pos[b, j, 1]
                w = 1.0 if math.sqrt(dx * dx + dy * dy) < comm_range else 0.0
                lap[i, j] = -w
                lap[j, i] = -w
                lap[i, i] += w
                lap[j, j] += w
        total = 0.0
        for i in range(n):
            for j in range(n):
                total += lap[i, j] * lap[i, j]
        for _sweep in range(100):
            off = 0.0
            for i in range(n):
                for j in range(i + 1, n):
                    off += lap[i, j] * lap[i, j]
            if off <= 1e-30 * total:
                break
            for p in range(n):
                for q in range(p + 1, n):
                    apq = lap[p, q]
                    if apq == 0.0:
                        continue
                    theta = (lap[q, q] - lap[p, p]) / (2.0 * apq)
                    t = (1.0 if theta >= 0.0 else -1.0) / (
                        abs(theta) + math.sqrt(theta * theta + 1.0)
                    )
                    c = 1.0 / math.sqrt(t * t + 1.0)
                    s = t * c
                    for k in range(n):  # columns p, q
                        akp, akq = lap[k, p], lap[k, q]
                        lap[k, p] = c * akp - s * akq
                        lap[k, q] = s * akp + c * akq
                    for k in range(n):  # rows p, q
                        apk, aqk = lap[p, k], lap[q, k]
                        lap[p, k] = c * apk - s * aqk
                        lap[q, k] = s * apk + c * aqk
        for i in range(n):
            eig[i] = lap[i, i]
        eig.sort()
        lam2 = eig[1]
        out[b] = lam2 if lam2 > 1e-9 * n else 0.0


__all__ = ["clearance", "collisions", "lambda2_jacobi"]
