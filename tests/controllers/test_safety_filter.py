"""The collision-avoidance safety filter (baselines.safety_filter): the QP, the bearing
clamp's geometry, the wrapper's plumbing, and a short closed loop where two followers of
one leader are asked to swap sides (their slots cross: only the filter keeps them apart).
"""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from baselines import make_controller
from baselines.safety_filter import (
    SafetyFilterConfig,
    SafetyFilteredController,
    bearing_clamp,
    input_matrix,
    solve_halfplane_qp,
)
from baselines.testing import follower_at, sensing_from_world
from formation_env.controller import ControllerContext, InnerController
from formation_env.geometry import wrap_angle

A = 0.3
RM = 1.5


def context(f: int = 1) -> ControllerContext:
    return ControllerContext(
        num_followers=f,
        parents=tuple([0] * f),
        axle_offset=A,
        wheel_radius=0.15,
        half_track=0.75,
        nominal_mass=32.0,
        nominal_inertia=17.0,
        collision_radius=RM,
        comm_range=5.0,
        torque_limit=30.0,
        control_period=0.01,
    )


def with_neighbor(sensing, follower_pose, neighbor_xy):
    """Replace the neighbour fields by one robot at world ``neighbor_xy`` (B, F, 2)."""
    fp = np.asarray(follower_pose, float)
    nx = np.asarray(neighbor_xy, float)
    dx, dy = nx[..., 0] - fp[..., 0], nx[..., 1] - fp[..., 1]
    n = np.hypot(dx, dy)
    return dataclasses.replace(
        sensing,
        neighbor_distance=n[..., None],
        neighbor_bearing=wrap_angle(np.arctan2(dy, dx) - fp[..., 2])[..., None],
        neighbor_mask=(n < 5.0)[..., None],
    )


def scene(psi_follower, psi_neighbor, psi_desired, d=3.0, d_neighbor=3.0, heading=0.0):
    """Leader at the origin heading +x; follower and neighbour at (d, psi) from its rear
    axle point; one env, one follower."""
    leader = np.array([[[0.0, 0.0, 0.0]]])
    fp = follower_at(leader, d, psi_follower, heading, A)
    npos = follower_at(leader, d_neighbor, psi_neighbor, 0.0, A)[..., :2]
    s = sensing_from_world(
        leader, fp, axle_offset=A, desired_distance=3.0, desired_bearing=psi_desired
    )
    return with_neighbor(s, fp, npos), fp


# --------------------------------------------------------------------------- the QP
def test_qp_returns_the_nominal_point_when_every_constraint_is_slack():
    tau0 = np.array([[3.0, -2.0]])
    c = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    b = np.array([[10.0, 10.0]])
    tau, ok = solve_halfplane_qp(tau0, c, b, np.ones((1, 2), bool))
    assert ok.all() and np.array_equal(tau, tau0)
    tau, ok = solve_halfplane_qp(tau0, c, -b, np.zeros((1, 2), bool))  # inactive rows
    assert ok.all() and np.array_equal(tau, tau0)


def test_qp_single_constraint_is_the_euclidean_projection():
    tau0 = np.array([[5.0, 5.0]])
    c = np.array([[[1.0, 2.0]]])
    b = np.array([[3.0]])
    tau, ok = solve_halfplane_qp(tau0, c, b, np.ones((1, 1), bool))
    assert ok.all()
    assert np.isclose(c[0, 0] @ tau[0], 3.0)
    # the change is along the normal (minimal Euclidean change)
    delta = tau[0] - tau0[0]
    assert np.isclose(delta[0] * 2.0 - delta[1] * 1.0, 0.0)


