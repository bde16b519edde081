"""The PPC law (8)-(22): identities, funnel start, saturation, projection, batching."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from baselines import CONTROLLERS, PPCConfig, PPCController, make_controller
from baselines.funnel import transform
from baselines.testing import follower_at, sensing_from_world
from formation_env.controller import ControllerContext, InnerController
from formation_env.geometry import distance_bearing

A = 0.3


def context(num_followers: int = 3) -> ControllerContext:
    return ControllerContext(
        num_followers=num_followers,
        parents=(0, 0, 1)[:num_followers] + (0,) * max(0, num_followers - 3),
        axle_offset=A,
        wheel_radius=0.15,
        half_track=0.75,
        nominal_mass=32.0,
        nominal_inertia=19.455,
        collision_radius=1.5,
        comm_range=5.0,
        torque_limit=30.0,
        control_period=0.01,
    )


def random_sensing(
    rng: np.random.Generator, b: int = 4, f: int = 3, spread: float = 0.6, obstacles=None
):
    """Followers scattered around slots (3 m, +-pi/4, 0) of leaders in random poses."""
    leader = np.concatenate(
        [rng.uniform(-5, 5, (b, f, 2)), rng.uniform(-np.pi, np.pi, (b, f, 1))], axis=-1
    )
    psi_d = np.broadcast_to(np.array([np.pi / 4, -np.pi / 4, 0.0])[:f], (b, f))
    d = 3.0 + rng.uniform(-spread, spread, (b, f))
    psi = psi_d + rng.uniform(-spread, spread, (b, f))
    heading = leader[..., 2] + rng.uniform(-spread, spread, (b, f))
    follower = follower_at(leader, d, psi, heading, A)
    fv = np.stack([rng.uniform(0, 1, (b, f)), rng.uniform(-0.3, 0.3, (b, f))], axis=-1)
    lv = np.stack([np.full((b, f), 0.5), rng.uniform(-0.1, 0.1, (b, f))], axis=-1)
    return (
        sensing_from_world(
            leader,
            follower,
            axle_offset=A,
            desired_distance=3.0,
            desired_bearing=psi_d,
            follower_velocity=fv,
            leader_velocity=lv,
            obstacles=obstacles,
        ),
        leader,
        follower,
    )


def test_protocol_and_factory():
    ctx = context()
    for name in CONTROLLERS:
        assert isinstance(make_controller(name, ctx), InnerController)
    assert make_controller("ppc", ctx).config.variant == "regularised"
    assert make_controller("ppc-printed", ctx).config.variant == "printed"
    assert make_controller("ppc-nonadaptive", ctx).config.adaptive is False
    assert make_controller("ppc", ctx, k_linear=7.0).config.k_linear == 7.0
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("pid", ctx)
    with pytest.raises(ValueError, match="k_lineer"):
        make_controller("ppc", ctx, k_lineer=1.0)


@pytest.mark.parametrize(
    "field,value",
    [
        ("variant", "exact"),
        ("k_distance", 0.0),
        ("effectiveness_min", 1.5),
        ("bearing_start", 4.0),
        ("distance_rate", -1.0),
        ("linear_end", np.nan),
    ],
)
def test_config_validation_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        PPCConfig(**{field: value})


def test_virtual_controls_give_prescribed_relative_rates():
    """(12)-(13) in (5): follower share of d_dot is -k1 eps1, of psi_dot -k2 eps2 / d.

    Checked by moving the follower's CoM along (1) with (v_nu, omega_nu) for a tiny time
    (leader at rest) and differencing the measured geometry."""
    rng = np.random.default_rng(1)
    ctrl = PPCController(context(), PPCConfig(k_distance=1.3, k_bearing=0.7))
    sensing, leader, follower = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    ctrl.bearing_filtered = sensing.bearing + rng.uniform(
        -0.3, 0.3, sensing.bearing.shape
    )  # e2 != 0
    err = ctrl._errors(sensing)
    eps = transform(err["z"])
    assert np.all(np.abs(eps[..., :2]) > 1e-3)
    v, w = err["v_virtual"], err["omega_virtual"]
    h = 1e-6
    th = follower[..., 2]
    moved = follower.copy()
    moved[..., 0] += h * (v * np.cos(th) - A * w * np.sin(th))  # (1)
    moved[..., 1] += h * (v * np.sin(th) + A * w * np.cos(th))
    moved[..., 2] += h * w
    d0, p0 = distance_bearing(leader, follower, A)
    d1, p1 = distance_bearing(leader, moved, A)
    d_dot = (d1 - d0) / h
    psi_dot = np.angle(np.exp(1j * (p1 - p0))) / h
    assert np.allclose(d_dot, -1.3 * eps[..., 0], atol=1e-4)
    assert np.allclose(psi_dot, -0.7 * eps[..., 1] / sensing.distance, atol=1e-4)


def test_start_widths_put_every_error_inside():
    rng = np.random.default_rng(2)
    ctrl = PPCController(
        context(), PPCConfig(start_margin=2.0, linear_floor=0.5, angular_floor=0.5)
    )
    sensing, _, _ = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    err = ctrl._errors(sensing)
    assert np.all(np.abs(err["z"]) < 1)
    assert np.allclose(err["z"][..., 1], 0.0)  # psi_f(0) = psi(0)
    assert np.allclose(err["z"][..., 2], 0.0)  # theta_a(0) = theta(0)
    w = err["w"]
    assert np.allclose(w[..., 3], np.maximum(2.0 * np.abs(err["e"][..., 3]) + 0.5, 1.0))
    assert np.allclose(w[..., 4], np.maximum(2.0 * np.abs(err["e"][..., 4]) + 0.5, 1.0))
    assert np.allclose(err["lo"], 3.0 - 1.5) and np.allclose(err["up"], 5.0 - 3.0)
    assert np.allclose(w[..., 1], np.pi)


def test_no_nan_outside_funnel_and_flag_is_sticky():
    rng = np.random.default_rng(3)
    ctx = context()
    for name in ("ppc", "ppc-printed", "ppc-nonadaptive"):
        ctrl = make_controller(name, ctx)
        sensing, leader, _ = random_sensing(rng)
        ctrl.reset(np.ones(4, bool), sensing)
        # env 0: follower inside R_m; env 1: beyond D; env 2: absurd velocity; env 3 fine
        d = sensing.distance.copy()
        d[0] = 1.0
        d[1] = 6.0
        v = sensing.v.copy()
        v[2] = 50.0
        bad = dataclasses.replace(sensing, distance=d, v=v)
        tau = ctrl.step(bad, 0.01)
        assert np.all(np.isfinite(tau)), name
        assert ctrl.funnel_violation[:3].any(axis=1).all(), name
        assert not ctrl.funnel_violation[3].any(), name
        for _ in range(3):  # back inside: the flag stays, still finite
            tau = ctrl.step(sensing, 0.01)
            assert np.all(np.isfinite(tau))
            for key in (
                "z",
                "eps",
                "bearing_ref",
                "effectiveness_estimate",
                "bias_estimate",
                "heading_error",
            ):
                assert np.all(np.isfinite(ctrl.diagnostics()[key])), (name, key)
        assert ctrl.funnel_violation[:3].any(axis=1).all()
        assert np.all(ctrl.diagnostics()["max_abs_z"][:3].max(axis=(1, 2)) >= 1.0)
        ctrl.reset(np.ones(4, bool), sensing)
        assert not ctrl.funnel_violation.any()


def test_torque_signs_follow_velocity_errors():
    """v below v_nu -> positive total torque; omega below omega_nu -> tau_r > tau_l."""
    rng = np.random.default_rng(4)
    ctrl = PPCController(context(), PPCConfig(adaptive=False))
    sensing, _, _ = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    err = ctrl._errors(sensing)
    slow = dataclasses.replace(sensing, v=err["v_virtual"] - 0.3, omega=err["omega_virtual"].copy())
    tau = ctrl.step(slow, 0.01)
    assert np.all(tau.sum(axis=-1) > 0)
    ctrl.reset(np.ones(4, bool), sensing)
    turning = dataclasses.replace(
        sensing, v=err["v_virtual"].copy(), omega=err["omega_virtual"] - 0.3
    )
    tau = ctrl.step(turning, 0.01)
    assert np.all(tau[..., 0] - tau[..., 1] > 0)


def test_printed_inverse_is_singular_regularised_is_not():
    ctx = context()
    printed = make_controller("ppc-printed", ctx)
    reg = make_controller("ppc", ctx, regularisation=0.05)
    x = np.array([1e-4, 0.2, -1e-4])
    assert np.allclose(printed._inverse(x), 1.0 / x)
    assert np.allclose(reg._inverse(x), x / (x**2 + 0.05))
    assert np.abs(reg._inverse(x)).max() <= 1 / (2 * np.sqrt(0.05)) + 1e-12


def test_projection_bounds_estimates_and_nonadaptive_freezes():
    rng = np.random.default_rng(5)
    ctx = context()
    ctrl = make_controller("ppc", ctx, effectiveness_min=0.3, bias_max=2.0)
    frozen = make_controller("ppc-nonadaptive", ctx)
    sensing, _, _ = random_sensing(rng)
    for c in (ctrl, frozen):
        c.reset(np.ones(4, bool), sensing)
    # hold a large persistent velocity error: the estimates run into their bounds
    lagging = dataclasses.replace(sensing, v=sensing.v - 0.8, omega=sensing.omega + 0.5)
    for _ in range(400):
        ctrl.step(lagging, 0.01)
        frozen.step(lagging, 0.01)
    rho, zeta = ctrl.effectiveness_estimate, ctrl.bias_estimate
    assert rho.min() >= 0.3 - 1e-12 and rho.max() <= 1.0
    assert np.abs(zeta).max() <= 2.0 + 1e-12
    assert np.isclose(rho.min(), 0.3) and np.isclose(np.abs(zeta).max(), 2.0)  # bounds active
    assert np.all(frozen.effectiveness_estimate == 1.0) and np.all(frozen.bias_estimate == 0.0)


def test_bearing_filter_is_first_order_lag():
    rng = np.random.default_rng(6)
    ctrl = PPCController(context(), PPCConfig(bearing_filter_time=0.8))
    sensing, _, _ = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    psi0 = sensing.bearing.copy()
    for _ in range(50):
        ctrl.step(sensing, 0.01)  # no obstacles: psi_bar_d = psi_d
    expected = sensing.desired_bearing + (psi0 - sensing.desired_bearing) * np.exp(-0.5 / 0.8)
    assert np.allclose(ctrl.bearing_filtered, expected, atol=1e-9)


def test_heading_state_integrates_eq14():
    """e3 = theta_a - theta obeys e3' = -k3 eps3 + omega_nu - omega (Euler, one step)."""
    rng = np.random.default_rng(7)
    ctrl = PPCController(context(), PPCConfig(k_heading=2.0))
    sensing, _, _ = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    ctrl.heading_error = np.full((4, 3), 0.2)
    err = ctrl._errors(sensing)
    eps3 = transform(0.2 / err["w"][..., 2])
    ctrl.step(sensing, 0.01)
    expected = 0.2 + 0.01 * (-2.0 * eps3 + err["omega_virtual"] - sensing.omega)
    assert np.allclose(ctrl.heading_error, expected)


