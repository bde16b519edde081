"""Eq. (1)-(2) and RK4 of one robot in compiled code (dynamics.py per robot).

The plant coefficients of one follower are a (10,) vector in
``dynamics.COEFFICIENT_NAMES`` order (:data:`PLANT_FIELDS`). The formulas and their order
of operations are those of the numpy functions, so both paths agree to rounding.
"""

from __future__ import annotations

import math

import numpy as np

from formation_env.compiled.jit import JIT_OPTIONS, njit

PLANT_FIELDS = ("h_v", "h_w", "c_v", "c_w", "d_vv", "d_vw", "d_wv", "d_ww", "b_v", "b_w")
"""Fields of dynamics.PlantCoefficients in the order of a follower's coefficient vector."""


def plant_matrix(plant: object) -> np.ndarray:
    """(B, F, 10) coefficient vectors of a dynamics.PlantCoefficients."""
    return np.stack(
        [np.asarray(getattr(plant, name), dtype=np.float64) for name in PLANT_FIELDS], axis=-1
    )


@njit(inline="always", **JIT_OPTIONS)
def follower_rhs(
    th: float, v: float, w: float, u_sum: float, u_diff: float, a: float, k: np.ndarray
) -> tuple[float, float, float, float, float]:
    """dynamics.follower_derivative of one follower; ``k`` = its 10 coefficients,
    ``u_sum``/``u_diff`` = u_r +/- u_l [N m]."""
    return follower_rhs_trig(math.cos(th), math.sin(th), v, w, u_sum, u_diff, a, k)


@njit(inline="always", **JIT_OPTIONS)
def follower_rhs_trig(
    cs: float, sn: float, v: float, w: float, u_sum: float, u_diff: float, a: float, k: np.ndarray
) -> tuple[float, float, float, float, float]:
    """:func:`follower_rhs` with cos and sin of the heading already evaluated."""
    return (
        v * cs - a * w * sn,
        v * sn + a * w * cs,
        w,
        (k[2] * w * w - k[4] * v - k[5] * w + k[8] * u_sum) / k[0],
        (-k[3] * w * v - k[6] * v - k[7] * w + k[9] * u_diff) / k[1],
    )


@njit(inline="always", **JIT_OPTIONS)
def rk4_follower(
    x: np.ndarray,
    k: np.ndarray,
    tq0: float,
    tq1: float,
    d: np.ndarray,
    h: float,
    a: float,
    cs0: float,
    sn0: float,
) -> None:
    """dynamics.rk4_followers of one follower state ``x`` (5,) in place; ``d`` (3, 2) is the
    disturbance at t, t + h/2 and t + h; ``cs0``, ``sn0`` = cos, sin of the heading x[2]."""
    half_h = 0.5 * h
    x0, y0, th0, v0, w0 = x[0], x[1], x[2], x[3], x[4]
    u0, u1 = tq0 + d[0, 0], tq1 + d[0, 1]
    k1x, k1y, k1t, k1v, k1w = follower_rhs_trig(cs0, sn0, v0, w0, u0 + u1, u0 - u1, a, k)
    u0, u1 = tq0 + d[1, 0], tq1 + d[1, 1]
    k2x, k2y, k2t, k2v, k2w = follower_rhs(
        th0 + half_h * k1t, v0 + half_h * k1v, w0 + half_h * k1w, u0 + u1, u0 - u1, a, k
    )
    k3x, k3y, k3t, k3v, k3w = follower_rhs(
        th0 + half_h * k2t, v0 + half_h * k2v, w0 + half_h * k2w, u0 + u1, u0 - u1, a, k
    )
    u0, u1 = tq0 + d[2, 0], tq1 + d[2, 1]
    k4x, k4y, k4t, k4v, k4w = follower_rhs(
        th0 + h * k3t, v0 + h * k3v, w0 + h * k3w, u0 + u1, u0 - u1, a, k
    )
    sixth_h = h / 6.0
    x[0] = x0 + sixth_h * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    x[1] = y0 + sixth_h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
    x[2] = th0 + sixth_h * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
    x[3] = v0 + sixth_h * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    x[4] = w0 + sixth_h * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)


@njit(inline="always", **JIT_OPTIONS)
def leader_rhs(th: float, v: float, w: float, a: float) -> tuple[float, float, float]:
    """dynamics.leader_derivative of one pose heading ``th`` at (v, omega)."""
    cs, sn = math.cos(th), math.sin(th)
    return v * cs - a * w * sn, v * sn + a * w * cs, w


@njit(inline="always", **JIT_OPTIONS)
def rk4_leader(p: np.ndarray, vw: np.ndarray, h: float, a: float, cs0: float, sn0: float) -> None:
    """dynamics.rk4_leader of one pose ``p`` (3,) in place; ``vw`` (3, 2) = (v, omega)
    at t, t + h/2 and t + h; ``cs0``, ``sn0`` = cos, sin of the heading p[2]."""
    half_h = 0.5 * h
    x0, y0, th0 = p[0], p[1], p[2]
    v0, w0 = vw[0, 0], vw[0, 1]
    k1x, k1y, k1t = v0 * cs0 - a * w0 * sn0, v0 * sn0 + a * w0 * cs0, w0
    k2x, k2y, k2t = leader_rhs(th0 + half_h * k1t, vw[1, 0], vw[1, 1], a)
    k3x, k3y, k3t = leader_rhs(th0 + half_h * k2t, vw[1, 0], vw[1, 1], a)
    k4x, k4y, k4t = leader_rhs(th0 + h * k3t, vw[2, 0], vw[2, 1], a)
    sixth_h = h / 6.0
    p[0] = x0 + sixth_h * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    p[1] = y0 + sixth_h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
    p[2] = th0 + sixth_h * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)


__all__ = [
    "PLANT_FIELDS",
    "follower_rhs",
    "follower_rhs_trig",
    "leader_rhs",
    "plant_matrix",
    "rk4_follower",
    "rk4_leader",
]