def test_qp_is_optimal_against_random_feasible_points():
    rng = np.random.default_rng(3)
    n, k = 200, 3
    tau0 = rng.normal(0, 10, (n, 2))
    c = rng.normal(0, 1, (n, k, 2))
    b = rng.normal(0, 5, (n, k))
    tau, ok = solve_halfplane_qp(tau0, c, b, np.ones((n, k), bool), tol=1e-9)
    lhs = np.einsum("nkd,nd->nk", c, tau)
    assert np.all(lhs[ok] <= b[ok] + 1e-7)
    cost = np.sum((tau - tau0) ** 2, axis=-1)
    samples = rng.normal(0, 30, (n, 4000, 2)) + tau[:, None, :] * 0.0
    feas = np.all(np.einsum("nkd,nsd->nsk", c, samples) <= b[:, None, :], axis=-1)
    sc = np.where(feas, np.sum((samples - tau0[:, None, :]) ** 2, axis=-1), np.inf).min(axis=1)
    assert np.all(cost[ok] <= sc[ok] + 1e-6)
    assert ok.mean() > 0.5  # most random problems are feasible


def test_qp_infeasible_is_flagged_and_finite():
    tau0 = np.array([[0.0, 0.0]])
    c = np.array([[[1.0, 0.0], [-1.0, 0.0]]])
    b = np.array([[-1.0, -1.0]])  # x <= -1 and x >= 1
    tau, ok = solve_halfplane_qp(tau0, c, b, np.ones((1, 2), bool))
    assert not ok.any() and np.all(np.isfinite(tau))


# --------------------------------------------------------------------------- bearing clamp
def _delta(d_des, r, d_b):
    return np.arccos((d_des**2 + r**2 - d_b**2) / (2 * d_des * r))


def test_bearing_clamp_stops_a_reference_that_crosses_a_neighbour():
    cfg = SafetyFilterConfig()
    d_b = RM + cfg.margin + cfg.bearing_buffer
    s, _ = scene(psi_follower=0.6, psi_neighbor=-0.6, psi_desired=-0.9)
    ref, n = bearing_clamp(s, RM, cfg)
    # neighbour's CoM is on the circle of radius 3 about the rear-axle point
    assert n[0, 0] == 1
    assert np.isclose(ref[0, 0], -0.6 + _delta(3.0, 3.0, d_b), atol=1e-9)


def test_bearing_clamp_leaves_a_safe_reference_exactly_unchanged():
    cfg = SafetyFilterConfig()
    for psi_n, psi_d, d_n in (
        (-0.6, 0.9, 3.0),  # desired on the own side, outside the arc
        (-0.6, -0.9, 6.5),
    ):  # neighbour radially far from the circle
        s, _ = scene(psi_follower=0.6, psi_neighbor=psi_n, psi_desired=psi_d, d_neighbor=d_n)
        ref, n = bearing_clamp(s, RM, cfg)
        assert n[0, 0] == 0 and ref[0, 0] == s.desired_bearing[0, 0], (psi_n, psi_d, d_n)


def test_bearing_clamp_ignores_the_far_side_of_the_circle():
    """The own leader's leader seen straight ahead (psi_k ~ pi) must not clamp a follower
    that stays behind (the short way from psi to psi_d does not pass pi)."""
    cfg = SafetyFilterConfig()
    s, _ = scene(psi_follower=0.05, psi_neighbor=0.0, psi_desired=-0.05, d_neighbor=3.0)
    # put the neighbour ahead of the leader instead: psi = pi
    leader = np.array([[[0.0, 0.0, 0.0]]])
    fp = follower_at(leader, 3.0, 0.05, 0.0, A)
    ahead = follower_at(leader, 3.0, np.pi, 0.0, A)[..., :2]
    s = with_neighbor(s, fp, ahead)
    ref, n = bearing_clamp(s, RM, cfg)
    assert n[0, 0] == 0 and ref[0, 0] == -0.05


def test_bearing_clamp_is_continuous_as_a_neighbour_leaves_the_band():
    cfg = SafetyFilterConfig()
    grid = np.linspace(3.0, 6.0, 1501)
    refs = []
    for d_n in grid:
        s, _ = scene(psi_follower=0.6, psi_neighbor=-0.3, psi_desired=-0.9, d_neighbor=d_n)
        refs.append(bearing_clamp(s, RM, cfg)[0][0, 0])
    refs = np.asarray(refs)
    slope = np.abs(np.diff(refs)) / np.diff(grid)
    assert slope.max() < 10.0  # Lipschitz in the neighbour's position [rad/m]: no jump
    assert refs[0] > 0.0 and np.isclose(refs[-1], -0.9)  # clamped near, released far


