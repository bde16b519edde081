"""Stepping over an active mask, ``FormationSim.step(action, active=mask)``: inactive
environments are not advanced at all, their rows of the step output are those of a step
of no sub-steps, and the active ones give bit for bit what they give with every
environment active, on both engines (numpy and compiled: the fused PPC env step, the
per-tick path, the torque mode), with noise, faults, obstacles and the PPC."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from conftest import (
    NOISY,
    TestController,
    assert_same_state,
    assert_unchanged,
    short,
    snapshot,
)
from conftest import state_arrays as sim_arrays

from formation_env.compiled import jit
from formation_env.compiled.jit import _split_ranges, active_ranges, run_split
from formation_env.core import FormationSim

CASES = {
    # the fused compiled env step of the PPC (compiled engine)
    "residual-ppc": ({"reward.w_cost": 1.0}, "ppc"),
    # reference shaping, the controller's features, the relative reward's twin
    "reference-ppc-features-relative": (
        {
            "action.mode": "reference",
            "observation.controller_state": True,
            "observation.neighbors": True,
            "reward.relative": True,
        },
        "ppc",
    ),
    # the per-tick path: a Python controller (the safety filter around the PPC)
    "residual-ppc-safe": ({"action.residual_hold": "linear"}, "ppc-safe"),
    "residual-test-controller": ({}, "test"),
    "torque": ({"action.mode": "torque"}, None),
}
ENGINES = [
    pytest.param(False, id="numpy"),
    pytest.param(
        True,
        id="compiled",
        marks=pytest.mark.skipif(not jit.AVAILABLE, reason="needs numba"),
    ),
]
B, STEPS = 4, 19
OUTPUT_ROWS = (
    "observation",
    "reward",
    "cost",
    "terminated",
    "truncated",
    "collision",
    "obstacle_collision",
    "connected",
    "obstacle_clearance",
    "distance",
    "bearing",
    "distance_error",
    "bearing_error",
    "fault_effectiveness",
    "fault_bias",
    "funnel_violation",
    "diverged",
    "poses",
    "velocities",
)


def make(case: str, fast: bool, batch: int = B, **extra: Any) -> FormationSim:
    overrides, controller = CASES[case]
    # 1 s episodes: the steady-state window (slot errors) from step 10 on
    cfg = short("faults-heavy", **{**NOISY, "sim.duration": 1.0, **overrides, **extra})
    ctrl = TestController() if controller == "test" else controller
    return FormationSim(cfg, batch_size=batch, controller=ctrl, fast=fast)


def controller_arrays(obj: Any, batch: int, prefix: str = "", depth: int = 0) -> dict:
    """Copies of every array with the batch axis first under a controller's attributes."""
    out: dict[str, np.ndarray] = {}
    if isinstance(obj, np.ndarray):
        if obj.ndim >= 1 and obj.shape[0] == batch:
            out[prefix] = np.array(obj, copy=True)
        return out
    if depth > 6 or callable(obj):
        return out
    if isinstance(obj, dict):
        items: Any = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    elif hasattr(obj, "__dict__"):
        items = vars(obj).items()
    else:
        return out
    for key, value in items:
        out.update(controller_arrays(value, batch, f"{prefix}.{key}", depth + 1))
    return out


def env_record(sim: FormationSim, out: Any, b: int) -> dict[str, np.ndarray]:
    """Everything of environment ``b`` after a step: its output rows, its state, its
    controller's state and diagnostics (and its twin's state)."""
    rec = {f"out.{k}": np.array(getattr(out, k)[b], copy=True) for k in OUTPUT_ROWS}
    rec.update({f"state.{k}": v for k, v in sim_arrays(sim, b).items()})
    ctrl = controller_arrays(sim.controller, sim.batch_size)
    rec.update({f"ctrl{k}": v[b] for k, v in ctrl.items()})
    diagnostics = getattr(sim.controller, "diagnostics", None)
    if callable(diagnostics):
        rec.update({f"diag.{k}": np.asarray(v)[b] for k, v in diagnostics().items()})
    if sim.twin is not None:
        rec.update({f"twin.{k}": v for k, v in sim_arrays(sim.twin, b).items()})
    return rec


def assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str) -> None:
    assert a.keys() == b.keys(), f"{what}: {set(a) ^ set(b)}"
    diff = [
        k
        for k in a
        if a[k].shape != b[k].shape
        or not np.array_equal(a[k], b[k], equal_nan=np.asarray(a[k]).dtype.kind == "f")
    ]
    assert not diff, f"{what}: differ in {diff}"


def schedule() -> np.ndarray:
    """(STEPS, B) active masks: random, with an all-active and an all-inactive step, and
    environment 3 left out for a long stretch."""
    masks = np.random.default_rng(7).random((STEPS, B)) < 0.6
    masks[0] = True
    masks[3] = False
    masks[5:11, 3] = False
    return masks


