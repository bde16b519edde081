"""The compiled physics (formation_env.compiled.physics) against the numpy reference
(formation_env.substeps), and whole env steps on both paths.

Stated tolerance: after hundreds of sub-steps the two paths agree to 1e-9 absolute (m,
rad, m/s, rad/s, N m, and the accumulated statistics, relative to 1 + |value|), and every
event flag and counter is equal. They are the same formulas in the same order; only the
last bit of ``exp``/``sin`` may differ (numpy's SIMD loops vs libm), so most runs agree
bit for bit. The kernel's results are bit-identical across batch sizes and between its
single- and multi-threaded versions.

Needs numba (a dependency); skipped without it. Compiled code is cached on disk,
so only the first run on a machine pays the compile time (docs/performance.md).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from conftest import assert_same_state, short, state_arrays

pytest.importorskip("numba")

from formation_env.compiled import jit  # noqa: E402
from formation_env.compiled.events import collisions  # noqa: E402
from formation_env.compiled.physics import episode_arrays  # noqa: E402
from formation_env.core import FormationSim  # noqa: E402
from formation_env.events import pair_distances  # noqa: E402
from formation_env.fast_step import physics_args  # noqa: E402
from formation_env.metrics import StepEvents  # noqa: E402
from formation_env.presets import get_preset  # noqa: E402
from training.benchmarks.physics_blocks import (  # noqa: E402
    accumulators,
    kernel_block,
    reference_block,
)

if not jit.AVAILABLE:  # pragma: no cover
    pytest.skip("numba disabled (FORMATION_ENV_DISABLE_NUMBA)", allow_module_level=True)

TOL = 1e-9


def _as_dict(events: StepEvents) -> dict[str, np.ndarray]:
    return {
        f.name: np.array(getattr(events, f.name), copy=True) for f in dataclasses.fields(events)
    }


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


def _compare_blocks(
    cfg: Any, seeds: np.ndarray, blocks: int, n_sub: int, scale: float, prepare: Any = None
) -> dict[str, np.ndarray]:
    ref, fast = _sims(cfg, seeds)
    if prepare is not None:
        prepare(ref)
        prepare(fast)
    rng = np.random.default_rng(7)
    b, f = len(seeds), cfg.num_followers
    acc_ref, acc_fast = accumulators(b, f), accumulators(b, f)
    for k in range(blocks):
        command = rng.uniform(-scale, scale, (b, f, 2))
        reference_block(ref, command, n_sub, acc_ref)
        kernel_block(fast, command, n_sub, acc_fast)
        _assert_close(state_arrays(ref), state_arrays(fast), f"block {k}")
        _assert_close(_as_dict(acc_ref), _as_dict(acc_fast), f"block {k} accumulators")
    return _as_dict(acc_ref)


@pytest.mark.parametrize(
    "preset,overrides",
    [
        ("default", {}),
        ("faults-heavy", {"leader.kind": "random", "disturbance.kind": "random"}),
        ("large", {"leader.kind": "figure_eight"}),
        ("formation-switch", {"formation.switch_time": 0.5, "formation.switch_duration": 1.0}),
        ("default", {"leader.kind": "straight_turn", "leader.turn_time": 0.5}),
        ("default", {"leader.kind": "circle", "faults.kind": "random"}),
    ],
)
def test_kernel_matches_numpy_reference(preset: str, overrides: dict[str, Any]) -> None:
    """Random held torques over 2 s of sub-steps (the steady-state window included)."""
    cfg = short(preset, **overrides)
    acc = _compare_blocks(cfg, np.arange(3), blocks=100, n_sub=4, scale=20.0)
    assert np.all(acc["cmd_sq"] > 0.0)  # the blocks ran under nonzero random torques


def test_kernel_events_match_reference() -> None:
    """Collisions (own and the leader's), an obstacle overlap and a lost edge all occur and
    are flagged exactly as by the numpy events."""
    cfg = short("obstacles")  # the follower is moved into an obstacle by hand below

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
    acc_ref, acc_fast = accumulators(3, 3), accumulators(3, 3)
    command = np.full((3, 3, 2), 10.0)
    command[1, 2] = [1e12, -1e12]  # environment 1 blows up in the first sub-step
    for _ in range(3):
        reference_block(ref, command, 2, acc_ref)
        kernel_block(fast, command, 2, acc_fast)
        _assert_close(state_arrays(ref), state_arrays(fast), "after divergence")
        _assert_close(_as_dict(acc_ref), _as_dict(acc_fast), "accumulators after divergence")
    assert acc_fast.diverged.tolist() == [False, True, False]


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
        collisions(pos, r_m, hit)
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
        acc = accumulators(len(seeds), cfg.num_followers)
        for command in commands:
            kernel_block(sim, command, 2, acc, parallel=parallel)
        results.append((state_arrays(sim), _as_dict(acc)))
    assert_same_state(results[0][0], results[1][0], "serial vs parallel")
    assert_same_state(results[0][1], results[1][1], "serial vs parallel accumulators")
    for i, seed in enumerate(seeds):
        one = FormationSim(cfg, batch_size=1)
        one.reset([int(seed)])
        acc = accumulators(1, cfg.num_followers)
        for command in commands:
            kernel_block(one, command[i : i + 1], 2, acc)
        whole = {k: v[i : i + 1] for k, v in results[0][0].items()}
        assert_same_state(whole, state_arrays(one), f"seed {seed} alone vs in a batch")
        assert_same_state(
            {k: v[i : i + 1] for k, v in results[0][1].items()}, _as_dict(acc), f"seed {seed}"
        )


def test_kernel_leaves_earlier_arrays_alone() -> None:
    """Arrays a caller kept from before a step are not written in place."""
    sim = FormationSim(short("default"), batch_size=2)
    sim.reset([0, 1])
    assert sim.state is not None
    kept = sim.state.followers
    before = kept.copy()
    kernel_block(sim, np.full((2, 3, 2), 5.0), 3, accumulators(2, 3))
    assert np.array_equal(kept, before) and not np.array_equal(sim.state.followers, before)


@pytest.mark.parametrize(
    "preset,mode",
    [
        ("default", "residual"),
        ("obstacles", "torque"),
        ("large", "residual"),
        ("faults-heavy", "torque"),
    ],
)
def test_env_steps_fast_vs_numpy(preset: str, mode: str) -> None:
    """Whole env steps through FormationSim (inner loop, sensing, observations, resets):
    fast=True and fast=False agree to the stated tolerance."""
    from conftest import TestController

    cfg = short(preset, **{"action.mode": mode})
    sims = [
        FormationSim(cfg, batch_size=3, controller=TestController(), fast=fast)
        for fast in (False, True)
    ]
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
        for name in (
            "observation",
            "reward",
            "cost",
            "terminated",
            "truncated",
            "collision",
            "connected",
            "obstacle_clearance",
            "distance_error",
            "bearing_error",
            "fault_effectiveness",
            "fault_bias",
            "algebraic_connectivity",
        ):
            a, b = np.asarray(getattr(outs[0], name)), np.asarray(getattr(outs[1], name))
            if a.dtype.kind == "f":
                assert np.allclose(a, b, rtol=TOL, atol=TOL, equal_nan=True), f"step {k}: {name}"
            else:
                assert np.array_equal(a, b), f"step {k}: {name}"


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


def _same_record(a: Any, b: Any, where: str) -> int:
    """Assert ``b`` is ``a`` rebuilt field by field (the same arrays, equal scalars);
    returns the number of leaves compared."""
    assert type(a) is type(b), where
    if isinstance(a, tuple):
        assert a._fields == b._fields if hasattr(a, "_fields") else len(a) == len(b), where
        return sum(
            _same_record(x, y, f"{where}.{name}")
            for name, x, y in zip(getattr(a, "_fields", range(len(a))), a, b, strict=True)
        )
    if isinstance(a, np.ndarray):
        assert np.shares_memory(a, b) and a.shape == b.shape and a.dtype == b.dtype, where
    else:
        assert a == b, where
    return 1


def _leaves(record: Any) -> int:
    return sum(map(_leaves, record)) if isinstance(record, tuple) else 1


def test_records_cross_into_compiled_code_as_tuples_and_come_back_by_name() -> None:
    """physics_record and env_step_record rebuild every field of the records from their
    plain-tuple form (jit.as_tuple) in declaration order."""
    import numba

    from formation_env.compiled.env_step import env_step_record
    from formation_env.compiled.jit import as_tuple
    from formation_env.compiled.physics import physics_record
    from formation_env.fast_step import fused_step

    cfg = short("faults-heavy", **{"action.mode": "reference"})
    sim = FormationSim(cfg, batch_size=2, controller="ppc")
    sim.reset([0, 1])
    st = sim.require_state()
    args = physics_args(
        cfg, sim.parents, st, episode_arrays(st.episode), StepEvents.zeros(2, 3), zero_persists=True
    )
    back = numba.njit(lambda t: physics_record(t))(as_tuple(args))
    assert _same_record(args, back, "PhysicsArgs") == _leaves(as_tuple(args)) > 40
    captured: dict[str, Any] = {}

    def grab(env_step: Any, eargs: Any, state: Any) -> None:
        captured["args"] = eargs

    import formation_env.fast_step as fs

    original = fs.es.run
    fs.es.run = grab
    try:
        compiled = sim.controller.compiled_env_step()
        residual, reference = sim._plan(np.zeros((2, 3, 2)))
        fused_step(
            cfg,
            st,
            args,
            compiled,
            sim.controller,
            residual,
            reference,
            fs.sense_buffers(cfg, sim.parents, st, *sim.robot_arrays()),
        )
    finally:
        fs.es.run = original
    eargs = captured["args"]
    rebuilt = numba.njit(lambda t: env_step_record(t))(as_tuple(eargs))
    assert _same_record(eargs, rebuilt, "EnvStepArgs") == _leaves(as_tuple(eargs)) > 100


_COLD_CHILD = """
import numpy as np
from formation_env.core import FormationSim
from formation_env.presets import get_preset
from formation_env.compiled import env_step, sensing
sim = FormationSim(get_preset("default", **{"sim.duration": 1.0}), batch_size=1,
                   controller="ppc", fast=True)
sim.reset(0)
sim.step(np.zeros((1, sim.num_followers, 2)))
assert sim.controller.compiled_env_step() is not None
for fn in (sensing.sense_block, env_step.reference_into):
    print(fn.py_func.__name__, len(fn.signatures),
          sum(any("Literal" in str(t) for t in sig) for sig in fn.signatures))
"""


@pytest.mark.slow
def test_fused_env_step_compiles_each_shared_piece_once(tmp_path) -> None:
    """numba compiles a called function once per *literal* argument value it sees: a piece
    called with the constants True and False (or 0 and a loop variable) compiles twice,
    seconds of a cold start each. With an empty cache (a subprocess: a filled cache loads
    the callers whole and records no callee signature), a reset and a fused PPC env step
    compile the sensing and the reference shaping once each, with no literal-typed
    specialisation. Slow: a cold compile (~30 s)."""
    import os
    import subprocess
    import sys

    pytest.importorskip("baselines")
    res = subprocess.run(
        [sys.executable, "-c", _COLD_CHILD],
        capture_output=True,
        text=True,
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    counts = {
        name: (int(n), int(lit))
        for name, n, lit in (line.split() for line in res.stdout.strip().splitlines())
    }
    assert counts == {"sense_block": (1, 0), "reference_into": (1, 0)}, counts


def test_compiled_plant_fields_are_the_coefficient_names() -> None:
    """The compiled plant vector's order (``PLANT_FIELDS``, spelled out because the compiled
    layer may not import the core) is the core's ``COEFFICIENT_NAMES`` and the fields of
    ``PlantCoefficients``: a coefficient renamed or added on one side fails here."""
    from formation_env import dynamics
    from formation_env.compiled.dynamics import PLANT_FIELDS

    names = tuple(f.name for f in dataclasses.fields(dynamics.PlantCoefficients))
    assert PLANT_FIELDS == dynamics.COEFFICIENT_NAMES == names
