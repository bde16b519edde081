"""Actuator faults, eq. (3)-(4): tau_f = rho tau + zeta on [start, end), healthy outside,
evaluated at the start of every physics sub-step; hidden from observations and sensing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import quiet

from formation_env.config import FaultConfig, FaultInterval
from formation_env.core import FormationSim
from formation_env.dynamics import rk4_followers
from formation_env.faults import (
    FaultSchedule,
    paper_intervals,
    sample_faults,
    schedule_width,
    stack_fields,
)
from formation_env.presets import get_preset
from formation_env.scenario import sample_batch
from formation_env.sensing import Sensing

H = 1.0 / 128  # a binary sub-step: the simulator clock adds up exactly
TAU_MAX = 30.0


def fault_config(intervals, env_dt=H, **extra):
    ivs = [dataclasses.asdict(iv) for iv in intervals]
    return quiet(
        **{
            "faults.kind": "custom",
            "faults.intervals": ivs,
            "sim.physics_dt": H,
            "sim.controller_dt": H,
            "sim.env_dt": env_dt,
            "sim.duration": 2.0,
            "action.mode": "torque",
            "leader.speed": 0.0,
            **extra,
        }
    )


def test_applied_torque_exact_on_interval_per_substep():
    """One sub-step per env step: the applied torque of every sub-step is rho tau + zeta
    exactly when its start time lies in [start, end), and tau otherwise."""
    iv = FaultInterval(follower=0, wheel=0, start=0.25, end=0.5, effectiveness=0.4, bias=1.5)
    iv2 = FaultInterval(follower=1, wheel=1, start=0.125, end=0.25, effectiveness=0.0, bias=-2.0)
    sim = FormationSim(fault_config([iv, iv2]), controller=None)
    sim.reset([0])
    action = np.array([[[0.5, -0.3], [0.2, 0.7], [-0.4, 0.1]]])
    cmd = TAU_MAX * action[0]
    n_active = {0: 0, 1: 0}
    for n in range(96):
        t0 = float(sim.state.time[0])
        assert t0 == n * H  # the clock is exact here
        out = sim.step(action)
        applied = sim.state.applied_torque[0]
        expected = cmd.copy()
        if iv.start <= t0 < iv.end:
            expected[0, 0] = iv.effectiveness * cmd[0, 0] + iv.bias
            n_active[0] += 1
        if iv2.start <= t0 < iv2.end:
            expected[1, 1] = iv2.effectiveness * cmd[1, 1] + iv2.bias
            n_active[1] += 1
        np.testing.assert_array_equal(applied, expected, err_msg=f"t = {t0}")
        np.testing.assert_array_equal(sim.state.commanded_torque[0], cmd)
        # StepOutput reports the fault state at the END of the step (time t0 + H)
        t1 = t0 + H
        on0 = iv.start <= t1 < iv.end
        assert out.fault_effectiveness[0, 0, 0] == (iv.effectiveness if on0 else 1.0)
        assert out.fault_bias[0, 0, 0] == (iv.bias if on0 else 0.0)
        assert out.fault_effectiveness[0, 2].tolist() == [1.0, 1.0]
    assert n_active == {0: 32, 1: 16}  # [0.25, 0.5) and [0.125, 0.25) at 1/128 s


def test_fault_switch_inside_env_step_counts_substeps():
    """Eight sub-steps per env step, a fault starting at the 3rd sub-step: the sum of
    applied torque^2 over the step shows exactly 5 faulty and 3 healthy sub-steps."""
    iv = FaultInterval(0, 0, start=3 * H, end=1.0, effectiveness=0.5, bias=2.0)
    sim = FormationSim(fault_config([iv], env_dt=8 * H), controller=None)
    sim.reset([0])
    action = np.zeros((1, 3, 2))
    action[0, 0, 0] = 0.6
    sim.step(action)
    cmd = TAU_MAX * 0.6
    faulty = 0.5 * cmd + 2.0
    assert sim.state.stats.torque_sq_sum[0, 0, 0] == pytest.approx(
        3 * cmd**2 + 5 * faulty**2, rel=1e-14
    )
    assert sim.state.applied_torque[0, 0, 0] == faulty


def test_dynamics_receive_the_faulty_torque():
    """The follower state after the faulty period equals RK4 of the plant under the
    expected applied torque (so the fault acts on the dynamics, not only in reports)."""
    iv = FaultInterval(0, 1, start=0.0625, end=0.1875, effectiveness=0.3, bias=-0.7)
    sim = FormationSim(fault_config([iv]), controller=None)
    sim.reset([4])
    ep = sim.state.episode
    s = sim.state.followers.copy()
    t = np.zeros(1)
    action = np.full((1, 3, 2), 0.25)
    for n in range(40):
        tau = TAU_MAX * action.copy()
        if iv.start <= n * H < iv.end:
            tau[0, 0, 1] = 0.3 * tau[0, 0, 1] - 0.7
        s = rk4_followers(s, tau, ep.disturbance, t, H, ep.plant, sim.axle_offset)
        t = t + H
        sim.step(action)
    np.testing.assert_array_equal(sim.state.followers, s)
    assert sim.state.followers[0, 0, 4] != sim.state.followers[0, 1, 4]  # the fault turned it


def test_time_varying_bias():
    iv = FaultInterval(
        2,
        0,
        start=0.0,
        end=1.5,
        effectiveness=0.8,
        bias=0.5,
        bias_amplitude=1.2,
        bias_frequency=3.0,
    )
    sim = FormationSim(fault_config([iv]), controller=None)
    sim.reset([0])
    action = np.full((1, 3, 2), -0.2)
    seen = []
    for _ in range(60):
        t0 = float(sim.state.time[0])
        sim.step(action)
        expected = 0.8 * (TAU_MAX * -0.2) + 0.5 + 1.2 * np.sin(3.0 * t0)
        assert sim.state.applied_torque[0, 2, 0] == pytest.approx(expected, rel=1e-14, abs=1e-14)
        assert sim.state.applied_torque[0, 2, 1] == TAU_MAX * -0.2
        seen.append(sim.state.applied_torque[0, 2, 0])
    assert np.ptp(seen) > 1.0  # it really varies


def test_schedule_evaluate_edges():
    cfg = fault_config([FaultInterval(0, 0, 0.5, 1.0, 0.25, 0.75)])
    ep = sample_batch(cfg, np.array([0]))
    for t, rho, zeta in [
        (0.4999, 1.0, 0.0),
        (0.5, 0.25, 0.75),
        (0.9999, 0.25, 0.75),
        (1.0, 1.0, 0.0),
        (1.5, 1.0, 0.0),
    ]:
        eff, bias = ep.faults.evaluate(np.array([t]))
        assert eff[0, 0, 0] == rho and bias[0, 0, 0] == zeta, t
        assert np.all(eff[0, 1:] == 1.0) and np.all(bias[0, 1:] == 0.0)
        assert eff[0, 0, 1] == 1.0


@pytest.mark.parametrize("duration", [30.0, 2.0])
def test_random_schedules_never_overlap_and_stay_in_range(duration):
    cfg = get_preset("faults-heavy", **{"sim.duration": duration})
    fc = cfg.faults
    m = schedule_width(cfg)
    seeds = range(200)
    arrays = [sample_faults(cfg, np.random.default_rng(seed)) for seed in seeds]
    for seed, arr in zip(seeds, arrays, strict=True):
        start, end, eff = arr["start"], arr["end"], arr["effectiveness"]
        assert start.shape == (cfg.num_followers, 2, m)
        present = np.isfinite(start)
        assert np.all(np.isfinite(end) == present)
        assert np.all(start[present] >= 0.0) and np.all(end[present] <= duration + 1e-9)
        assert np.all(end[present] > start[present])
        assert np.all((eff >= fc.effectiveness_floor) & (eff <= fc.effectiveness_ceiling))
        assert np.all(np.abs(arr["bias"]) <= fc.max_bias)
        for f in range(cfg.num_followers):
            for w in range(2):
                s, e = start[f, w][present[f, w]], end[f, w][present[f, w]]
                order = np.argsort(s)
                s, e = s[order], e[order]
                assert np.all(e[:-1] <= s[1:]), (seed, f, w)
    assert any(np.isfinite(a["start"]).any() for a in arrays)
    # at most one interval active at a time: the evaluated effectiveness is 1 or one
    # interval's value in [floor, ceiling] (overlaps would multiply the loss)
    sched = stack_fields(FaultSchedule, arrays)
    for t in np.linspace(0.0, duration, 301):
        rho, zeta = sched.evaluate(np.full(len(arrays), t))
        healthy = rho == 1.0
        ok = healthy | ((rho >= fc.effectiveness_floor) & (rho <= fc.effectiveness_ceiling))
        assert ok.all(), t
        assert np.all(zeta[healthy] == 0.0) and np.all(np.abs(zeta) <= fc.max_bias)


def test_random_schedule_respects_duration_bounds_on_full_episodes():
    cfg = get_preset("faults-heavy")
    fc = cfg.faults
    for seed in range(50):
        arr = sample_faults(cfg, np.random.default_rng(seed))
        present = np.isfinite(arr["start"])
        dur = arr["end"][present] - arr["start"][present]
        assert np.all(dur >= fc.min_duration - 1e-12) and np.all(dur <= fc.max_duration + 1e-12)


def test_random_schedules_differ_by_seed_and_repeat_per_seed():
    cfg = get_preset("faults-heavy")
    a = sample_faults(cfg, np.random.default_rng(1))
    b = sample_faults(cfg, np.random.default_rng(1))
    c = sample_faults(cfg, np.random.default_rng(2))
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not all(np.array_equal(a[k], c[k]) for k in a)


def test_dead_wheel_has_zero_effectiveness():
    cfg = get_preset("dead-wheel", **{"sim.duration": 3.0})
    ep = sample_batch(cfg, np.array([0]))
    eff, bias = ep.faults.evaluate(np.array([1.5]))
    assert eff[0, 0, 0] == 0.0 and bias[0, 0, 0] == 0.0
    eff, _ = ep.faults.evaluate(np.array([0.5]))
    assert eff[0, 0, 0] == 1.0
    # in the simulator: the dead wheel applies nothing whatever is commanded
    sim = FormationSim(cfg.replace(**{"action.mode": "torque"}), controller=None)
    sim.reset([0])
    for _ in range(40):  # to t = 2 s, inside [1, 2)
        sim.step(np.full((1, 3, 2), 0.5))
        t = float(sim.state.time[0])
        if 1.0 + 0.05 <= t < 2.0:
            assert sim.state.applied_torque[0, 0, 0] == 0.0
            assert sim.state.applied_torque[0, 0, 1] == 15.0


def test_paper_schedule_scales_with_duration_and_cycles_followers():
    cfg = get_preset("large", **{"sim.duration": 40.0})
    ivs = paper_intervals(cfg)
    assert {iv.follower for iv in ivs} == set(range(16))
    assert all(0 <= iv.start < iv.end <= 40.0 for iv in ivs)
    assert all(0 < iv.effectiveness < 1 for iv in ivs)
    by3 = {
        k: sorted((iv.wheel, iv.start, iv.end) for iv in ivs if iv.follower == k) for k in range(16)
    }
    assert by3[0] == by3[3] == by3[15] and by3[1] == by3[4] and by3[0] != by3[1]


# ----------------------------------------------------------------------------- hidden truth
FAULT_WORDS = ("fault", "effectiveness", "rho", "zeta", "bias", "mass", "inertia", "damping")


def test_sensing_record_has_no_fault_or_parameter_fields():
    names = [f.name for f in dataclasses.fields(Sensing)]
    assert "distance" in names and "connected" in names
    assert not [n for n in names if any(w in n.lower() for w in FAULT_WORDS)]


def test_fault_truth_in_info():
    import formation_env

    iv = FaultInterval(1, 0, start=0.25, end=0.5, effectiveness=0.6, bias=0.5)
    env = formation_env.parallel_env(fault_config([iv], env_dt=8 * H), controller=None)
    _, infos = env.reset(seed=0)
    assert infos["follower_1"]["fault_active"] is False
    act = {a: np.zeros(2) for a in env.agents}
    seen = False
    for _ in range(10):
        _, _, _, _, infos = env.step(act)
        t = infos["follower_1"]["time"]
        active = 0.25 <= t < 0.5
        assert infos["follower_1"]["fault_active"] is active
        assert infos["follower_0"]["fault_active"] is False
        np.testing.assert_array_equal(
            infos["follower_1"]["fault_effectiveness"], [0.6 if active else 1.0, 1.0]
        )
        np.testing.assert_array_equal(
            infos["follower_1"]["fault_bias"], [0.5 if active else 0.0, 0.0]
        )
        seen |= active
    assert seen


def test_observations_do_not_reveal_the_fault_switching_on():
    """Two configs differing only in faults: observations are identical up to and
    including the instant the fault switches on (the step ending at its start), and only
    differ once the dynamics have responded."""
    start = 0.25  # = 4 env steps of 8 sub-steps
    iv = FaultInterval(0, 0, start=start, end=1.0, effectiveness=0.3, bias=1.0)
    faulty = FormationSim(fault_config([iv], env_dt=8 * H), controller=None)
    healthy = FormationSim(fault_config([], env_dt=8 * H), controller=None)
    o1, o2 = faulty.reset([3]), healthy.reset([3])
    np.testing.assert_array_equal(o1, o2)
    action = np.full((1, 3, 2), 0.4)
    for _ in range(6):
        a, b = faulty.step(action), healthy.step(action)
        t = float(faulty.state.time[0])
        if t <= start:
            np.testing.assert_array_equal(a.observation, b.observation, err_msg=f"t = {t}")
            np.testing.assert_array_equal(faulty.last_sensing.v, healthy.last_sensing.v)
        else:
            assert not np.array_equal(a.observation[0, 0], b.observation[0, 0]), f"t = {t}"
        # follower 1 (another leader, no fault) never sees a difference
        np.testing.assert_array_equal(a.observation[0, 1], b.observation[0, 1])
        # meanwhile the hidden info channel reports the fault from t = start on
        assert (a.fault_effectiveness[0, 0, 0] < 1.0) == (start <= t < 1.0)
    assert faulty.state.time[0] > start


def test_fault_config_validation():
    with pytest.raises(ValueError, match="fault.effectiveness"):
        FaultInterval(0, 0, 0.0, 1.0, 1.5)
    with pytest.raises(ValueError, match="fault.end"):
        FaultInterval(0, 0, 1.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="fault.wheel"):
        FaultInterval(0, 2, 0.0, 1.0, 0.5)
    with pytest.raises(ValueError, match="faults.effectiveness_ceiling"):
        FaultConfig(kind="random", effectiveness_floor=0.8, effectiveness_ceiling=0.5)
