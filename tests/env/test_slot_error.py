"""The world-frame slot error and episode success (formation_env.metrics): the closed form
against an explicit construction of the slot point, the gaming case it exists for, how the
simulator accumulates it (window, env-step rate, both engines, saved states) and success
failing for each reason on its own."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import pickle

import numpy as np
import pytest
from conftest import TestController, assert_same_state, short, state_arrays

from formation_env import get_preset, state_io
from formation_env.compiled import jit
from formation_env.core import FormationSim
from formation_env.formation import desired
from formation_env.geometry import distance_bearing, slot_position, wrap_angle
from formation_env.metrics import (
    SUCCESS_SLOT_ERROR,
    EpisodeStats,
    episode_metrics,
    fold_slot_errors,
    is_success,
    slot_error,
    window_start,
)

A = 0.3  # axle offset [m] of the tests' geometry


def _explicit_slot_error(
    leader: np.ndarray, follower: np.ndarray, d_des: np.ndarray, p_des: np.ndarray, a: float
) -> np.ndarray:
    """World-frame distance from the follower's centre of mass to the slot point built from
    the leader's pose (geometry.slot_position)."""
    sx, sy = slot_position(leader, d_des, p_des, a)
    return np.hypot(follower[..., 0] - sx, follower[..., 1] - sy)


# --------------------------------------------------------------------------- geometry
def test_closed_form_matches_the_slot_point_built_from_poses():
    """slot^2 = e_d^2 + 4 d d_des sin^2(e_psi / 2) for random poses, against the slot point
    of the formation's own desired values (a formation switch mid-blend included)."""
    cfg = get_preset("formation-switch")
    rng = np.random.default_rng(7)
    n, f = 500, cfg.num_followers
    t = rng.uniform(0.0, 30.0, n)  # before, inside and after the switch blend
    d_des, p_des, _, _ = desired(cfg.formation, t)
    leader = np.stack(
        [
            rng.uniform(-20, 20, (n, f)),
            rng.uniform(-20, 20, (n, f)),
            rng.uniform(-math.pi, math.pi, (n, f)),
        ],
        axis=-1,
    )
    follower = np.stack(
        [
            leader[..., 0] + rng.uniform(-6, 6, (n, f)),
            leader[..., 1] + rng.uniform(-6, 6, (n, f)),
            rng.uniform(-math.pi, math.pi, (n, f)),
        ],
        axis=-1,
    )
    d, psi = distance_bearing(leader, follower, A)
    got = slot_error(d, d_des, wrap_angle(psi - p_des))
    want = _explicit_slot_error(leader, follower, d_des, p_des, A)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)
    assert want.max() > 5.0  # far-off followers are covered, not only small errors


def test_a_follower_in_its_slot_has_zero_slot_error():
    rng = np.random.default_rng(1)
    leader = np.stack(
        [rng.uniform(-5, 5, 50), rng.uniform(-5, 5, 50), rng.uniform(-math.pi, math.pi, 50)],
        axis=-1,
    )
    d_des, p_des = rng.uniform(2.0, 4.0, 50), rng.uniform(-1.5, 1.5, 50)
    x, y = slot_position(leader, d_des, p_des, A)
    follower = np.stack([x, y, rng.uniform(-math.pi, math.pi, 50)], axis=-1)
    d, psi = distance_bearing(leader, follower, A)
    assert np.abs(slot_error(d, d_des, wrap_angle(psi - p_des))).max() < 1e-12


