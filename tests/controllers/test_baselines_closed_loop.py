"""The baselines inside the real simulator (formation_env.core) and their building blocks.

Closed-loop claims checked here were measured first (docs/paper_mapping.md); the tests
state them, they were not tuned to pass.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import make_controller
from baselines.classical import invert_relative_kinematics
from baselines.potential_field import PotentialFieldConfig, repulsive_velocity
from baselines.testing import follower_at, sensing_from_world
from formation_env.core import FormationSim
from formation_env.geometry import relative_rates
from formation_env.presets import get_preset

A = 0.3


def _run(controller: str, preset: str, batch: int, seconds: float, **overrides):
    cfg = get_preset(preset)
    probe = FormationSim(cfg, batch_size=1)
    ctrl = make_controller(controller, probe.context, **overrides)
    sim = FormationSim(cfg, batch_size=batch, controller=ctrl)
    sim.reset(seeds=np.arange(batch))
    zero = np.zeros((batch, cfg.num_followers, 2))
    fault_seen = False
    connected = np.ones((batch, cfg.num_followers), bool)
    outs = []
    for _ in range(int(round(seconds / cfg.sim.env_dt))):
        out = sim.step(zero)
        fault_seen |= bool((out.fault_effectiveness < 1.0).any())
        connected &= out.connected
        outs.append(out)
        if (out.terminated | out.truncated).any():
            break
    return sim, ctrl, outs, fault_seen, connected


def test_ppc_holds_every_funnel_on_default_with_faults():
    sim, ctrl, outs, fault_seen, connected = _run("ppc", "default", batch=4, seconds=20.0)
    assert len(outs) == 400 and not outs[-1].terminated.any()
    assert fault_seen  # the paper-like intermittent faults were active in the window
    assert not ctrl.funnel_violation.any()
    max_z = ctrl.diagnostics()["max_abs_z"]
    assert np.all(max_z < 1.0), max_z.max(axis=(0, 1))
    assert connected.all()
    assert np.all(np.isfinite(sim.state.followers))
    # the distance funnel holds => R_m < d < D on every edge at the controller's samples
    d = np.stack([o.distance for o in outs])
    assert d.min() > 1.5 and d.max() < 5.0


def test_printed_variant_leaves_the_funnels():
    """Measured: the printed (15)-(16) with exact 1/eps leave the funnels within 0.1 s, asking
    for thousands of N m (run no longer: the unsaturated plant then overflows)."""
    sim, ctrl, _, _, _ = _run("ppc-printed", "default", batch=4, seconds=0.1)
    assert ctrl.funnel_violation.any()
    assert ctrl.diagnostics()["max_abs_z"].max() > 1.0
    assert np.abs(sim.state.inner_torque).max() > 1000.0


def test_classical_tracks_default():
    sim, _, outs, _, connected = _run("classical", "default", batch=2, seconds=15.0)
    assert connected.all() and not any(o.terminated.any() for o in outs)
    late = np.stack([np.abs(o.distance_error) for o in outs[-100:]])
    assert late.max() < 0.1


def test_relative_kinematics_inversion_matches_eq5():
    rng = np.random.default_rng(0)
    d = rng.uniform(2, 4, (3, 2))
    psi, th = rng.uniform(-1, 1, (3, 2)), rng.uniform(-1, 1, (3, 2))
    u1, u2 = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    v, w = invert_relative_kinematics(u1, u2, d, psi - th, A)
    d_dot, psi_dot = relative_rates(d, psi, th, v, w, 0.0, 0.0, A)  # leader at rest
    assert np.allclose(d_dot, u1) and np.allclose(psi_dot, u2)


def test_classical_pi_torque_signs():
    leader = np.zeros((1, 1, 3))
    fol = follower_at(leader, 3.0, 0.0, 0.0, A)
    s = sensing_from_world(
        leader,
        fol,
        axle_offset=A,
        desired_distance=3.0,
        desired_bearing=0.0,
        leader_velocity=np.array([[[0.5, 0.0]]]),
    )
    ctrl = make_controller("classical", get_context())
    ctrl.reset(np.ones(1, bool), s)
    tau = ctrl.step(s, 0.01)  # on the slot, at rest, leader driving off: accelerate straight
    assert tau.sum() > 0 and abs(tau[0, 0, 0] - tau[0, 0, 1]) < 1e-9


def test_potential_field_pushes_away_from_obstacle():
    leader = np.zeros((1, 1, 3))
    fol = follower_at(leader, 3.0, 0.0, 0.0, A)  # heading +x, obstacle ahead-left of it
    obstacle = np.array([[[fol[0, 0, 0] + 2.3, fol[0, 0, 1] + 0.5, 0.5]]])
    s = sensing_from_world(
        leader, fol, axle_offset=A, desired_distance=3.0, desired_bearing=0.0, obstacles=obstacle
    )
    fx, fy = repulsive_velocity(s, 1.5, PotentialFieldConfig())
    assert fx[0, 0] < 0 and fy[0, 0] < 0  # away: backward and to the right
    far = sensing_from_world(
        leader,
        fol,
        axle_offset=A,
        desired_distance=3.0,
        desired_bearing=0.0,
        obstacles=obstacle + np.array([10.0, 0.0, 0.0]),
    )
    assert repulsive_velocity(far, 1.5, PotentialFieldConfig())[0][0, 0] == 0.0


def get_context():
    return FormationSim(get_preset("default"), batch_size=1).context


def test_ppc_obstacles_preset_is_collision_free():
    """Both staggered obstacle encounters (12-14 s and 24-26 s), whole 40 s episodes."""
    sim, ctrl, outs, _, connected = _run("ppc", "obstacles", batch=2, seconds=40.0)
    assert len(outs) == 800 and not any(o.terminated.any() for o in outs)
    assert outs[-1].truncated.all()
    clearance = np.min([o.obstacle_clearance for o in outs], axis=0)
    assert np.all(clearance > 0.0), clearance
    assert np.isfinite(clearance[:, :2]).all()  # followers 0 and 1 met their obstacles
    assert connected.all() and not ctrl.funnel_violation.any()


@pytest.mark.xfail(
    strict=True,
    reason="measured (docs/results.md): when followers 0 and 1 meet obstacles on their "
    "slots at the same time, eq. (6) turns both inboard and they collide (only tree edges "
    "are protected by the funnels)",
)
def test_ppc_simultaneous_obstacles_collision_free():
    _, _, outs, _, _ = _run("ppc", "obstacles-simultaneous", batch=2, seconds=22.0)
    assert not any(o.terminated.any() for o in outs)
