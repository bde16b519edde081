"""Robot kinematics (1) and dynamics (2), integrated with fixed-step RK4.

Follower state (..., 5) = [x, y, theta, v, omega]: centre-of-mass position [m], heading
[rad] (unwrapped), rear-axle linear velocity [m/s], angular velocity [rad/s].

Eq. (2), H eta_dot = -C(eta) eta - D eta + tau_d + B tau_f, is stored per robot as the
scalar coefficients of its two rows (H diagonal in both readings):

    h_v v_dot = c_v w^2 - D_vv v - D_vw w + B_v (tau_r + tau_l) + tau_dv
    h_w w_dot = -c_w w v - D_wv v - D_ww w + B_w (tau_r - tau_l) + tau_dw

with tau_d = B w_d (the disturbance in wheel-torque units, N m). ``printed`` is the
paper's matrices as printed; ``physical`` is the (v, omega)-space model derived from
the wheel-space model (see docs/paper_mapping.md for the derivation and the differences).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from formation_env.config import RobotParams

DIVERGENCE_LIMIT = 1e6
"""|state| above this (m, rad, m/s, rad/s) counts as a numerical blow-up: the simulator
keeps that environment's last finite state and ends its episode."""

COEFFICIENT_NAMES = ("h_v", "h_w", "c_v", "c_w", "d_vv", "d_vw", "d_wv", "d_ww", "b_v", "b_w")


@dataclass(frozen=True)
class PlantCoefficients:
    """Row coefficients of eq. (2), each an array of shape (...,) (e.g. (B, F))."""

    h_v: np.ndarray
    h_w: np.ndarray
    c_v: np.ndarray
    c_w: np.ndarray
    d_vv: np.ndarray
    d_vw: np.ndarray
    d_wv: np.ndarray
    d_ww: np.ndarray
    b_v: np.ndarray
    b_w: np.ndarray


def plant_coefficients(kind: str, p: dict[str, np.ndarray] | RobotParams) -> PlantCoefficients:
    """Coefficients of (2) from physical parameters (scalars or arrays).

    ``p`` maps the :class:`RobotParams` field names to values.
    """
    if isinstance(p, RobotParams):
        p = {f.name: np.asarray(getattr(p, f.name), dtype=float) for f in fields(RobotParams)}
    m_c, m_w = p["body_mass"], p["wheel_mass"]
    r, b, a = p["wheel_radius"], p["half_track"], p["axle_offset"]
    i_w = p["wheel_inertia"]
    m = m_c + 2.0 * m_w
    inertia = m_c * a**2 + 2.0 * m_w * b**2 + p["body_inertia"] + 2.0 * p["wheel_diameter_inertia"]
    d11, d22 = p["damping_v"], p["damping_w"]
    one = np.ones_like(np.asarray(m, dtype=float))
    if kind == "printed":
        c = r**2 * m_c * a / (2.0 * b)
        d1 = 0.5 * (d11 + d22)
        d2 = 0.5 * b * (d11 - d22)
        d3 = (d11 - d22) / (2.0 * b)
        return PlantCoefficients(
            h_v=0.5 * r**2 * m + i_w,
            h_w=0.5 * r**2 * m + r**2 / (2.0 * b**2) * inertia + i_w,
            c_v=b * c,
            c_w=c / b,
            d_vv=0.5 * d1,
            d_vw=0.5 * d2,
            d_wv=0.5 * d3,
            d_ww=0.5 * d1,
            b_v=0.5 * r * one,
            b_w=r / (2.0 * b) * one,
        )
    if kind == "physical":
        return PlantCoefficients(
            h_v=m + 2.0 * i_w / r**2,
            h_w=inertia + 2.0 * b**2 * i_w / r**2,
            c_v=m_c * a * one,
            c_w=m_c * a * one,
            d_vv=d11 * one,
            d_vw=0.0 * one,
            d_wv=0.0 * one,
            d_ww=d22 * one,
            b_v=one / r,
            b_w=b / r * one,
        )
    raise ValueError(f"model.kind must be one of ('printed', 'physical'); got {kind!r}")


def follower_derivative(
    state: np.ndarray,
    torque: np.ndarray,
    disturbance: np.ndarray,
    k: PlantCoefficients,
    axle_offset: float,
) -> np.ndarray:
    """d/dt of follower states (..., 5) under applied wheel torques (..., 2) [N m] and the
    wheel-torque-equivalent disturbance (..., 2) [N m]."""
    theta, v, w = state[..., 2], state[..., 3], state[..., 4]
    cos, sin = np.cos(theta), np.sin(theta)
    u = torque + disturbance
    out = np.empty_like(state)
    out[..., 0] = v * cos - axle_offset * w * sin  # (1)
    out[..., 1] = v * sin + axle_offset * w * cos
    out[..., 2] = w
    out[..., 3] = (
        k.c_v * w * w - k.d_vv * v - k.d_vw * w + k.b_v * (u[..., 0] + u[..., 1])
    ) / k.h_v
    out[..., 4] = (
        -k.c_w * w * v - k.d_wv * v - k.d_ww * w + k.b_w * (u[..., 0] - u[..., 1])
    ) / k.h_w
    return out


def rk4_followers(
    state: np.ndarray,
    torque: np.ndarray,
    disturbance_fn,
    t: np.ndarray,
    h: float,
    k: PlantCoefficients,
    axle_offset: float,
) -> np.ndarray:
    """One RK4 step of length h [s]; torque held (zero-order hold); the disturbance is a
    function ``disturbance_fn(t) -> (..., 2)`` evaluated at the stage times."""
    w0 = disturbance_fn(t)
    wm = disturbance_fn(t + 0.5 * h)
    w1 = disturbance_fn(t + h)
    k1 = follower_derivative(state, torque, w0, k, axle_offset)
    k2 = follower_derivative(state + 0.5 * h * k1, torque, wm, k, axle_offset)
    k3 = follower_derivative(state + 0.5 * h * k2, torque, wm, k, axle_offset)
    k4 = follower_derivative(state + h * k3, torque, w1, k, axle_offset)
    return state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def leader_derivative(
    pose: np.ndarray, v: np.ndarray, w: np.ndarray, axle_offset: float
) -> np.ndarray:
    """d/dt of the kinematic leader pose (B, 3) with commanded v, omega (B,)."""
    cos, sin = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return np.stack([v * cos - axle_offset * w * sin, v * sin + axle_offset * w * cos, w], axis=-1)


def rk4_leader(
    pose: np.ndarray, velocity_fn, t: np.ndarray, h: float, axle_offset: float
) -> np.ndarray:
    """One RK4 step of the leader kinematics; ``velocity_fn(t) -> (v, omega)``."""
    v0, w0 = velocity_fn(t)
    vm, wm = velocity_fn(t + 0.5 * h)
    v1, w1 = velocity_fn(t + h)
    k1 = leader_derivative(pose, v0, w0, axle_offset)
    k2 = leader_derivative(pose + 0.5 * h * k1, vm, wm, axle_offset)
    k3 = leader_derivative(pose + 0.5 * h * k2, vm, wm, axle_offset)
    k4 = leader_derivative(pose + h * k3, v1, w1, axle_offset)
    return pose + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