@pytest.mark.parametrize("fast", ENGINES)
@pytest.mark.parametrize("case", list(CASES))
def test_active_environments_match_a_step_of_every_environment(case, fast):
    """Environment b's j-th step in the masked run equals its j-th step in a run where
    every environment steps every time (outputs, state, controller, twin), and an
    inactive environment neither moves nor reports a step."""
    masks = schedule()
    f = 3
    seeds = [3, 8, 13, 21]
    acts = np.random.default_rng(1).uniform(-0.5, 0.5, (B, STEPS, f, 2))
    masked = make(case, fast)
    last_obs = masked.reset(seeds)
    if fast and CASES[case][1] == "ppc":  # the fused compiled env step runs it
        assert masked.controller.compiled_env_step() is not None
    count = np.zeros(B, dtype=int)
    got: dict[tuple[int, int], dict[str, np.ndarray]] = {}
    for mask in masks:
        a = np.full((B, f, 2), 0.9)  # ignored where inactive
        for b in np.flatnonzero(mask):
            a[b] = acts[b, count[b]]
        before = {b: env_record_state(masked, b) for b in range(B)}
        out = masked.step(a, active=mask)
        now = masked.observation()
        for b in range(B):
            if mask[b]:
                got[(b, count[b])] = env_record(masked, out, b)
                count[b] += 1
                last_obs[b] = out.observation[b]
                continue
            assert_same(env_record_state(masked, b), before[b], f"inactive env {b} moved")
            assert np.array_equal(out.observation[b], last_obs[b]), f"env {b} observation"
            assert np.array_equal(now[b], last_obs[b])
            assert out.reward[b].tolist() == [0.0] * f and out.cost[b].tolist() == [0] * f
            assert not out.terminated[b] and not out.truncated[b] and not out.diverged[b]
            assert not out.collision[b].any() and not out.obstacle_collision[b].any()
            assert out.connected[b].all() and np.isinf(out.obstacle_clearance[b]).all()
    assert masked.require_state().steps.tolist() == count.tolist()
    assert count.min() < 10 < count.max()  # some stepped into the steady-state window
    full = make(case, fast)
    full.reset(seeds)
    for j in range(count.max()):
        a = np.stack([acts[b, min(j, STEPS - 1)] for b in range(B)])
        out = full.step(a)
        for b in range(B):
            if j < count[b]:
                assert_same(got[(b, j)], env_record(full, out, b), f"env {b} step {j}")


def env_record_state(sim: FormationSim, b: int) -> dict[str, np.ndarray]:
    rec = {f"state.{k}": v for k, v in sim_arrays(sim, b).items()}
    ctrl = controller_arrays(sim.controller, sim.batch_size)
    rec.update({f"ctrl{k}": v[b] for k, v in ctrl.items()})
    if sim.twin is not None:
        rec.update({f"twin.{k}": v for k, v in sim_arrays(sim.twin, b).items()})
    return rec


@pytest.mark.skipif(not jit.AVAILABLE, reason="needs numba")
@pytest.mark.parametrize("case", ["residual-ppc", "torque"])
def test_runs_split_over_threads_give_the_same(case, monkeypatch):
    """A batch large enough for the worker threads (the fused step from 64 followers
    stepped, the physics from 2048): the runs of active environments are split between
    them, and the active environments come out as with every one active."""
    monkeypatch.setattr(jit, "THREADS", 2)
    monkeypatch.setattr(jit, "PARALLEL_MIN_ROBOTS", 64)
    import formation_env.compiled.physics as physics

    monkeypatch.setattr(physics, "PARALLEL_MIN_ROBOTS", 64)
    b = 40
    mask = np.random.default_rng(3).random(b) < 0.7
    seeds = list(range(100, 100 + b))
    acts = np.random.default_rng(4).uniform(-0.5, 0.5, (3, b, 3, 2))
    masked, full = make(case, True, batch=b), make(case, True, batch=b)
    masked.reset(seeds)
    full.reset(seeds)
    for a in acts:
        out_m = masked.step(a, active=mask)
        out_f = full.step(a)
    assert mask.sum() * 3 >= 64 and len(active_ranges(mask)) > 4
    for k in np.flatnonzero(mask):
        assert_same(env_record(masked, out_m, k), env_record(full, out_f, k), f"env {k}")


@pytest.mark.parametrize("fast", ENGINES)
def test_nothing_active_changes_nothing(fast):
    sim = make("reference-ppc-features-relative", fast)
    sim.reset([1, 2, 3, 4])
    sim.step(np.full((B, 3, 2), 0.3))
    before = snapshot(sim)
    twin = sim_arrays(sim.twin)
    obs = sim.observation()
    out = sim.step(np.full((B, 3, 2), -0.3), active=np.zeros(B, dtype=bool))
    assert_unchanged(sim, before)
    assert_same_state(twin, sim_arrays(sim.twin), "twin")
    np.testing.assert_array_equal(out.observation, obs)
    assert not out.reward.any() and not out.terminated.any() and not out.truncated.any()


