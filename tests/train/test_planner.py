"""The privileged planner (training/suite/planner.py) and the state replication it plans with
(training/suite/replica.py): replication is bit for bit, the planner is reproducible and
independent of the batch, its zero-only form is the PPC, and its chosen plan never scores
worse than the zero plan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation_env.core import FormationSim
from formation_env.tasks import get_task
from training.evaluation.evaluate import evaluate
from training.evaluation.policies import PolicySpec
from training.suite.planner import PlannerSettings, RecedingHorizonPlanner, evaluate_planner
from training.suite.replica import Replicator

TASK = "obstacles-simultaneous"
FIELDS = (
    "observation",
    "distance_error",
    "bearing_error",
    "collision",
    "obstacle_collision",
    "connected",
    "obstacle_clearance",
    "reward",
    "cost",
)
SMALL = dict(horizon=10, candidates=6, iterations=2, replan_every=5, knot_every=5, elites=2)


def _cfg(duration: float = 2.0, **overrides):
    return get_task(TASK).config(
        **{"action.mode": "reference", "sim.duration": duration, **overrides}
    )


@pytest.mark.parametrize(
    "method,batch,size,fast",
    [
        ("walk", 3, 4, "auto"),
        ("walk", 4, 4, "auto"),
        ("walk", 2, 3, False),
        ("state_io", 3, 2, "auto"),
    ],
)
def test_replica_steps_bit_for_bit(method, batch, size, fast):
    cfg = _cfg()
    f = cfg.num_followers
    seeds = np.arange(5, 5 + batch)
    sim = FormationSim(cfg, batch, "ppc", fast=fast)
    twin = FormationSim(cfg, batch, "ppc", fast=fast)
    sim.reset(seeds)
    twin.reset(seeds)
    rng = np.random.default_rng(1)
    for _ in range(6):
        a = rng.uniform(-1, 1, (batch, f, 2))
        sim.step(a)
        twin.step(a)
    rep = Replicator(sim, size, method=method)
    snap = rep.copy(1)
    rep.restore(snap)  # a snapshot can be restored again
    for _ in range(20):
        a = rng.uniform(-1, 1, (batch, f, 2))
        out, ref = sim.step(a), twin.step(a)  # the source is not disturbed by copying
        rout = rep.sim.step(np.repeat(a[1:2], size, axis=0))
        for name in FIELDS:
            x = getattr(out, name)
            assert np.array_equal(x, getattr(ref, name)), name
            for m in range(size):
                assert np.array_equal(x[1], getattr(rout, name)[m]), name


def test_replica_mixes_sources():
    cfg = _cfg()
    sim = FormationSim(cfg, 2, "ppc")
    sim.reset(np.array([0, 9]))
    rep = Replicator(sim, 3)
    rep.copy([1, 0, 1])
    a = np.zeros((2, cfg.num_followers, 2))
    out = sim.step(a)
    rout = rep.sim.step(np.zeros((3, cfg.num_followers, 2)))
    assert np.array_equal(rout.distance_error, out.distance_error[[1, 0, 1]])
    with pytest.raises(ValueError, match="source indices"):
        rep.snapshot([0, 2, 1])
    sim.controller.unknown = np.zeros(2)  # an array the probes never had: refused
    with pytest.raises(ValueError, match="unknown"):
        rep.snapshot(0)


def _actions(seeds, settings, steps=20):
    sim = FormationSim(_cfg(1.0), len(seeds), "ppc")
    sim.reset(np.asarray(seeds))
    planner = RecedingHorizonPlanner(sim, seeds, settings)
    acts = []
    for _ in range(steps):
        a = planner.act()
        acts.append(a)
        sim.step(a)
    return np.stack(acts), planner


def test_planner_reproducible_and_batch_independent():
    settings = PlannerSettings(**SMALL)
    a1, p1 = _actions([3, 4], settings)
    a2, _ = _actions([3, 4], settings)
    assert np.array_equal(a1, a2)
    assert np.abs(a1).max() > 0.0  # it does plan offsets
    alone, _ = _actions([4], settings)
    assert np.array_equal(alone[:, 0], a1[:, 1])  # episode 4's plan ignores its batch
    other, _ = _actions([3, 4], PlannerSettings(**SMALL, planner_seed=1))
    assert not np.array_equal(other, a1)
    assert all(e["mismatch"] == 0.0 for e in p1.log)  # re-scored best: same cost


def test_best_plan_never_above_zero_plan():
    sim = FormationSim(_cfg(1.0), 2, "ppc")
    sim.reset(np.array([0, 1]))
    settings = PlannerSettings(**SMALL)
    planner = RecedingHorizonPlanner(sim, [0, 1], settings)
    for _ in range(3):
        planner.replan()
        log = planner.log[-1]
        assert np.all(log["best"] <= log["zero"])
        # independently re-scored: the zero plan (slot 0) and the chosen one (the rest)
        snap = planner.replica.snapshot(planner.owner)
        seqs = np.repeat(planner.plan[:, None], settings.candidates, axis=1)
        seqs[:, 0] = 0.0
        costs = planner.rollout(snap, seqs)
        assert np.array_equal(costs[:, 0], log["zero"])
        assert np.array_equal(costs[:, 1], log["best"])
        for _ in range(settings.replan_every):
            sim.step(planner.act())


def test_a_seed_policy_starts_the_search_and_is_never_beaten_by_the_score(tmp_path):
    rung = {
        "kind": "constant-offset",
        "action_mode": "reference",
        "controller": "ppc",
        "distance": 0.0,
        "spread": 1.0,
        "outward": 0.0,
        "stagger": 0.0,
        "scenario_overrides": {"action.reference_distance_rate": 0.1},
    }
    path = tmp_path / "rung.json"
    path.write_text(json.dumps(rung))
    cfg = _cfg(1.0, **{"action.reference_distance_rate": 0.1})
    sim = FormationSim(cfg, 2, "ppc")
    sim.reset(np.array([0, 1]))
    settings = PlannerSettings(**{**SMALL, "candidates": 7}, seed_policy=str(path))
    planner = RecedingHorizonPlanner(sim, [0, 1], settings)
    side = np.sign(np.asarray(cfg.formation.bearing))
    assert np.array_equal(planner.shifted()[0, 0, :, 0], side)  # the spread's distance offset
    for _ in range(2):
        planner.replan()
        log = planner.log[-1]
        assert np.all(np.isfinite(log["seed"]))
        assert np.all(log["best"] <= np.minimum(log["zero"], log["seed"]))
        for _ in range(settings.replan_every):
            sim.step(planner.act())
    res = evaluate_planner(
        TASK,
        1,
        3,
        overrides={"sim.duration": 0.5},
        batch_size=1,
        seed_policy=str(path),
        **{**SMALL, "candidates": 4},
    )
    assert res["policy_scenario_overrides"] == rung["scenario_overrides"]
    with pytest.raises(ValueError, match="candidates"):
        PlannerSettings(**{**SMALL, "candidates": 3}, seed_policy=str(path))
    with pytest.raises(ValueError, match="controller"):
        evaluate_planner(TASK, 1, 3, seed_policy=str(path), controller="classical")


def test_zero_only_planner_is_the_ppc():
    overrides = {"sim.duration": 1.5}
    res = evaluate_planner(
        TASK,
        2,
        7,
        overrides=overrides,
        batch_size=2,
        init_std=0.0,
        min_std=0.0,
        **{**SMALL, "candidates": 3},
    )
    cfg = get_task(TASK).config(**overrides)
    ref = evaluate(
        PolicySpec(label="ppc", action_mode="reference", controller="ppc"),
        cfg.replace(**{"action.mode": "reference"}),
        2,
        7,
    )
    assert res["per_episode"] == ref["per_episode"]
    assert res["per_episode"] == evaluate("ppc", cfg, 2, 7)["per_episode"]  # residual mode
    assert res["policy"] == "privileged-planner" and res["privileged"] is True
    assert res["success_rate"] == ref["success_rate"]
    assert all(d["improved_replans"] == 0 for d in res["planner_diagnostics"])


def test_settings_are_checked():
    with pytest.raises(ValueError, match="elites"):
        PlannerSettings(candidates=4, elites=5)
    with pytest.raises(ValueError, match="replan_every"):
        PlannerSettings(horizon=5, replan_every=6)
    with pytest.raises(ValueError, match="shape"):
        PlannerSettings(shape="cubic")
    with pytest.raises(ValueError, match="reference"):
        sim = FormationSim(_cfg(1.0, **{"action.mode": "residual"}), 1, "ppc")
        sim.reset(0)
        RecedingHorizonPlanner(sim, [0], PlannerSettings())