# --------------------------------------------------------------------------- wrapper
def _rollout(ctrl, sensings):
    return np.stack([ctrl.step(s, 0.01) for s in sensings])


def _sequence(rng, steps=6, b=3):
    leader = np.zeros((b, 1, 3))
    out = []
    for _ in range(steps):
        fp = follower_at(
            leader,
            3.0 + rng.uniform(-0.3, 0.3, (b, 1)),
            rng.uniform(-0.8, 0.8, (b, 1)),
            rng.uniform(-0.2, 0.2, (b, 1)),
            A,
        )
        vel = np.concatenate(
            [rng.uniform(0, 0.6, (b, 1, 1)), rng.uniform(-0.3, 0.3, (b, 1, 1))], -1
        )
        out.append(
            sensing_from_world(
                leader,
                fp,
                axle_offset=A,
                desired_distance=3.0,
                desired_bearing=0.5,
                follower_velocity=vel,
                leader_velocity=np.full((b, 1, 2), 0.3),
            )
        )
    return out


@pytest.mark.parametrize("mode", ["bearing", "torque", "both"])
def test_filter_is_exactly_transparent_without_close_neighbours(mode):
    # the only neighbour is the own leader, ~3 m away; a steady state (constant velocity),
    # so that the disturbance observer predicts no acceleration
    seq = _sequence(np.random.default_rng(1), steps=1) * 6
    plain = make_controller("ppc", context())
    safe = make_controller("ppc-safe", context(), safety={"mode": mode})
    plain.reset(np.ones(3, bool), seq[0])
    safe.reset(np.ones(3, bool), seq[0])
    assert np.array_equal(_rollout(plain, seq), _rollout(safe, seq))


def test_torque_mode_bounds_the_approach_speed_to_a_neighbour_ahead():
    class Push:
        funnel_violation = np.zeros((1, 1), bool)

        def reset(self, mask, sensing):
            pass

        def step(self, sensing, dt):
            return np.full(sensing.distance.shape + (2,), 20.0)

    ctx = context()
    leader = np.array([[[0.0, 0.0, 0.0]]])
    fp = follower_at(leader, 3.0, 0.0, 0.0, A)
    s = sensing_from_world(
        leader,
        fp,
        axle_offset=A,
        desired_distance=3.0,
        desired_bearing=0.0,
        follower_velocity=np.array([[[1.0, 0.0]]]),
    )
    s = with_neighbor(s, fp, fp[..., :2] + np.array([2.0, 0.0]))  # 2 m straight ahead
    cfg = SafetyFilterConfig(mode="torque")
    f = SafetyFilteredController(Push(), ctx, cfg)
    f.reset(np.ones(1, bool), s)
    tau = f.step(s, 0.01)
    c, b, active, h = f.constraints(s)
    assert np.isclose(h[0, 0, 0], 2.0 - RM - cfg.margin)
    assert tau.sum() < 40.0  # forward push reduced
    assert np.all(np.einsum("...kd,...d->...k", c, tau) <= b + 1e-9)
    # predicted approach speed after the horizon = kappa h (the bound is tight)
    m = input_matrix(ctx)
    v_next = 1.0 + cfg.horizon * (m @ tau[0, 0])[0]
    assert np.isclose(v_next, cfg.decay * h[0, 0, 0])


