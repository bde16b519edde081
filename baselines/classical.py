"""A classical (non-PPC) leader-follower tracker: an l-psi kinematic law plus a PI
velocity loop on nominal parameters.

Kinematic layer (Desai-type l-psi law, raw errors, with the leader's velocity as
feed-forward): it asks the follower's share of eq. (5) to give

    d_dot   = -k_d (d - d_des) + d_des_dot
    psi_dot = -k_psi wrap(psi - psi_d) + psi_d_dot,

i.e. with u1 = -k_d e_d + d_des_dot - v_i cos psi and
u2 = -k_psi e_psi + psi_d_dot - omega_i + v_i sin(psi) / d,

    v_ref = -u1 cos phi + d u2 sin phi,   a omega_ref = u1 sin phi + d u2 cos phi,

the same inversion as (12)-(13) (there u1 = -k1 eps1, u2 = -k2 eps2 / d). References are
saturated. Dynamic layer: a PI loop per channel turns the velocity errors into wheel
torques through the NOMINAL inertias of (2) as printed (h1 = r^2 m / 2, h2 = h1 +
r^2 I / (2 b^2), wheel inertia neglected); damping, faults and disturbances are left to
the integrators. Shapes: (B, F) per follower, torques (B, F, 2) [N m] [right, left].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from baselines.funnel import wrap_angle
from formation_env.controller import ControllerContext
from formation_env.reference import shaped_bearing, shaped_distance
from formation_env.sensing import Sensing
from formation_env.validation import require_nonnegative, require_positive

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ClassicalConfig:
    """Gains of the classical tracker.

    Attributes:
        k_distance: k_d [1/s] > 0.
        k_bearing: k_psi [1/s] > 0.
        leader_feedforward: use the leader's v, omega (from its message) in u1, u2.
        max_speed: ``|v_ref|`` limit [m/s] > 0.
        max_turn_rate: ``|omega_ref|`` limit [rad/s] > 0.
        kp_linear, ki_linear: PI gains of the v loop [1/s], [1/s^2], > 0 / >= 0.
        kp_angular, ki_angular: PI gains of the omega loop [1/s], [1/s^2].
        integral_limit: anti-windup bound of each integrator, in acceleration units
            [m/s^2 or rad/s^2] > 0.
    """

    k_distance: float = 1.0
    k_bearing: float = 1.0
    leader_feedforward: bool = True
    max_speed: float = 2.0
    max_turn_rate: float = 3.0
    kp_linear: float = 10.0
    ki_linear: float = 25.0
    kp_angular: float = 10.0
    ki_angular: float = 25.0
    integral_limit: float = 20.0

    def __post_init__(self) -> None:
        for name in ("k_distance", "k_bearing", "max_speed", "max_turn_rate", "kp_linear",
                     "kp_angular", "integral_limit"):  # fmt: skip
            require_positive(name, getattr(self, name))
        for name in ("ki_linear", "ki_angular"):
            require_nonnegative(name, getattr(self, name))


def invert_relative_kinematics(
    u_distance: Array, u_bearing: Array, distance: Array, phi: Array, axle_offset: float
) -> tuple[Array, Array]:
    """(v, omega) whose share of eq. (5) is d_dot = u_distance, psi_dot = u_bearing.

    All arrays (B, F); ``phi`` = psi_ij - theta_ij [rad]; returns [m/s], [rad/s].
    """
    c, s = np.cos(phi), np.sin(phi)
    v = -u_distance * c + distance * u_bearing * s
    omega = (u_distance * s + distance * u_bearing * c) / axle_offset
    return v, omega


class VelocityPI:
    """Batched PI velocity loop (v, omega) -> wheel torques on nominal parameters."""

    def __init__(self, context: ControllerContext, config: ClassicalConfig) -> None:
        r, b = context.wheel_radius, context.half_track
        m, inertia = context.nominal_mass, context.nominal_inertia
        self.h_linear = 0.5 * r**2 * m  # nominal h1 of (2), I_w neglected
        self.h_angular = 0.5 * r**2 * m + r**2 * inertia / (2.0 * b**2)  # nominal h2
        self.b_linear = 0.5 * r  # B row 1: (r/2)(tau_r + tau_l)
        self.b_angular = r / (2.0 * b)  # B row 2: (r/(2b))(tau_r - tau_l)
        self.config = config
        self.integral = np.zeros((0, context.num_followers, 2))

    def reset(self, mask: np.ndarray, shape: tuple[int, int]) -> None:
        if self.integral.shape[:2] != shape:
            self.integral = np.zeros(shape + (2,))
        self.integral[mask] = 0.0

    def step(self, v_ref: Array, omega_ref: Array, v: Array, omega: Array, dt: float) -> Array:
        """Torques (B, F, 2) [N m] driving (v, omega) to the references."""
        c = self.config
        err = np.stack([v_ref - v, omega_ref - omega], axis=-1)
        ki = np.array([c.ki_linear, c.ki_angular])
        kp = np.array([c.kp_linear, c.kp_angular])
        self.integral = np.clip(self.integral + dt * ki * err, -c.integral_limit, c.integral_limit)
        accel = kp * err + self.integral  # desired [v_dot, omega_dot]
        total = self.h_linear * accel[..., 0] / self.b_linear  # tau_r + tau_l
        diff = self.h_angular * accel[..., 1] / self.b_angular  # tau_r - tau_l
        return np.stack([0.5 * (total + diff), 0.5 * (total - diff)], axis=-1)


class ClassicalController:
    """l-psi kinematic tracker + PI velocity loop (no funnels, no fault adaptation).

    ``funnel_violation`` stays False (the controller has no funnels).
    """

    def __init__(self, context: ControllerContext, config: ClassicalConfig | None = None) -> None:
        if not context.axle_offset > 0:
            raise ValueError(f"context.axle_offset must be > 0, got {context.axle_offset}")
        self.context = context
        self.config = ClassicalConfig() if config is None else config
        self.velocity_loop = VelocityPI(context, self.config)
        self.funnel_violation: np.ndarray = np.zeros((0, context.num_followers), dtype=bool)

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        """Zero the integrators of the masked environments (B,)."""
        shape = sensing.distance.shape
        mask = np.asarray(mask, dtype=bool)
        if self.funnel_violation.shape != shape:
            self.funnel_violation = np.zeros(shape, dtype=bool)
        self.funnel_violation[mask] = False
        self.velocity_loop.reset(mask, shape)

    def body_velocity_ref(self, sensing: Sensing) -> tuple[Array, Array]:
        """Unsaturated (v_ref, omega_ref) (B, F) of the l-psi law."""
        c = self.config
        d = np.maximum(np.asarray(sensing.distance, dtype=float), 1e-6)
        psi = np.asarray(sensing.bearing, dtype=float)
        phi = wrap_angle(psi - np.asarray(sensing.heading_diff, dtype=float))
        # the (possibly shaped) reference and its rate as feed-forward (reference mode)
        e_d = d - shaped_distance(sensing)
        e_psi = wrap_angle(
            psi - shaped_bearing(np.asarray(sensing.desired_bearing, float), sensing)
        )
        u1 = -c.k_distance * e_d + (sensing.desired_distance_rate + sensing.distance_offset_rate)
        u2 = -c.k_bearing * e_psi + (sensing.desired_bearing_rate + sensing.bearing_offset_rate)
        if c.leader_feedforward:
            u1 = u1 - sensing.leader_v * np.cos(psi)
            u2 = u2 - sensing.leader_omega + sensing.leader_v * np.sin(psi) / d
        return invert_relative_kinematics(u1, u2, d, phi, self.context.axle_offset)

    def _torque(self, v_ref: Array, omega_ref: Array, sensing: Sensing, dt: float) -> Array:
        c = self.config
        v_ref = np.clip(v_ref, -c.max_speed, c.max_speed)
        omega_ref = np.clip(omega_ref, -c.max_turn_rate, c.max_turn_rate)
        return self.velocity_loop.step(v_ref, omega_ref, sensing.v, sensing.omega, dt)

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Torques (B, F, 2) [N m], [right, left]."""
        v_ref, omega_ref = self.body_velocity_ref(sensing)
        return self._torque(v_ref, omega_ref, sensing, dt)