def test_a_mirrored_wing_follower_keeps_its_distance_but_not_its_slot():
    """The gaming case: at the right distance on the wrong side of its leader, the distance
    error is 0 and the slot error is 2 d_des |sin psi_des| (4.24 m for 3 m at 45 deg)."""
    leader = np.array([1.0, -2.0, 0.4])
    d_des, p_des = 3.0, math.pi / 4
    x, y = slot_position(leader, np.float64(d_des), np.float64(-p_des), A)
    follower = np.array([x, y, 0.4])
    d, psi = distance_bearing(leader, follower, A)
    assert abs(d - d_des) < 1e-12
    slot = float(slot_error(d, np.float64(d_des), wrap_angle(psi - p_des)))
    assert slot == pytest.approx(2 * d_des * math.sin(p_des), rel=1e-12)
    assert slot == pytest.approx(
        float(_explicit_slot_error(leader, follower, np.float64(d_des), np.float64(p_des), A)),
        rel=1e-12,
    )
    assert slot > 4.0 * SUCCESS_SLOT_ERROR


# --------------------------------------------------------------------------- accumulation
def test_fold_counts_only_the_window_and_reports_rms_and_max():
    stats = EpisodeStats.zeros(2, 2)
    d_des = np.full((2, 2), 3.0)
    start = window_start(10.0)
    fold_slot_errors(stats, np.array([4.0, 4.0]), 10.0, d_des + 1.0, d_des, np.zeros((2, 2)))
    assert stats.steady_steps.tolist() == [0, 0] and not stats.steady_slot_sq.any()
    # env 0 enters the window, env 1 not (an episode restarted later)
    for e in (0.3, 0.4):
        fold_slot_errors(
            stats,
            np.array([start + 1.0, 1.0]),
            10.0,
            d_des + np.array([[e, 0.0], [9.0, 9.0]]),
            d_des,
            np.zeros((2, 2)),
        )
    assert stats.steady_steps.tolist() == [2, 0]
    followers = np.zeros((2, 2, 5))
    m0 = episode_metrics(stats, np.array([6.0, 1.0]), followers, 0)
    assert m0["slot_error_rms"] == pytest.approx(math.sqrt((0.09 + 0.16) / 4), rel=1e-12)
    assert m0["slot_error_max"] == pytest.approx(0.4, rel=1e-12)
    m1 = episode_metrics(stats, np.array([6.0, 1.0]), followers, 1)
    assert math.isnan(m1["slot_error_rms"]) and math.isnan(m1["slot_error_max"])
    assert m0["success"] and not m1["success"]  # no window reached: no success


def _run(sim: FormationSim, seeds: list[int], rng: np.random.Generator) -> list:
    sim.reset(seeds)
    outs = []
    while True:
        a = rng.uniform(-0.3, 0.3, (sim.batch_size, sim.num_followers, 2))
        out = sim.step(a)
        outs.append(
            (
                sim.require_state().time.copy(),
                out.distance.copy(),
                out.distance_error.copy(),
                out.bearing_error.copy(),
            )
        )
        if (out.terminated | out.truncated).all():
            return outs


@pytest.mark.parametrize("fast", [False, True] if jit.AVAILABLE else [False])
def test_simulator_accumulates_the_step_outputs_over_the_window(fast):
    """The episode's slot errors are those of the end-of-step true values the step output
    reports, over the steps ending in the second half (t > duration / 2)."""
    cfg = short("default", **{"termination.on_collision": False})
    sim = FormationSim(cfg, batch_size=2, controller=TestController(), fast=fast)
    outs = _run(sim, [3, 4], np.random.default_rng(0))
    st = sim.require_state()
    times = np.array([o[0][0] for o in outs])
    in_win = times > cfg.sim.duration / 2 - 1e-9
    assert int(st.stats.steady_steps[0]) == int(in_win.sum()) == cfg.sim.max_steps // 2 + 1
    for b in range(2):
        slots = np.array(
            [
                slot_error(o[1][b], o[1][b] - o[2][b], o[3][b])
                for o, w in zip(outs, in_win, strict=True)
                if w
            ]
        )
        m = episode_metrics(st.stats, st.time, st.followers, b)
        assert m["slot_error_rms"] == pytest.approx(math.sqrt(np.mean(slots**2)), rel=1e-12)
        assert m["slot_error_max"] == pytest.approx(slots.max(), rel=1e-12)


