"""Physics against closed forms: eq. (1) kinematics, eq. (2) dynamics (both readings), RK4
order, and eq. (5) along a trajectory simulated by the full environment.

Plant rows (formation_env.dynamics):
    h_v v' = c_v w^2 - d_vv v - d_vw w + b_v (tau_r + tau_l)
    h_w w' = -c_w w v - d_wv v - d_ww w + b_w (tau_r - tau_l)
With d11 = d22 (the nominal robot) the cross dampings d_vw, d_wv vanish, so
- equal torques tau from rest: w stays 0 and v(t) = v_ss (1 - exp(-t d_vv / h_v)),
  v_ss = 2 b_v tau / d_vv;
- zero torque from v0: v(t) = v0 exp(-t d_vv / h_v), x(t) = v0 (h_v/d_vv)(1 - exp(.));
- opposite torques (+tau, -tau): NOT pure rotation. The centrifugal coupling c_v w^2
  drives v, and v feeds back through -c_w w v, so the steady state solves
      v* = c_v w*^2 / d_vv,   (c_v c_w / d_vv) w*^3 + d_ww w* = 2 b_w tau,
  a cubic with exactly one real root (its left side is increasing), strictly below the
  uncoupled value 2 b_w tau / d_ww.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import quiet

from formation_env.config import RobotParams
from formation_env.core import FormationSim
from formation_env.dynamics import (
    follower_derivative,
    leader_derivative,
    plant_coefficients,
    rk4_followers,
    rk4_leader,
)
from formation_env.geometry import distance_bearing, rear_axle_point, relative_rates, wrap_angle

A = RobotParams().axle_offset
KINDS = ("printed", "physical")


def coeffs(kind: str):
    return plant_coefficients(kind, RobotParams())


def no_disturbance(t: np.ndarray) -> np.ndarray:
    return np.zeros((t.shape[0], 2))


def integrate(
    kind: str,
    torque,
    state0,
    t_end: float,
    h: float,
    disturbance=no_disturbance,
    record: tuple[float, ...] = (),
) -> tuple[np.ndarray, dict[float, np.ndarray]]:
    """RK4 a single robot (batch of one) under a constant torque; states at ``record`` times."""
    k = coeffs(kind)
    s = np.asarray(state0, dtype=float).reshape(1, 5)
    tau = np.asarray(torque, dtype=float).reshape(1, 2)
    t = np.zeros(1)
    marks = {int(round(r / h)): r for r in record}
    seen: dict[float, np.ndarray] = {}
    for n in range(1, int(round(t_end / h)) + 1):
        s = rk4_followers(s, tau, disturbance, t, h, k, A)
        t = t + h
        if n in marks:
            seen[marks[n]] = s[0].copy()
    return s[0], seen


def time_constant_v(kind: str) -> float:
    k = coeffs(kind)
    return float(k.h_v / k.d_vv)


# ----------------------------------------------------------------------------- coefficients
def test_printed_coefficients_match_the_paper():
    """Eq. (2) as printed, hand-computed from the robot parameters of Fukao et al. 2000 (the
    defaults of RobotParams)."""
    p = RobotParams()
    r, b, a, mc, mw = p.wheel_radius, p.half_track, p.axle_offset, p.body_mass, p.wheel_mass
    m = mc + 2 * mw
    inertia = mc * a**2 + 2 * mw * b**2 + p.body_inertia + 2 * p.wheel_diameter_inertia
    assert m == pytest.approx(32.0) and inertia == pytest.approx(19.455)
    c = r**2 * mc * a / (2 * b)
    k = coeffs("printed")
    expected = dict(
        h_v=0.5 * r**2 * m + p.wheel_inertia,
        h_w=0.5 * r**2 * m + r**2 / (2 * b**2) * inertia + p.wheel_inertia,
        c_v=b * c,
        c_w=c / b,
        d_vv=0.5 * 5.0,
        d_vw=0.0,
        d_wv=0.0,
        d_ww=0.5 * 5.0,
        b_v=r / 2,
        b_w=r / (2 * b),
    )
    for name, val in expected.items():
        assert float(getattr(k, name)) == pytest.approx(val, rel=1e-12, abs=1e-15), name
    # in both readings of eq. (2): v' = 0.205 (tau_r + tau_l) per N m
    for kind in KINDS:
        kk = coeffs(kind)
        assert float(kk.b_v / kk.h_v) == pytest.approx(0.205, rel=0.01), kind


def test_physical_coefficients_match_literature():
    k = coeffs("physical")
    assert float(k.h_v) == pytest.approx(32.444, abs=1e-3)
    assert float(k.h_w) == pytest.approx(19.705, abs=1e-3)
    assert float(k.c_v) == pytest.approx(9.0) and float(k.c_w) == pytest.approx(9.0)
    assert float(k.b_v) == pytest.approx(6.667, abs=1e-3) and float(k.b_w) == pytest.approx(5.0)
    assert float(k.d_vv) == 5.0 and float(k.d_ww) == 5.0


def test_unequal_damping_gives_cross_terms():
    p = RobotParams(damping_v=7.0, damping_w=3.0)
    k = plant_coefficients("printed", p)
    assert float(k.d_vw) == pytest.approx(0.5 * 0.5 * p.half_track * 4.0)
    assert float(k.d_wv) == pytest.approx(0.5 * 4.0 / (2 * p.half_track))
    assert float(k.d_vv) == pytest.approx(0.5 * 0.5 * 10.0)


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("kind", KINDS)
def test_equal_torque_first_order_speed(kind):
    k = coeffs(kind)
    T = time_constant_v(kind)
    tau = 2.0
    v_ss = float(k.b_v) * 2 * tau / float(k.d_vv)
    h = T / 100
    times = (0.25 * T, T, 3 * T, 10 * T)
    final, seen = integrate(kind, [tau, tau], np.zeros(5), 10 * T, h, record=times)
    for t, s in seen.items():
        expected = v_ss * (1.0 - np.exp(-t / T))
        assert s[3] == pytest.approx(expected, rel=1e-8, abs=1e-10 * v_ss), t
        # position: x(t) = v_ss (t - T (1 - exp(-t/T))) (theta stays 0, CoM moves with v)
        assert s[0] == pytest.approx(v_ss * (t - T * (1 - np.exp(-t / T))), rel=1e-7, abs=1e-10)
        assert s[1] == 0.0 and s[2] == 0.0 and s[4] == 0.0  # no rotation at all
    assert final[3] == pytest.approx(v_ss, rel=1e-4)


@pytest.mark.parametrize("kind", KINDS)
def test_zero_torque_decay(kind):
    T = time_constant_v(kind)
    v0 = 0.8
    h = T / 100
    times = (0.5 * T, 2 * T, 5 * T)
    _, seen = integrate(kind, [0.0, 0.0], [0, 0, 0, v0, 0], 5 * T, h, record=times)
    for t, s in seen.items():
        assert s[3] == pytest.approx(v0 * np.exp(-t / T), rel=1e-8), t
        assert s[0] == pytest.approx(v0 * T * (1 - np.exp(-t / T)), rel=1e-8), t
        assert s[4] == 0.0


def steady_rotation(kind: str, tau: float) -> tuple[float, float]:
    """(v*, w*) of the opposite-torque steady state with the coupling terms."""
    k = coeffs(kind)
    cv, cw, dvv, dww, bw = (float(getattr(k, n)) for n in ("c_v", "c_w", "d_vv", "d_ww", "b_w"))
    roots = np.roots([cv * cw / dvv, 0.0, dww, -2 * bw * tau])
    real = roots[np.abs(roots.imag) < 1e-9].real
    assert real.size == 1
    w = float(real[0])
    return cv * w * w / dvv, w


@pytest.mark.parametrize(
    "kind,tau,t_end,h", [("printed", 50.0, 15.0, 0.005), ("physical", 1.0, 120.0, 0.02)]
)
def test_opposite_torques_steady_state_with_coupling(kind, tau, t_end, h):
    k = coeffs(kind)
    v_star, w_star = steady_rotation(kind, tau)
    uncoupled = float(k.b_w) * 2 * tau / float(k.d_ww)
    # the coupling matters at this torque: the steady omega is clearly below the uncoupled one
    assert w_star < 0.97 * uncoupled
    final, _ = integrate(kind, [tau, -tau], np.zeros(5), t_end, h)
    assert final[4] == pytest.approx(w_star, rel=1e-6)
    assert final[3] == pytest.approx(v_star, rel=1e-5)  # not pure rotation: v* > 0
    assert final[3] > 0.1
    # the state is at rest in (v, w): the derivative vanishes
    d = follower_derivative(final[None], np.array([[tau, -tau]]), np.zeros((1, 2)), k, A)[0]
    assert abs(d[3]) < 1e-5 and abs(d[4]) < 1e-5


@pytest.mark.parametrize("kind", KINDS)
def test_steady_rotation_circle_kinematics(kind):
    """At the steady state the rear-axle point circles with radius v*/w* and the centre of
    mass with radius sqrt((v*/w*)^2 + a^2) about the same fixed centre."""
    tau = 50.0 if kind == "printed" else 1.0
    v, w = steady_rotation(kind, tau)
    k = coeffs(kind)
    s = np.array([[0.0, 0.0, 0.3, v, w]])
    t = np.zeros(1)
    h = 0.002 if kind == "printed" else 0.01
    centres, radii = [], []
    for _ in range(400):
        s = rk4_followers(s, np.array([[tau, -tau]]), no_disturbance, t, h, k, A)
        t = t + h
        x, y, th = s[0, :3]
        xb, yb = rear_axle_point(x, y, th, A)
        cx, cy = xb - (v / w) * np.sin(th), yb + (v / w) * np.cos(th)
        centres.append((cx, cy))
        radii.append(np.hypot(x - cx, y - cy))
    centres = np.array(centres)
    assert np.ptp(centres, axis=0).max() < 1e-6
    np.testing.assert_allclose(radii, np.hypot(v / w, A), rtol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_rk4_fourth_order(kind):
    """Nonlinear, non-autonomous case (a smooth disturbance evaluated at RK4's stage times):
    halving h cuts the global error ~16x."""
    tau = [3.0, 1.0] if kind == "printed" else [0.3, -0.2]
    t_end = 1.0 if kind == "printed" else 20.0
    h0 = 0.04 if kind == "printed" else 0.4

    def dist(t):
        return np.stack([np.sin(3 * t), np.cos(2 * t)], axis=-1)

    x0 = [0.0, 0.0, 0.0, 0.2, 0.1]
    ref, _ = integrate(kind, tau, x0, t_end, h0 / 32, disturbance=dist)
    errs = [
        np.abs(integrate(kind, tau, x0, t_end, h, disturbance=dist)[0] - ref).max()
        for h in (h0, h0 / 2, h0 / 4)
    ]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    for r in ratios:
        assert 12.0 < r < 20.0, (errs, ratios)


# ----------------------------------------------------------------------------- eq. (1)
def test_centre_of_mass_velocity_eq1(rng):
    """CoM velocity = v [cos, sin] + a w [-sin, cos]; the rear-axle point has no lateral
    velocity (the nonholonomic constraint) and moves at v along the heading."""
    k = coeffs("printed")
    states = np.column_stack(
        [rng.normal(size=(50, 2)), rng.uniform(-np.pi, np.pi, 50), rng.normal(size=(50, 2))]
    )
    d = follower_derivative(states, rng.normal(size=(50, 2)), np.zeros((50, 2)), k, A)
    th, v, w = states[:, 2], states[:, 3], states[:, 4]
    np.testing.assert_allclose(d[:, 0], v * np.cos(th) - A * w * np.sin(th), rtol=1e-14)
    np.testing.assert_allclose(d[:, 1], v * np.sin(th) + A * w * np.cos(th), rtol=1e-14)
    np.testing.assert_allclose(d[:, 2], w, rtol=0)
    # rear-axle point velocity = CoM velocity - a w [-sin, cos]
    rear = d[:, :2] - A * w[:, None] * np.column_stack([-np.sin(th), np.cos(th)])
    lateral = -rear[:, 0] * np.sin(th) + rear[:, 1] * np.cos(th)
    along = rear[:, 0] * np.cos(th) + rear[:, 1] * np.sin(th)
    np.testing.assert_allclose(lateral, 0.0, atol=1e-12)
    np.testing.assert_allclose(along, v, atol=1e-12)
    # the leader uses the same kinematics
    ld = leader_derivative(states[:, :3], v, w, A)
    np.testing.assert_allclose(ld, d[:, :3], rtol=1e-14)


def test_rear_axle_point_has_no_lateral_slip_along_trajectory():
    k = coeffs("printed")
    s = np.array([[0.0, 0.0, 0.4, 0.3, 0.0]])
    t = np.zeros(1)
    h = 0.001
    rear = []
    for n in range(600):
        tau = np.array([[4.0 + 3 * np.sin(n * h * 5), 2.0]])
        s = rk4_followers(s, tau, no_disturbance, t, h, k, A)
        t = t + h
        rear.append((*rear_axle_point(s[0, 0], s[0, 1], s[0, 2], A), s[0, 2], s[0, 3]))
    rear = np.array(rear)
    vel = (rear[2:, :2] - rear[:-2, :2]) / (2 * h)
    th = rear[1:-1, 2]
    lateral = -vel[:, 0] * np.sin(th) + vel[:, 1] * np.cos(th)
    assert np.abs(lateral).max() < 1e-6
    np.testing.assert_allclose(
        vel[:, 0] * np.cos(th) + vel[:, 1] * np.sin(th), rear[1:-1, 3], atol=1e-5
    )
    assert np.abs(np.diff(th)).max() > 0  # it did turn


def test_leader_rk4_circle_exact():
    """Constant (v, w): the leader's rear-axle point moves on a circle of radius v/w."""
    v, w, h = 0.5, 0.4, 0.01
    pose = np.zeros((1, 3))
    t = np.zeros(1)
    vel = lambda tt: (np.full_like(tt, v), np.full_like(tt, w))  # noqa: E731
    for _ in range(500):
        pose = rk4_leader(pose, vel, t, h, A)
        t = t + h
    th = 5.0 * w
    xb, yb = rear_axle_point(pose[0, 0], pose[0, 1], pose[0, 2], A)
    x0b, y0b = -A, 0.0  # rear-axle point at t = 0
    assert pose[0, 2] == pytest.approx(th, abs=1e-12)
    assert xb == pytest.approx(x0b + v / w * np.sin(th), abs=1e-9)
    assert yb == pytest.approx(y0b + v / w * (1 - np.cos(th)), abs=1e-9)


# ----------------------------------------------------------------------------- eq. (5)
def test_eq5_relative_rates_along_simulated_trajectory():
    """Numerically differentiate d_ij and psi_ij along an env trajectory (1 ms steps, a
    turning leader, a follower-follower edge) and compare with geometry.relative_rates."""
    h = 0.001
    cfg = quiet(
        **{
            "sim.physics_dt": h,
            "sim.controller_dt": h,
            "sim.env_dt": h,
            "sim.duration": 1.0,
            "action.mode": "torque",
            "leader.kind": "sinusoid",
            "leader.turn_rate": 0.8,
            "leader.period": 2.0,
            "leader.ramp_time": 0.2,
            "initial.bearing_offset": 0.3,
            "initial.heading_offset": 0.4,
            "initial.distance_offset": 0.3,
        }
    )
    sim = FormationSim(cfg, batch_size=2, controller=None)
    sim.reset([1, 2])
    parents = sim.parents
    d_hist, p_hist, rates = [], [], []
    for n in range(400):
        poses, vel = sim.robot_arrays()
        lp, fp = poses[:, parents], poses[:, 1:]
        d, psi = distance_bearing(lp, fp, A)
        theta_ij = wrap_angle(lp[..., 2] - fp[..., 2])
        rates.append(
            relative_rates(
                d,
                psi,
                theta_ij,
                vel[:, 1:, 0],
                vel[:, 1:, 1],
                vel[:, parents, 0],
                vel[:, parents, 1],
                A,
            )
        )
        d_hist.append(d)
        p_hist.append(psi)
        t = n * h
        action = np.stack(
            [0.3 + 0.2 * np.sin(7 * t + np.arange(3)), 0.3 + 0.2 * np.cos(5 * t + np.arange(3))],
            axis=-1,
        )
        sim.step(np.broadcast_to(action, (2, 3, 2)))
    d_hist, p_hist = np.array(d_hist), np.unwrap(np.array(p_hist), axis=0)
    d_dot = np.array([r[0] for r in rates])
    p_dot = np.array([r[1] for r in rates])
    fd_d = (d_hist[2:] - d_hist[:-2]) / (2 * h)
    fd_p = (p_hist[2:] - p_hist[:-2]) / (2 * h)
    assert np.abs(d_dot).max() > 0.05 and np.abs(p_dot).max() > 0.05  # a real motion
    np.testing.assert_allclose(fd_d, d_dot[1:-1], atol=2e-5)
    np.testing.assert_allclose(fd_p, p_dot[1:-1], atol=2e-5)


def test_eq5_random_states_against_finite_differences(rng):
    """Same identity on random configurations (pure kinematics, small dt)."""
    n = 200
    leader = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    follower = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    vl, wl = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    vf, wf = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    d, psi = distance_bearing(leader, follower, A)
    keep = d > 0.5
    dt = 1e-6

    def moved(sign):
        lp = leader + sign * dt * leader_derivative(leader, vl, wl, A)
        fp = follower + sign * dt * leader_derivative(follower, vf, wf, A)
        return distance_bearing(lp, fp, A)

    (d1, p1), (d0, p0) = moved(+1), moved(-1)
    theta_ij = wrap_angle(leader[:, 2] - follower[:, 2])
    dd, pd = relative_rates(d, psi, theta_ij, vf, wf, vl, wl, A)
    np.testing.assert_allclose(((d1 - d0) / (2 * dt))[keep], dd[keep], atol=1e-5)
    np.testing.assert_allclose((wrap_angle(p1 - p0) / (2 * dt))[keep], pd[keep], atol=1e-4)


# ----------------------------------------------------------------------------- actuation
class Recorder:
    """Inner loop returning a different torque at every tick; records what it was given."""

    def __init__(self):
        self.calls: list[tuple[float, float]] = []
        self.funnel_violation = np.zeros((1, 3), bool)

    def reset(self, mask, sensing):
        self.calls.clear()

    def step(self, sensing, dt):
        self.calls.append((float(sensing.time[0]), dt))
        n = len(self.calls)
        return np.full(sensing.distance.shape + (2,), float(n))


def test_inner_loop_period_and_residual_composition():
    cfg = quiet(
        **{
            "sim.physics_dt": 0.005,
            "sim.controller_dt": 0.02,
            "sim.env_dt": 0.1,
            "action.residual_scale": 0.5,
            "action.torque_limit": 10.0,
        }
    )
    ctl = Recorder()
    sim = FormationSim(cfg, controller=ctl)
    sim.reset([0])
    a = np.zeros((1, 3, 2))
    a[0, :, 0] = 0.4
    sim.step(a)
    # 20 sub-steps, a tick every 4: at t = 0, 0.02, ..., 0.08, each with dt = controller_dt
    np.testing.assert_allclose([c[0] for c in ctl.calls], [0.0, 0.02, 0.04, 0.06, 0.08], atol=1e-12)
    assert all(c[1] == 0.02 for c in ctl.calls)
    # commanded = inner (5 at the last tick) + residual_scale * tau_max * a, held all step
    np.testing.assert_array_equal(sim.state.inner_torque[0], np.full((3, 2), 5.0))
    np.testing.assert_array_equal(sim.state.commanded_torque[0, :, 0], 5.0 + 0.5 * 10.0 * 0.4)
    np.testing.assert_array_equal(sim.state.commanded_torque[0, :, 1], 5.0)
    # squared-torque sum: 4 sub-steps at each inner value n = 1..5
    expected = sum(4 * (n + 2.0) ** 2 for n in range(1, 6))
    assert sim.state.stats.torque_sq_sum[0, 0, 0] == pytest.approx(expected)


def test_saturation_clips_the_sum():
    cfg = quiet(
        **{
            "sim.physics_dt": 0.005,
            "sim.controller_dt": 0.005,
            "sim.env_dt": 0.05,
            "action.residual_scale": 1.0,
            "action.torque_limit": 6.0,
            "action.saturate": True,
        }
    )
    sim = FormationSim(cfg, controller=Recorder())
    sim.reset([0])
    sim.step(np.full((1, 3, 2), -0.5))  # inner 10 at the last tick, residual -3 -> 7 -> 6
    np.testing.assert_array_equal(sim.state.commanded_torque[0], np.full((3, 2), 6.0))
    sim.step(np.full((1, 3, 2), -1.0))  # inner 20, residual -6 -> 14 -> 6
    np.testing.assert_array_equal(sim.state.applied_torque[0], np.full((3, 2), 6.0))


def test_torque_mode_ignores_the_inner_loop():
    cfg = quiet(**{"action.mode": "torque", "action.torque_limit": 12.0})
    ctl = Recorder()
    sim = FormationSim(cfg, controller=ctl)
    sim.reset([0])
    sim.step(np.full((1, 3, 2), 0.25))
    assert ctl.calls == []
    np.testing.assert_array_equal(sim.state.commanded_torque[0], np.full((3, 2), 3.0))
    np.testing.assert_array_equal(sim.state.inner_torque[0], np.zeros((3, 2)))