@pytest.mark.parametrize("fast", ENGINES)
def test_a_done_environment_steps_only_when_inactive(fast):
    sim = make("residual-ppc", fast, batch=2, **{"sim.duration": 0.25})  # 5 env steps
    sim.reset([5, 6])
    one = np.array([True, False])
    for _ in range(5):  # env 0 runs its episode to the end, env 1 waits
        out = sim.step(np.zeros((2, 3, 2)), active=one)
    assert out.truncated.tolist() == [True, False]
    assert sim.require_state().done.tolist() == [True, False]
    before = snapshot(sim)
    with pytest.raises(RuntimeError, match=r"environments \[0\] are done"):
        sim.step(np.zeros((2, 3, 2)))
    with pytest.raises(RuntimeError, match=r"environments \[0\] are done"):
        sim.step(np.zeros((2, 3, 2)), active=np.array([True, True]))
    assert_unchanged(sim, before)
    for k in range(5):  # env 1 now, env 0 stays done and reports no new ending
        out = sim.step(np.zeros((2, 3, 2)), active=~one)
        assert out.truncated.tolist() == [False, k == 4] and not out.terminated.any()
    assert sim.require_state().done.tolist() == [True, True]
    assert sim.require_state().steps.tolist() == [5, 5]


@pytest.mark.parametrize(
    "active",
    [
        np.ones(B + 1, dtype=bool),
        np.ones((B, 1), dtype=bool),
        np.ones(B, dtype=np.int64),
        np.ones(B),
        [1, 0, 1, 0],
        "all",
    ],
    ids=["long", "2-d", "int", "float", "int-list", "str"],
)
def test_a_bad_active_mask_is_refused_and_changes_nothing(active):
    sim = make("residual-test-controller", jit.AVAILABLE)
    sim.reset([1, 2, 3, 4])
    sim.step(np.zeros((B, 3, 2)))
    before = snapshot(sim)
    with pytest.raises(ValueError, match="active"):
        sim.step(np.zeros((B, 3, 2)), active=active)
    assert_unchanged(sim, before)


def test_a_bad_action_is_refused_in_inactive_rows_too():
    """The action is checked as a whole: the rule does not depend on ``active``."""
    sim = make("residual-test-controller", jit.AVAILABLE)
    sim.reset([1, 2, 3, 4])
    a = np.zeros((B, 3, 2))
    a[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        sim.step(a, active=np.array([True, False, True, True]))


def test_active_ranges_and_their_split_cover_each_environment_once():
    mask = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1, 1, 0], dtype=bool)
    ranges = active_ranges(mask)
    assert ranges == [(0, 2), (3, 4), (6, 10)]
    assert active_ranges(np.zeros(3, bool)) == [] and active_ranges(np.ones(3, bool)) == [(0, 3)]
    for parts in range(1, 9):
        split = _split_ranges(ranges, parts)
        envs = [b for part in split for lo, hi in part for b in range(lo, hi)]
        assert envs == np.flatnonzero(mask).tolist()
        sizes = [sum(hi - lo for lo, hi in part) for part in split]
        assert max(sizes) - min(sizes) <= 1
    seen: list[int] = []
    run_split(lambda lo, hi, out: out.extend(range(lo, hi)), 11, (seen,), True, ranges)
    assert seen == np.flatnonzero(mask).tolist()


def test_evaluation_never_restarts_a_finished_episode(monkeypatch):
    """Episodes that end early are left as they are (no reset after the first): the rows
    are those of the episodes run one at a time."""
    from training.evaluation.episodes import run_episodes
    from training.evaluation.policies import make_policy

    cfg = short("obstacles-simultaneous", **{"sim.duration": 16.0})
    spec = make_policy("ppc")
    resets: list[int] = []
    original = FormationSim.reset

    def counted(self, seeds, mask=None):
        resets.append(1)
        return original(self, seeds, mask)

    monkeypatch.setattr(FormationSim, "reset", counted)
    rows, _ = run_episodes(spec, cfg, [0, 1, 2])
    assert len(resets) == 1
    assert len({row["duration"] for row in rows}) > 1  # they did end at different times
    monkeypatch.setattr(FormationSim, "reset", original)
    alone = [run_episodes(spec, cfg, [s])[0][0] for s in (0, 1, 2)]
    for row, one in zip(rows, alone, strict=True):
        assert row.keys() == one.keys()
        for key in row:
            assert row[key] == one[key] or (row[key] != row[key] and one[key] != one[key]), key
