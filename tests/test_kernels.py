"""The compiled fast path (formation_env.kernels) against the plain numpy reference.

Stated tolerance: after hundreds of sub-steps the two paths agree to 1e-9 absolute (m,
rad, m/s, rad/s, N m, and the accumulated statistics, relative to 1 + |value|), and every
event flag and counter is equal. They are the same formulas in the same order; only the
last bit of ``exp``/``sin`` may differ (numpy's SIMD loops vs libm), so most runs agree
bit for bit. The kernel's results are bit-identical across batch sizes and between its
single- and multi-threaded versions.

The reference below is the numpy sub-step loop of ``FormationSim.step`` (faults, RK4 of
followers and leader, events, accumulators) written out on the same building blocks.
Needs numba (the ``fast`` extra); skipped without it. Compiled code is cached on disk,
so only the first run on a machine pays the compile time (docs/performance.md).
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np
import pytest
from conftest import assert_same_state, short, state_arrays

pytest.importorskip("numba")

from formation_env import core, kernels  # noqa: E402
from formation_env.core import FormationSim  # noqa: E402
from formation_env.dynamics import rk4_followers, rk4_leader  # noqa: E402
from formation_env.events import compute_events, pair_distances  # noqa: E402
from formation_env.formation import desired  # noqa: E402
from formation_env.geometry import distance_bearing, wrap_angle  # noqa: E402
from formation_env.leader import leader_velocity  # noqa: E402
from formation_env.presets import get_preset  # noqa: E402

if not kernels.AVAILABLE:  # pragma: no cover
    pytest.skip("formation_env.kernels disabled (FORMATION_ENV_DISABLE_NUMBA)", allow_module_level=True)

TOL = 1e-9
SUPPORTS_FAST = "fast" in inspect.signature(FormationSim.__init__).parameters


@pytest.fixture(scope="module", autouse=True)
def compiled() -> float:
    """Compile (first run on a machine) or load (cached) the kernels once per module."""
    return kernels.warm_up()


def _accumulators(b: int, f: int) -> dict[str, Any]:
    return {"collided": np.zeros((b, f), bool), "obstacle_hit": np.zeros((b, f), bool),
            "connected_all": np.ones((b, f), bool), "min_clear": np.full((b, f), np.inf),
            "cmd_sq": np.zeros((b, f)), "cmd_var": np.zeros((b, f)),
            "diverged": np.zeros(b, bool)}


def reference_block(sim: FormationSim, command: np.ndarray, n_sub: int,
                    acc: dict[str, np.ndarray]) -> None:
    """``n_sub`` sub-steps of FormationSim.step's numpy loop under a held command (with an
    inner loop: a command zeroed by a divergence stays zero until the block ends)."""
    limit = getattr(core, "DIVERGENCE_LIMIT", np.inf)
    st, cfg = sim.state, sim.config
    assert st is not None
    ep, stats = st.episode, st.stats
    h, tau_max = cfg.sim.physics_dt, cfg.action.torque_limit
    steady_start = 0.5 * cfg.sim.duration
    lead_vel = lambda t: leader_velocity(ep.leader, t)  # noqa: E731
    prev_cmd = st.commanded_torque
    for _ in range(n_sub):
        effectiveness, bias = ep.faults.evaluate(st.time)
        applied = effectiveness * command + bias
        new = rk4_followers(st.followers, applied, ep.disturbance, st.time, h, ep.plant,
                            sim.axle_offset)
        blown = ~np.all(np.isfinite(new) & (np.abs(new) < limit), axis=(1, 2))
        if blown.any():
            acc["diverged"] |= blown
            new = np.where(blown[:, None, None], st.followers, new)
            applied = np.where(blown[:, None, None], 0.0, applied)
            command = np.where(blown[:, None, None], 0.0, command)
        st.followers = new
        st.leader_pose = rk4_leader(st.leader_pose, lead_vel, st.time, h, sim.axle_offset)
        st.time = st.time + h
        st.ticks += 1
        poses = np.concatenate([st.leader_pose[:, None, :], st.followers[:, :, :3]], axis=1)
        ev = compute_events(poses, ep.obstacles, sim.parents, sim.axle_offset,
                            cfg.sensing.collision_radius, cfg.sensing.comm_range)
        acc["collided"] |= ev.robot_collision[:, 1:]
        acc["obstacle_hit"] |= ev.clearance[:, 1:] < 0.0
        acc["connected_all"] &= ev.connected
        acc["min_clear"] = np.minimum(acc["min_clear"], ev.clearance[:, 1:])
        stats.torque_sq_sum += applied * applied
        started = (stats.substeps > 0)[:, None, None]
        stats.torque_variation += np.where(started, np.abs(applied - st.applied_torque), 0.0)
        stats.peak_torque = np.maximum(stats.peak_torque, np.abs(applied).max(axis=-1))
        acc["cmd_sq"] += np.mean((command / tau_max) ** 2, axis=-1)
        acc["cmd_var"] += np.mean(np.abs(command - prev_cmd), axis=-1) / tau_max
        prev_cmd = command
        st.applied_torque = applied
        st.commanded_torque = command
        stats.substeps += 1
        in_window = st.time > steady_start - 1e-9
        if in_window.any():
            d_des, p_des, _, _ = desired(cfg.formation, st.time)
            e_d = ev.edge_distance - d_des
            _, psi = distance_bearing(poses[:, sim.parents], poses[:, 1:], sim.axle_offset)
            e_p = wrap_angle(psi - p_des)
            w = in_window[:, None]
            stats.steady_distance_sq += np.where(w, e_d * e_d, 0.0)
            stats.steady_bearing_sq += np.where(w, e_p * e_p, 0.0)
            stats.steady_substeps += in_window


def kernel_block(sim: FormationSim, command: np.ndarray, n_sub: int,
                 acc: dict[str, np.ndarray], parallel: bool | None = None) -> None:
    kernels.StepKernel(sim, **acc, parallel=parallel)(command, n_sub)


def _sims(cfg: Any, seeds: np.ndarray) -> tuple[FormationSim, FormationSim]:
    pair = []
    for _ in range(2):
        sim = FormationSim(cfg, batch_size=len(seeds))
        sim.reset(seeds)
        pair.append(sim)
    return pair[0], pair[1]


def _assert_close(ref: dict[str, np.ndarray], fast: dict[str, np.ndarray], what: str) -> None:
    assert ref.keys() == fast.keys()
    for key in ref:
        a, b = ref[key], fast[key]
        assert a.shape == b.shape and a.dtype == b.dtype, f"{what}: {key} shape/dtype"
        if a.dtype.kind == "f":
            assert np.array_equal(np.isfinite(a), np.isfinite(b)), f"{what}: {key} finiteness"
            fin = np.isfinite(a)
            assert np.array_equal(a[~fin], b[~fin], equal_nan=True), f"{what}: {key} inf/nan"
            err = np.abs(a[fin] - b[fin]) / (1.0 + np.abs(a[fin]))
            assert err.max(initial=0.0) <= TOL, f"{what}: {key} differs by {err.max():.3g}"
        else:
            assert np.array_equal(a, b), f"{what}: {key} differs"


def _compare_blocks(cfg: Any, seeds: np.ndarray, blocks: int, n_sub: int, scale: float,
                    prepare: Any = None) -> dict[str, np.ndarray]:
    ref, fast = _sims(cfg, seeds)
    if prepare is not None:
        prepare(ref)
        prepare(fast)
    rng = np.random.default_rng(7)
    b, f = len(seeds), cfg.num_followers
    acc_ref, acc_fast = _accumulators(b, f), _accumulators(b, f)
    for k in range(blocks):
        command = rng.uniform(-scale, scale, (b, f, 2))
        reference_block(ref, command, n_sub, acc_ref)
        kernel_block(fast, command, n_sub, acc_fast)
        _assert_close(state_arrays(ref), state_arrays(fast), f"block {k}")
        _assert_close(acc_ref, acc_fast, f"block {k} accumulators")
    return acc_ref


@pytest.mark.parametrize("preset,overrides", [
    ("default", {}),
    ("faults-heavy", {"leader.kind": "random", "disturbance.kind": "random"}),
    ("large", {"leader.kind": "figure_eight"}),
    ("formation-switch", {"formation.switch_time": 0.5, "formation.switch_duration": 1.0}),
    ("default", {"leader.kind": "straight_turn", "leader.turn_time": 0.5}),
    ("default", {"leader.kind": "circle", "faults.kind": "random"}),
])
def test_kernel_matches_numpy_reference(preset: str, overrides: dict[str, Any]) -> None:
    """Random held torques over 2 s of sub-steps (the steady-state window included)."""
    cfg = short(preset, **overrides)
    acc = _compare_blocks(cfg, np.arange(3), blocks=100, n_sub=4, scale=20.0)
    assert np.all(acc["cmd_sq"] > 0.0)  # the blocks ran under nonzero random torques


def test_kernel_events_match_reference() -> None:
    """Collisions (own and the leader's), an obstacle overlap and a lost edge all occur and
    are flagged exactly as by the numpy events."""
    cfg = short("obstacles", **{"obstacles.encounter_time": [0.3, 0.6]})

    def prepare(sim: FormationSim) -> None:
        st = sim.state
        assert st is not None
        st.followers[0, 1, :2] = st.followers[0, 0, :2] + [0.7, 0.7]  # inside R_m
        st.followers[1, 2, :2] += [6.0, -6.0]  # beyond the range D of its leader
        st.followers[2, 0, :2] = st.episode.obstacles[2, 0, :2] + [0.3, 0.0]  # in an obstacle

    acc = _compare_blocks(cfg, np.arange(3), blocks=30, n_sub=2, scale=30.0, prepare=prepare)
    assert acc["collided"][0, :2].all() and acc["obstacle_hit"][2, 0]
    assert not acc["connected_all"][1, 2] and np.isfinite(acc["min_clear"]).all()


def test_divergence_freezes_like_numpy() -> None:
    """A blown-up environment keeps its last finite state with zero torque, the others go
    on; flags and the frozen state match the numpy loop."""
    cfg = short("default")
    ref, fast = _sims(cfg, np.arange(3))
    acc_ref, acc_fast = _accumulators(3, 3), _accumulators(3, 3)
    command = np.full((3, 3, 2), 10.0)
    command[1, 2] = [1e12, -1e12]  # environment 1 blows up in the first sub-step
    for _ in range(3):
        reference_block(ref, command, 2, acc_ref)
        kernel_block(fast, command, 2, acc_fast)
        _assert_close(state_arrays(ref), state_arrays(fast), "after divergence")
        _assert_close(acc_ref, acc_fast, "accumulators after divergence")
    assert acc_fast["diverged"].tolist() == [False, True, False]


def test_collision_threshold_is_exact() -> None:
    """Pairs at R_m and one ulp either side: the kernel's squared-distance shortcut never
    changes the outcome of ``distance < R_m``."""
    r_m = 1.5
    rng = np.random.default_rng(3)
    for _ in range(200):
        angle = rng.uniform(-np.pi, np.pi)
        gap = np.nextafter(r_m, rng.choice([0.0, 10.0])) if rng.uniform() < 0.7 else r_m
        base = rng.uniform(-50, 50, 2)
        pos = np.zeros((3, 3))
        pos[0, :2] = base
        pos[1, :2] = base + gap * np.array([np.cos(angle), np.sin(angle)])
        pos[2, :2] = base + 10.0
        expected = np.any(pair_distances(pos[None, :, :2]) < r_m, axis=-1)[0]
        hit = np.zeros(3, dtype=bool)
        kernels._collisions(pos, r_m, hit)
        assert np.array_equal(hit, expected)


def test_kernel_independent_of_batch_size_and_threads() -> None:
    """Seeds run together (serial and multi-threaded kernel) or one by one: identical."""
    cfg = short("faults-heavy")
    seeds = np.array([4, 9, 11, 12])
    rng = np.random.default_rng(5)
    commands = rng.uniform(-15.0, 15.0, (20, len(seeds), cfg.num_followers, 2))
    results = []
    for parallel in (False, True):
        sim = FormationSim(cfg, batch_size=len(seeds))
        sim.reset(seeds)
        acc = _accumulators(len(seeds), cfg.num_followers)
        for command in commands:
            kernel_block(sim, command, 2, acc, parallel=parallel)
        results.append((state_arrays(sim), {k: v.copy() for k, v in acc.items()}))
    assert_same_state(results[0][0], results[1][0], "serial vs parallel")
    assert_same_state(results[0][1], results[1][1], "serial vs parallel accumulators")
    for i, seed in enumerate(seeds):
        one = FormationSim(cfg, batch_size=1)
        one.reset([int(seed)])
        acc = _accumulators(1, cfg.num_followers)
        for command in commands:
            kernel_block(one, command[i:i + 1], 2, acc)
        whole = {k: v[i:i + 1] for k, v in results[0][0].items()}
        assert_same_state(whole, state_arrays(one), f"seed {seed} alone vs in a batch")
        assert_same_state({k: v[i:i + 1] for k, v in results[0][1].items()}, acc, f"seed {seed}")


def test_kernel_leaves_earlier_arrays_alone() -> None:
    """Arrays a caller kept from before a step are not written in place."""
    sim = FormationSim(short("default"), batch_size=2)
    sim.reset([0, 1])
    assert sim.state is not None
    kept = sim.state.followers
    before = kept.copy()
    kernel_block(sim, np.full((2, 3, 2), 5.0), 3, _accumulators(2, 3))
    assert np.array_equal(kept, before) and not np.array_equal(sim.state.followers, before)


@pytest.mark.skipif(not SUPPORTS_FAST, reason="FormationSim has no fast switch (patch not applied)")
@pytest.mark.parametrize("preset,mode", [("default", "residual"), ("obstacles", "torque"),
                                         ("large", "residual"), ("faults-heavy", "torque")])
def test_env_steps_fast_vs_numpy(preset: str, mode: str) -> None:
    """Whole env steps through FormationSim (inner loop, sensing, observations, resets):
    fast=True and fast=False agree to the stated tolerance."""
    from conftest import TestController

    cfg = short(preset, **{"action.mode": mode})
    sims = [FormationSim(cfg, batch_size=3, controller=TestController(), fast=fast)  # type: ignore[call-arg]
            for fast in (False, True)]
    for sim in sims:
        sim.reset([0, 1, 2])
    rng = np.random.default_rng(2)
    for k in range(60):
        action = rng.uniform(-0.5, 0.5, (3, cfg.num_followers, 2))
        outs = []
        for sim in sims:
            assert sim.state is not None
            if sim.state.done.any():
                done = sim.state.done.copy()
                sim.reset(np.flatnonzero(done) + 100 + k, mask=done)
            outs.append(sim.step(action))
        _assert_close(state_arrays(sims[0]), state_arrays(sims[1]), f"step {k}")
        for name in ("observation", "reward", "cost", "terminated", "truncated", "collision",
                     "connected", "obstacle_clearance", "distance_error", "bearing_error",
                     "fault_effectiveness", "fault_bias", "algebraic_connectivity"):
            a, b = np.asarray(getattr(outs[0], name)), np.asarray(getattr(outs[1], name))
            if a.dtype.kind == "f":
                assert np.allclose(a, b, rtol=TOL, atol=TOL, equal_nan=True), f"step {k}: {name}"
            else:
                assert np.array_equal(a, b), f"step {k}: {name}"


def test_step_kernel_needs_a_reset_state() -> None:
    sim = FormationSim(short("default"), batch_size=1)
    with pytest.raises(RuntimeError, match="reset"):
        kernels.StepKernel(sim, **_accumulators(1, 3))


@pytest.mark.parametrize("preset", ["default", "obstacles", "large", "obstacle-inboard"])
def test_observe_fast_matches_numpy(preset: str) -> None:
    """observation.observe(fast=True) gives the numpy features (float32) on states with
    obstacles in range and lost leader messages."""
    from formation_env.observation import observe

    cfg = get_preset(preset, **{"sensing.message_loss": 0.3})
    sim = FormationSim(cfg, batch_size=4, controller="ppc")
    sim.reset([0, 1, 2, 3])
    assert sim.state is not None
    zero = np.zeros((4, cfg.num_followers, 2))
    seen_obstacle = False
    for k in range(120):
        if sim.state.done.any():
            break
        sim.step(zero)
        s = sim.last_sensing
        assert s is not None
        ref = observe(cfg, s, sim.state.inner_torque)
        fast = observe(cfg, s, sim.state.inner_torque, fast=True)
        assert fast.dtype == ref.dtype == np.float32 and fast.shape == ref.shape
        np.testing.assert_allclose(fast, ref, rtol=1e-6, atol=1e-6, err_msg=f"step {k}")
        seen_obstacle |= bool(s.obstacle_mask.any())
    if preset.startswith("obstacle"):
        assert seen_obstacle


def test_compiled_lambda2_matches_lapack() -> None:
    """events.algebraic_connectivity(fast=True) (cyclic Jacobi, N <= JACOBI_MAX_ROBOTS)
    against numpy's LAPACK eigvalsh on random graphs, connected and not."""
    from formation_env.events import JACOBI_MAX_ROBOTS, algebraic_connectivity

    rng = np.random.default_rng(11)
    disconnected = connected = 0
    for n in (2, 3, 4, 7, 17, JACOBI_MAX_ROBOTS, JACOBI_MAX_ROBOTS + 1):
        for spread in (2.0, 6.0, 12.0):
            pos = rng.uniform(-spread, spread, (20, n, 2))
            ref = algebraic_connectivity(pos, 5.0)
            fast = algebraic_connectivity(pos, 5.0, fast=True)
            np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-9)
            assert np.array_equal(fast > 0, ref > 0)
            disconnected += int((ref == 0).sum())
            connected += int((ref > 0).sum())
    assert disconnected > 20 and connected > 20  # both kinds of graph were drawn