def _rollout(ctrl, sensings, dt=0.01):
    return np.stack([ctrl.step(s, dt) for s in sensings])


@pytest.mark.parametrize("name", CONTROLLERS)
def test_batch_independence_and_partial_reset(name):
    obstacles = np.array([[[1.0, 2.0, 0.5], [-2.0, -1.0, 0.4]]] * 5)
    seq = [
        random_sensing(np.random.default_rng(100 + k), b=5, obstacles=obstacles)[0]
        for k in range(6)
    ]
    # env 2 alone (batch of one) vs inside the batch of five
    big = make_controller(name, context())
    big.reset(np.ones(5, bool), seq[0])
    out_big = _rollout(big, seq)
    alone = make_controller(name, context())
    one = [s.select(np.arange(5) == 2) for s in seq]
    alone.reset(np.ones(1, bool), one[0])
    out_one = _rollout(alone, one)
    assert np.all(np.isfinite(out_big))
    assert np.allclose(out_big[:, 2], out_one[:, 0], rtol=0, atol=1e-12)
    # a partial reset of env 0 leaves the other environments' future outputs untouched
    ref = make_controller(name, context())
    ref.reset(np.ones(5, bool), seq[0])
    _rollout(ref, seq[:3])
    big = make_controller(name, context())
    big.reset(np.ones(5, bool), seq[0])
    _rollout(big, seq[:3])
    big.reset(np.arange(5) == 0, seq[3])
    assert np.array_equal(_rollout(big, seq[3:])[:, 1:], _rollout(ref, seq[3:])[:, 1:])