def test_wrapper_plumbing():
    ctx = context()
    ppc_safe = make_controller("ppc-safe", ctx)
    cls_safe = make_controller("classical-safe", ctx)
    assert isinstance(ppc_safe, InnerController) and isinstance(cls_safe, InnerController)
    assert ppc_safe.config.mode == "bearing" and cls_safe.config.mode == "both"
    assert callable(getattr(ppc_safe, "diagnostics", None))
    assert not hasattr(cls_safe, "diagnostics")  # classical has no funnels to report
    own = make_controller("ppc-own-safe", ctx)
    assert own.inner.config.obstacle.avoid_side == "own"
    assert make_controller("ppc-own", ctx).config.obstacle.avoid_side == "own"
    assert make_controller("ppc-safe", ctx, k_linear=7.0).inner.config.k_linear == 7.0
    with pytest.raises(ValueError, match="bogus"):
        make_controller("ppc-safe", ctx, safety={"bogus": 1})
    with pytest.raises(ValueError, match="mode"):
        SafetyFilterConfig(mode="magic")
    seq = _sequence(np.random.default_rng(2))
    ppc_safe.reset(np.ones(3, bool), seq[0])
    ppc_safe.step(seq[0], 0.01)
    assert ppc_safe.funnel_violation is ppc_safe.inner.funnel_violation
    dg = ppc_safe.diagnostics()
    assert dg["max_abs_z"].shape == (3, 1, 5) and "safety_bearing_offset" in dg
    clone = pickle.loads(pickle.dumps(ppc_safe))
    assert np.array_equal(_rollout(clone, seq[1:]), _rollout(ppc_safe, seq[1:]))


# --------------------------------------------------------------------------- closed loop
SWAP = {
    "formation.parents": [0, 0],
    "formation.distance": [3.0, 3.0],
    "formation.bearing": [0.8, -0.8],
    "formation.switch_time": 0.5,
    "formation.switch_duration": 3.0,
    "formation.switch_distance": [3.0, 3.0],
    "formation.switch_bearing": [-0.8, 0.8],
    "leader.kind": "straight",
    "sim.duration": 5.0,
    "termination.on_collision": False,
    "model.uncertainty": 0.0,
    "disturbance.kind": "none",
    "faults.kind": "none",
    "leader.randomize": 0.0,
    "initial.distance_offset": 0.0,
    "initial.bearing_offset": 0.0,
    "initial.heading_offset": 0.0,
}


def _min_pair_distance(controller: str) -> tuple[float, bool]:
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    cfg = get_preset("default", **SWAP)
    sim = FormationSim(cfg, batch_size=1, controller=controller)
    sim.reset(np.array([0]))
    zero = np.zeros((1, 2, 2))
    dmin = np.inf
    for _ in range(cfg.sim.max_steps):
        sim.step(zero)
        p = sim.state.followers[0, :, :2]
        dmin = min(dmin, float(np.linalg.norm(p[0] - p[1])))
    return dmin, bool(sim.controller.funnel_violation.any())


def test_swapping_slots_collide_under_ppc_and_not_under_ppc_safe():
    """Measured (docs/results.md): the two followers pass through each other under the
    paper's PPC (only tree edges are protected) and stop about D_b = 2.2 m apart with the
    bearing clamp, with every funnel held."""
    d_plain, _ = _min_pair_distance("ppc")
    d_safe, violated = _min_pair_distance("ppc-safe")
    assert d_plain < RM
    assert d_safe > RM + 0.2 and not violated


@pytest.mark.slow
def test_ppc_safe_removes_the_inboard_robot_collisions_on_the_same_seeds():
    """obstacle-inboard (measured, docs/results.md): the paper's PPC lets followers 0 and 1
    come closer than R_m in most episodes; the bearing clamp removes those collisions
    without funnel violations."""
    from training.evaluation.evaluate import evaluate
    from training.studies.study import spec

    ov = {"termination.on_collision": False}
    plain = evaluate(spec("ppc"), "obstacle-inboard", 8, 0, overrides=ov)
    safe = evaluate(spec("ppc-safe"), "obstacle-inboard", 8, 0, overrides=ov)
    assert plain["robot_collision_episodes"] >= 3
    assert safe["robot_collision_episodes"] == 0
    assert safe["funnel_violation_rate"] == 0.0