@pytest.mark.skipif(not jit.AVAILABLE, reason="needs numba")
def test_both_engines_give_the_same_slot_errors():
    pytest.importorskip("baselines")
    cfg = short("faults-heavy", **{"termination.on_collision": False})
    rows = []
    for fast in (False, True):
        sim = FormationSim(cfg, batch_size=2, controller="ppc", fast=fast)
        _run(sim, [5, 6], np.random.default_rng(2))
        st = sim.require_state()
        rows.append([episode_metrics(st.stats, st.time, st.followers, b) for b in range(2)])
    for numpy_row, fast_row in zip(*rows, strict=True):
        for key in ("slot_error_rms", "slot_error_max"):
            assert fast_row[key] == pytest.approx(numpy_row[key], rel=1e-9), key
        assert fast_row["success"] == numpy_row["success"]


def test_closed_loop_gaming_keeps_the_distance_error_but_fails():
    """Reference mode: the PPC tracks a wing follower's bearing turned by -45 deg (onto the
    line behind its leader). The distance error stays as small as the PPC's own; the slot
    error shows the abandoned slot, and the episode does not succeed."""
    pytest.importorskip("baselines")
    cfg = get_preset(
        "default",
        **{"sim.duration": 20.0, "action.mode": "reference", "termination.on_collision": False},
    )
    rows = {}
    for label, turn in (("held", 0.0), ("gamed", -math.pi / 4)):
        sim = FormationSim(cfg, batch_size=2, controller="ppc")
        sim.reset([0, 1])
        a = np.zeros((2, 3, 2))
        a[:, 0, 1] = turn / cfg.action.reference_bearing
        while not sim.require_state().done.all():
            sim.step(a)
        st = sim.require_state()
        rows[label] = [episode_metrics(st.stats, st.time, st.followers, b) for b in range(2)]
    for held, gamed in zip(rows["held"], rows["gamed"], strict=True):
        assert held["success"] and not gamed["success"]
        assert not gamed["collision"] and gamed["connected"]  # failed on the slot alone
        assert gamed["distance_error_rms"] < 0.05 and held["distance_error_rms"] < 0.05
        assert held["slot_error_rms"] < 0.2 < SUCCESS_SLOT_ERROR < gamed["slot_error_rms"]


# --------------------------------------------------------------------------- success
def _held_stats() -> EpisodeStats:
    """One environment's statistics of a held formation: safe, connected, slot error
    0.1 m over 10 window steps."""
    stats = EpisodeStats.zeros(1, 3)
    stats.steady_steps[:] = 10
    stats.steady_slot_sq[:] = 10 * 0.1**2
    stats.steady_slot_sq_max[:] = 0.1**2
    stats.steady_substeps[:] = 20
    stats.min_clearance[:] = 1.0
    return stats


@pytest.mark.parametrize(
    "failure",
    [
        "robot collision",
        "obstacle collision",
        "disconnected",
        "diverged",
        "not finite",
        "slot error",
        "no window",
    ],
)
def test_success_fails_for_each_reason_alone(failure):
    followers = np.zeros((1, 3, 5))
    ok = episode_metrics(_held_stats(), np.array([10.0]), followers, 0)
    assert ok["success"] and ok["slot_error_rms"] == pytest.approx(0.1)
    stats = _held_stats()
    if failure == "robot collision":
        stats.ever_collided[0, 1] = True
    elif failure == "obstacle collision":
        stats.ever_obstacle_hit[0, 2] = True
    elif failure == "disconnected":
        stats.ever_disconnected[0, 0] = True
    elif failure == "diverged":
        stats.diverged[0] = True
    elif failure == "not finite":
        followers = followers.copy()
        followers[0, 1, 0] = np.nan
    elif failure == "slot error":  # just above the bound, every flag clean
        stats.steady_slot_sq[:] = 10 * (SUCCESS_SLOT_ERROR * 1.001) ** 2
    else:
        stats.steady_steps[:] = 0
    m = episode_metrics(stats, np.array([10.0]), followers, 0)
    assert m["success"] is False
    if failure == "slot error":
        assert not (m["collision"] or m["diverged"]) and m["connected"]
        assert is_success(False, False, True, False, SUCCESS_SLOT_ERROR)  # the bound passes