@pytest.mark.parametrize("name", CONTROLLERS)
def test_pickle_roundtrip_continues_identically(name):
    seq = [random_sensing(np.random.default_rng(200 + k))[0] for k in range(4)]
    ctrl = make_controller(name, context())
    ctrl.reset(np.ones(4, bool), seq[0])
    ctrl.step(seq[0], 0.01)
    clone = pickle.loads(pickle.dumps(ctrl))
    assert np.array_equal(_rollout(ctrl, seq[1:]), _rollout(clone, seq[1:]))


def test_diagnostics_shapes():
    rng = np.random.default_rng(9)
    ctrl = make_controller("ppc", context())
    sensing, _, _ = random_sensing(rng)
    ctrl.reset(np.ones(4, bool), sensing)
    ctrl.step(sensing, 0.01)
    dg = ctrl.diagnostics()
    assert dg["z"].shape == (4, 3, 5) and dg["width"].shape == (4, 3, 5)
    assert dg["max_abs_z"].shape == (4, 3, 5)
    assert dg["effectiveness_estimate"].shape == (4, 3, 2) and dg["bias_estimate"].shape == (
        4,
        3,
        2,
    )
    assert dg["bearing_ref"].shape == (4, 3) and dg["avoid_range"].shape == (4, 3)
    assert np.allclose(dg["max_abs_z"], np.abs(dg["z"]))