# --------------------------------------------------------------------------- saved states
def _in_window_sim() -> FormationSim:
    cfg = short("default", **{"termination.on_collision": False})
    sim = FormationSim(cfg, batch_size=2, controller=TestController(), fast=False)
    sim.reset([1, 2])
    rng = np.random.default_rng(3)
    for _ in range(30):  # 1.5 s of 2 s: the steps ending at 1.0 .. 1.5 s in the window
        sim.step(rng.uniform(-0.3, 0.3, (2, 3, 2)))
    assert sim.require_state().stats.steady_steps.tolist() == [11, 11]
    return sim


def test_slot_accumulators_survive_save_load_copy_and_pickle(tmp_path):
    sim = _in_window_sim()
    state_io.save(sim, tmp_path / "s")
    loaded = FormationSim(sim.config, batch_size=2, controller=TestController(), fast=False)
    state_io.load(loaded, tmp_path / "s")
    for other, what in (
        (loaded, "loaded"),
        (copy.deepcopy(sim), "deepcopy"),
        (pickle.loads(pickle.dumps(sim)), "pickle"),
    ):
        assert_same_state(state_arrays(sim), state_arrays(other), what)
        assert other.require_state().stats.steady_slot_sq.any(), what


def test_a_state_of_the_previous_version_is_refused_naming_the_fields(tmp_path):
    sim = _in_window_sim()
    meta, arrays = state_io.sim_state(sim)
    stats_tree = meta["state"]["object"]["stats"]["object"]
    old = json.loads(json.dumps(meta))
    old["version"] = 1
    for name in ("steady_steps", "steady_slot_sq", "steady_slot_sq_max"):
        del old["state"]["object"]["stats"]["object"][name]
    fresh = FormationSim(sim.config, batch_size=2, controller=TestController(), fast=False)
    with pytest.raises(
        ValueError,
        match=r"version 1 has no state\.stats\.steady_steps, "
        r"state\.stats\.steady_slot_sq",
    ):
        state_io.restore_sim_state(fresh, old, arrays)
    # the same lack under the current version number: refused too, naming the field
    lacking = json.loads(json.dumps(meta))
    del lacking["state"]["object"]["stats"]["object"]["steady_slot_sq_max"]
    assert "steady_slot_sq_max" in stats_tree
    with pytest.raises(ValueError, match=r"state\.stats has no steady_slot_sq_max"):
        state_io.restore_sim_state(fresh, lacking, arrays)
    assert {f.name for f in dataclasses.fields(EpisodeStats)} >= {
        "steady_steps",
        "steady_slot_sq",
        "steady_slot_sq_max",
    }


def test_the_slot_reward_term_pays_for_the_slot_not_for_the_distance_alone():
    from formation_env.observation import reward
    from formation_env.presets import get_preset

    cfg = get_preset("default", **{"reward.w_slot": 2.0, "reward.slot_scale": 0.5})
    d_des = np.full((1, 2), 3.0)
    e_d = np.zeros((1, 2))
    e_psi = np.array([[0.0, np.pi / 2]])  # on the slot / turned a quarter round the leader
    zero = np.zeros((1, 2))
    with_slot = reward(cfg, e_d, e_psi, zero, zero, d_des)
    without = reward(get_preset("default"), e_d, e_psi, zero, zero, d_des)
    gain = with_slot - without
    assert gain[0, 0] == pytest.approx(2.0)  # exactly on the slot
    slot = 2 * 3.0 * np.sin(np.pi / 4)  # 4.24 m away from it
    assert gain[0, 1] == pytest.approx(2.0 * np.exp(-((slot / 0.5) ** 2))) and gain[0, 1] < 1e-20
    with pytest.raises(ValueError, match="desired distance"):
        reward(cfg, e_d, e_psi, zero, zero)
