"""The baseline ladder: the integral loop on the reference (pi-loop policy files), the
joint constant-offset search, their calibration command and the suite's ladder."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_env import get_preset
from formation_env.core import FormationSim
from formation_env.observation import DESIRED_BEARING_FEATURE
from formation_env.tasks import TRAIN_SEED
from training import cli
from training.evaluation.evaluate import MEAN_METRICS, evaluate, make_policy
from training.evaluation.offset_policy import offset_actions, score
from training.evaluation.pi_policy import distance_rate, pi_actions, read_policy_file
from training.studies.calibration import calibrate_offset, calibrate_pi, objective
from training.studies.search import Parameter, grid_size, grid_then_compass

SHORT = {"sim.duration": 2.0}
N_OBS = 40


def _obs(e_d=(0.0,), e_psi=(0.0,), side=None, connected=1.0) -> np.ndarray:
    """Observations (1, F, N_OBS) with the given errors, at rest, connected."""
    e_d, e_psi = np.asarray(e_d, float), np.asarray(e_psi, float)
    obs = np.zeros((1, e_d.size, N_OBS), np.float32)
    obs[0, :, 0] = e_d
    obs[0, :, 1], obs[0, :, 2] = np.sin(e_psi), np.cos(e_psi)
    obs[0, :, 4] = 1.0  # cos(heading difference) = 1
    obs[0, :, 9] = connected
    obs[0, :, DESIRED_BEARING_FEATURE] = 0.5 if side is None else side
    return obs


# ------------------------------------------------------------------------ pi-loop policy
def test_a_follower_too_far_gets_a_negative_distance_increment():
    act = pi_actions(k_distance=10.0, k_bearing=2.0)
    a = act(_obs(e_d=[0.02, -0.03, 0.0], e_psi=[0.0, 0.0, 0.1]))
    assert a[0, 0, 0] < 0 and math.isclose(a[0, 0, 0], -0.2, rel_tol=1e-6)  # too far: closer
    assert a[0, 1, 0] > 0 and math.isclose(a[0, 1, 0], 0.3, rel_tol=1e-6)  # too close: back
    assert a[0, 2, 0] == 0.0 and a[0, 2, 1] < 0  # bearing too large: the bearing comes down
    assert math.isclose(a[0, 2, 1], -0.2, rel_tol=1e-5)


def test_the_side_of_the_slot_mirrors_only_the_bearing_and_keeps_the_distance_law():
    act = pi_actions(k_distance=10.0, k_bearing=2.0)
    left = act(_obs(e_d=[0.02], e_psi=[0.1], side=0.5))
    right = act(_obs(e_d=[0.02], e_psi=[-0.1], side=-0.5))  # the mirrored follower
    np.testing.assert_allclose(left[..., 0], right[..., 0])
    np.testing.assert_allclose(left[..., 1], -right[..., 1])


def test_pi_actions_are_clipped_to_the_band_of_increments():
    act = pi_actions(k_distance=1000.0, k_bearing=100.0, k_rate=50.0)
    a = act(_obs(e_d=[0.5, -0.5], e_psi=[1.0, -1.0]))
    np.testing.assert_array_equal(a[0], [[-1.0, -1.0], [1.0, 1.0]])
    rng = np.random.default_rng(0)
    obs = rng.normal(0.0, 3.0, (4, 3, N_OBS)).astype(np.float32)
    obs[..., 9] = 1.0
    out = act(obs)
    assert out.shape == (4, 3, 2) and np.all(np.abs(out) <= 1.0)


def test_pi_actions_read_only_the_observation_and_hold_no_state():
    act = pi_actions(k_distance=30.0, k_bearing=1.0, k_rate=10.0)
    rng = np.random.default_rng(1)
    obs1 = rng.normal(0.0, 0.3, (2, 3, N_OBS)).astype(np.float32)
    obs2 = rng.normal(0.0, 0.3, (2, 3, N_OBS)).astype(np.float32)
    obs1[..., 9] = obs2[..., 9] = 1.0
    keep = obs1.copy()
    first = act(obs1)
    act(obs2)
    np.testing.assert_array_equal(act(obs1), first)  # same observation, same action
    np.testing.assert_array_equal(obs1, keep)  # the observation is not written
    other = obs1.copy()  # features the law does not use: distances / D, obstacles, offsets
    other[..., 10:12] += 0.3
    other[..., 13:] = rng.normal(0.0, 1.0, other[..., 13:].shape)
    np.testing.assert_array_equal(act(other), first)
    lost = obs1.copy()
    lost[0, 1, 9] = 0.0  # a follower that lost its leader holds its offset
    a = act(lost)
    np.testing.assert_array_equal(a[0, 1], 0.0)
    np.testing.assert_array_equal(np.delete(a, 1, axis=1)[0], np.delete(first, 1, axis=1)[0])


def test_distance_rate_from_the_observation_is_the_rate_of_the_distance_error():
    cfg = get_preset(
        "default",
        **{
            "sim.duration": 3.0,
            "sensing.distance_noise": 0.0,
            "sensing.bearing_noise": 0.0,
            "sensing.velocity_noise": 0.0,
        },
    )
    sim = FormationSim(cfg, 2, "ppc")
    obs = [sim.reset([3, 4])]
    for _ in range(40):
        obs.append(sim.step(np.zeros((2, 3, 2))).observation)
    dt = cfg.sim.env_dt
    a = cfg.model.robot.axle_offset
    e_d = np.array([o[..., 0] for o in obs], dtype=float)
    finite = (e_d[2:] - e_d[:-2]) / (2 * dt)
    est = np.array([distance_rate(o, a) for o in obs[1:-1]])
    assert np.abs(finite).max() > 0.2  # the followers move (up to ~0.28 m/s)
    np.testing.assert_allclose(est[2:], finite[2:], atol=0.01)  # after the start, it follows
    wrong = np.array([distance_rate(o, -a) for o in obs[1:-1]])
    assert np.abs(wrong - finite).max() > 0.1  # (the axle term matters here)


def test_a_pi_loop_file_round_trips_through_make_policy_and_evaluate(tmp_path):
    params = (
        Parameter("k_distance", (0.0, 30.0), 3.0, 0.0, 1e4, log=True),
        Parameter("k_rate", (0.0, 10.0), 3.0, 0.0, 1e4, log=True),
    )
    doc = calibrate_pi(
        "faults-heavy",
        episodes=2,
        budget=5,
        params=params,
        overrides={**SHORT, "action.reference_distance": 0.2},
    )
    assert doc["kind"] == "pi-loop" and doc["k_bearing"] == 0.0
    assert doc["scenario_overrides"] == {
        "action.reference_distance": 0.2,
        "action.reference_command": "increment",
    }
    cal = doc["calibration"]
    assert cal["budget"] == 5 and cal["candidates"] == len(cal["points"]) <= 5
    assert cal["grid_candidates"] == 4 and cal["seeds"] == [TRAIN_SEED, TRAIN_SEED + 1]
    assert cal["episodes_simulated"] == 2 * cal["candidates"]
    best = min(cal["points"], key=lambda p: tuple(p["score"]))
    assert (best["k_distance"], best["k_rate"]) == (doc["k_distance"], doc["k_rate"])
    path = tmp_path / "pi.json"
    path.write_text(json.dumps(doc))
    spec = make_policy(str(path))
    assert spec.action_mode == "reference" and spec.controller == "ppc"
    assert spec.scenario_overrides["action.reference_command"] == "increment"
    obs = _obs(e_d=[0.01, -0.02, 0.0], e_psi=[0.0, 0.05, -0.05])
    np.testing.assert_array_equal(
        spec.act(obs),
        pi_actions(doc["k_distance"], doc["k_bearing"], doc["k_rate"], doc["axle_offset"])(obs),
    )
    r = evaluate(str(path), "faults-heavy", 2, 0, overrides=SHORT)
    assert r["action_mode"] == "reference"
    assert r["policy_scenario_overrides"]["action.reference_command"] == "increment"
    zero = dict(doc, k_distance=0.0, k_bearing=0.0, k_rate=0.0)
    path.write_text(json.dumps(zero))
    r0 = evaluate(str(path), "faults-heavy", 2, 0, overrides=SHORT)
    ppc = evaluate("ppc", "faults-heavy", 2, 0, overrides=SHORT)
    for k in MEAN_METRICS:  # zero gains hold the zero offset: the PPC exactly
        assert r0[k] == ppc[k], k


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"k_distance": -1.0}, "k_distance must be a finite number >= 0"),
        ({"k_rate": "fast"}, "k_rate must be a finite number >= 0"),
        ({"axle_offset": 0.0}, "axle_offset must be a number > 0"),
        ({"scenario_overrides": {}}, "action.reference_command to 'increment'"),
        ({"scenario_overrides": {"sim.duration": 3}}, "mapping of action.* fields"),
        ({"action_mode": "residual"}, "action_mode must be 'reference'"),
    ],
)
def test_bad_pi_loop_files_name_the_field(tmp_path, change, needle):
    good = {
        "kind": "pi-loop",
        "action_mode": "reference",
        "controller": "ppc",
        "k_distance": 10.0,
        "k_bearing": 0.0,
        "k_rate": 0.0,
        "scenario_overrides": {"action.reference_command": "increment"},
    }
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({**good, **change}))
    with pytest.raises(ValueError, match=needle.replace("*", r"\*").replace("(", r"\(")):
        read_policy_file(path)
    path.write_text(json.dumps(good))
    assert read_policy_file(path)["axle_offset"] == 0.3


# ------------------------------------------------------------------------- joint search
def test_the_joint_search_finds_a_planted_optimum_in_a_safe_corner():
    """Like obstacles-simultaneous: only one corner is safe (spread +1 with no widening;
    a search that fixes spread at 0 while it picks outward never sees it), and inside it
    the accuracy term is smallest at a distance and stagger between grid points."""
    calls = []

    def toy(c):
        calls.append(dict(c))
        unsafe = float(not (c["spread"] > 0.9 and abs(c["outward"]) < 0.05))
        return (
            unsafe,
            (c["distance"] - 0.0137) ** 2 + (c["stagger"] - 0.2) ** 2 + 0.1 * c["outward"] ** 2,
        )

    params = (
        Parameter("distance", (-0.06, 0.0, 0.06), 0.03),
        Parameter("spread", (-1.0, 0.0, 1.0), 0.25),
        Parameter("outward", (0.0, 0.2, 0.6), 0.1),
        Parameter("stagger", (-0.5, 0.0, 0.5), 0.25),
    )
    found = grid_then_compass(toy, params, budget=grid_size(params) + 40, halvings=6)
    assert found.score[0] == 0.0 and found.best["spread"] == 1.0
    assert found.best["outward"] == 0.0
    assert abs(found.best["distance"] - 0.0137) < 0.002
    assert abs(found.best["stagger"] - 0.2) < 0.02
    assert found.evaluated == len(calls) <= grid_size(params) + 40
    assert [p["phase"] for p in found.points[:81]] == ["grid"] * 81
    assert len({tuple(c.values()) for c in calls}) == len(calls)  # no candidate twice


def test_log_parameters_refine_by_factors_and_a_zero_gain_stays_zero():
    def toy(c):
        return (math.log(c["k"] / 137.0) ** 2 if c["k"] > 0 else 10.0, c["off"])

    params = (
        Parameter("k", (0.0, 10.0, 100.0, 1000.0), 3.0, 0.0, 1e4, log=True),
        Parameter("off", (0.0, 1.0), 3.0, 0.0, 1e4, log=True),
    )
    found = grid_then_compass(toy, params, budget=40)
    assert abs(found.best["k"] / 137.0 - 1.0) < 0.05
    assert found.best["off"] == 0.0
    assert {p["candidate"]["off"] for p in found.points} == {0.0, 1.0}  # 0 is never left
    assert found.evaluated <= 40


def test_a_budget_below_the_coarse_grid_is_an_error():
    params = (Parameter("a", (0.0, 1.0), 0.5), Parameter("b", (0.0, 0.5, 1.0), 0.5))
    with pytest.raises(ValueError, match="budget must be an integer >= 6"):
        grid_then_compass(lambda c: (0.0,), params, budget=5)
    with pytest.raises(ValueError, match="grid values must lie in"):
        Parameter("c", (2.0,), 0.5)


def test_stagger_moves_only_the_slots_straight_behind_their_leader():
    obs = np.zeros((1, 3, N_OBS), np.float32)
    obs[0, :, DESIRED_BEARING_FEATURE] = [0.5, -0.5, 0.0]
    a = offset_actions(-0.1, 0.2, spread=0.5, stagger=0.3)(obs)
    np.testing.assert_allclose(a[0, :, 0], [0.4, -0.6, 0.2])
    np.testing.assert_allclose(a[0, :, 1], [0.2, -0.2, 0.0])


def test_the_joint_offset_calibration_records_its_budget_and_the_file_evaluates(tmp_path):
    params = (Parameter("distance", (-0.04, 0.0), 0.02), Parameter("spread", (0.0, 0.5), 0.25))
    doc = calibrate_offset(
        "default",
        episodes=2,
        budget=6,
        params=params,
        overrides={**SHORT, "action.reference_distance_rate": 0.1},
    )
    assert doc["kind"] == "constant-offset" and doc["outward"] == doc["stagger"] == 0.0
    assert doc["scenario_overrides"] == {"action.reference_distance_rate": 0.1}
    cal = doc["calibration"]
    assert cal["search"] == "joint" and cal["budget"] == 6 and cal["candidates"] <= 6
    assert cal["grid"] == {"distance": [-0.04, 0.0], "spread": [0.0, 0.5]}
    assert cal["wall_time_s"] >= 0 and cal["objective"] == "auto"
    best = min(cal["points"], key=lambda p: tuple(p["score"]))
    assert (best["distance"], best["spread"]) == (doc["distance"], doc["spread"])
    path = tmp_path / "offset.json"
    path.write_text(json.dumps(doc))
    r = evaluate(str(path), "default", 2, 0, overrides=SHORT)
    assert r["action_mode"] == "reference"


def test_the_objective_puts_success_first_when_the_rows_have_it():
    safe = {
        "collision_episodes": 0,
        "connectivity_rate": 1.0,
        "funnel_violation_rate": 0.0,
        "distance_error_rms": 0.5,
        "torque_variation": 5.0,
    }
    assert objective(safe) == score(safe)  # no success metric: the score
    rows = [{"success": True, "slot_error_rms": 0.1}, {"success": False, "slot_error_rms": 0.3}]
    half = dict(safe, per_episode=rows)
    assert objective(half) == (-0.5, 0.0, -1.0, 0.0, pytest.approx(0.2), 0.5)
    better = dict(safe, distance_error_rms=0.9, per_episode=[dict(r, success=True) for r in rows])
    assert objective(better) < objective(half)  # more successes win over distance error
    none = [dict(r, success=False) for r in rows]  # no success: safety before slot error
    crash = dict(
        safe, collision_episodes=2, per_episode=[dict(r, slot_error_rms=0.01) for r in none]
    )
    assert objective(dict(safe, per_episode=none)) < objective(crash)
    assert objective(better, kind="score") == score(better)
    capped = objective(safe, torque_limit=4.0)
    assert capped == (0.0, -1.0, 0.0, 1.0, 0.5)  # 1 N m/s over: after safety, before accuracy


# ---------------------------------------------------------------------------- the CLI
@pytest.fixture
def no_calibration(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("the calibration ran although the input was bad")

    monkeypatch.setattr("training.studies.calibration.calibrate", boom)


@pytest.mark.parametrize(
    "extra,needles",
    [
        (["--kind", "pid"], ["--kind must be one of offset, pi-loop", "'pid'"]),
        (["--kind", "pi-loop", "--budget", "5"], ["--budget must be >= 80 for --kind pi-loop"]),
        (["--budget", "100"], ["--budget must be >= 360 for --kind offset"]),
        (["--budget", "lots"], ["--budget must be an integer >= 1", "'lots'"]),
        (["--budget", "0"], ["--budget must be an integer >= 1"]),
        (["--episodes", "0"], ["--episodes must be an integer >= 1"]),
        (["--search", "random"], ["--search must be one of joint, coordinate"]),
        (["--objective", "fast"], ["--objective must be one of auto, score"]),
        (["--max-torque-ratio", "-1"], ["--max-torque-ratio must be a number > 0"]),
        (["--search", "coordinate", "--budget", "400"], ["--budget", "coordinate"]),
        (["--task", "nope"], ["task must be one of"]),
    ],
)
def test_calibrate_user_errors_are_one_line_before_any_work(
    extra, needles, capsys, tmp_path, no_calibration
):
    base = ["calibrate", "--task", "faults-heavy", "--out", str(tmp_path / "p.json")]
    assert cli.main([*base, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("formation calibrate: error: "), err
    for n in needles:
        assert n in err, (n, err)
    assert not (tmp_path / "p.json").exists()


def test_calibrate_needs_a_task_and_a_json_out(capsys, tmp_path, no_calibration):
    assert cli.main(["calibrate", "--out", str(tmp_path / "p.json")]) == 2
    assert "--task NAME is required" in capsys.readouterr().err
    assert cli.main(["calibrate", "--task", "default", "--out", str(tmp_path / "p.txt")]) == 2
    assert "--out FILE.json" in capsys.readouterr().err


def test_calibrate_passes_kind_budget_and_objective(monkeypatch, tmp_path, capsys):
    seen = {}

    def fake(task, kind, search, **kwargs):
        seen.update(task=task, kind=kind, search=search, **kwargs)
        return {
            "kind": "pi-loop",
            "k_distance": 1.0,
            "k_bearing": 0.0,
            "k_rate": 2.0,
            "calibration": {"points": [{}], "episodes": 3, "wall_time_s": 0.1},
        }

    monkeypatch.setattr("training.studies.calibration.calibrate", fake)
    out = tmp_path / "pi.json"
    assert (
        cli.main(
            [
                "calibrate",
                "--task",
                "faults-heavy",
                "--kind",
                "pi-loop",
                "--budget",
                "90",
                "--episodes",
                "3",
                "--objective",
                "score",
                "--set",
                "action.reference_distance=0.2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert seen == {
        "task": "faults-heavy",
        "kind": "pi-loop",
        "search": "joint",
        "controller": "ppc",
        "episodes": 3,
        "budget": 90,
        "objective": "score",
        "max_torque_ratio": None,
        "overrides": {"action.reference_distance": 0.2},
    }
    assert json.loads(out.read_text())["k_rate"] == 2.0
    assert "k_distance +1, k_bearing +0, k_rate +2" in capsys.readouterr().out
    seen.clear()  # the old invocation: the constant offset, joint search, default budget
    assert cli.main(["calibrate", "--task", "default", "--out", str(out)]) == 0
    assert seen["kind"] == "offset" and seen["budget"] is None and seen["search"] == "joint"


# -------------------------------------------------------------------------- the suite
def test_the_suite_ladder_lists_the_ppc_variants_and_both_calibrated_rungs(tmp_path):
    from baselines import CONTROLLERS
    from training.suite.cli import evaluate_suite, reference_interface
    from training.suite.ladder import load_ladder, policy_path

    ladder = load_ladder()
    assert ladder["controllers"][0] == "ppc"
    assert set(ladder["controllers"]) == {c for c in CONTROLLERS if c.startswith("ppc")}
    assert {"ppc-deep", "ppc-smooth-start", "ppc-safe", "ppc-own"} <= set(ladder["controllers"])
    assert list(ladder["calibrated"]) == ["offset", "pi-loop"]
    assert reference_interface("faults-heavy") == {
        "action.reference_distance": 0.2,
        "action.reference_bearing": 0.1,
    }
    cfg = tmp_path / "ladder.yaml"
    cfg.write_text(
        "tasks: [default]\ncontrollers: [ppc, ppc-deep]\n"
        "calibrated: {offset: {budget: 400}, pi-loop: {budget: 90}}\n"
    )
    models = tmp_path / "models"
    models.mkdir()
    policy_path(models, "offset", "default").write_text(
        json.dumps(
            {
                "kind": "constant-offset",
                "action_mode": "reference",
                "controller": "ppc",
                "distance": -0.02,
                "spread": 0.0,
                "outward": 0.0,
                "scenario_overrides": {},
            }
        )
    )
    policy_path(models, "pi-loop", "default").write_text(
        json.dumps(
            {
                "kind": "pi-loop",
                "action_mode": "reference",
                "controller": "ppc",
                "k_distance": 30.0,
                "k_bearing": 0.0,
                "k_rate": 0.0,
                "scenario_overrides": {"action.reference_command": "increment"},
            }
        )
    )
    doc = evaluate_suite(
        tmp_path / "runs",
        episodes=1,
        ladder=cfg,
        models=models,
        tasks=["default"],
        overrides={"sim.duration": 1.0},
    )
    results = doc["tasks"]["default"]["results"]
    assert list(results) == ["ppc", "ppc-deep", "ppc+offset", "ppc+pi-loop"]
    assert results["ppc+pi-loop"]["action_mode"] == "reference"
    assert results["ppc-deep"]["controller"] == "ppc-deep"
    bad = tmp_path / "bad.yaml"
    bad.write_text("tasks: [nope]\n")
    with pytest.raises(ValueError, match="tasks must be 'all' or a list"):
        load_ladder(bad)
    bad.write_text("controllers: [classical]\n")
    with pytest.raises(ValueError, match="must include ppc"):
        load_ladder(bad)
    assert (
        policy_path(models, "pi-loop", "obstacle-behind").name
        == "ladder_pi_loop_obstacle_behind.json"
    )


def test_the_ladder_runs_the_seeded_planner_as_its_ceiling_and_checks_its_entry(tmp_path):
    from training.suite.cli import evaluate_suite
    from training.suite.ladder import load_ladder, policy_path

    assert load_ladder()["planner"]["seed_rung"] == "offset"  # the shipped config's ceiling
    cfg = tmp_path / "ladder.yaml"
    cfg.write_text(
        "tasks: [default]\ncontrollers: [ppc]\ncalibrated: {offset: {budget: 400}}\n"
        "planner: {tasks: [default], seed_rung: offset, settings: {horizon: 10, "
        "candidates: 4, iterations: 1, replan_every: 5, knot_every: 5, elites: 2}}\n"
    )
    models = tmp_path / "models"
    models.mkdir()
    policy_path(models, "offset", "default").write_text(
        json.dumps(
            {
                "kind": "constant-offset",
                "action_mode": "reference",
                "controller": "ppc",
                "distance": -0.02,
                "spread": 0.0,
                "outward": 0.1,
                "scenario_overrides": {"action.reference_distance_rate": 0.1},
            }
        )
    )
    kw = dict(
        episodes=1, ladder=cfg, models=models, tasks=["default"], overrides={"sim.duration": 0.5}
    )
    results = evaluate_suite(tmp_path / "runs", **kw)["tasks"]["default"]["results"]
    assert list(results) == ["ppc", "ppc+offset", "privileged-planner"]
    top = results["privileged-planner"]
    assert top["privileged"] is True and top["planner"]["horizon"] == 10
    assert top["planner"]["seed_policy"] == str(policy_path(models, "offset", "default"))
    assert top["policy_scenario_overrides"] == {"action.reference_distance_rate": 0.1}
    assert (
        "privileged-planner"
        not in evaluate_suite(tmp_path / "runs", planner=False, **kw)["tasks"]["default"]["results"]
    )
    bad = tmp_path / "bad.yaml"
    for text, match in [
        ("planner: {tasks: [nope]}\n", "planner.tasks"),
        ("planner: {seed_rung: pi-loop}\n", "planner.seed_rung"),
        ("planner: {settings: {horizon: 0}}\n", "horizon"),
        ("planner: {settings: {seed_policy: x.json}}\n", "seed_rung"),
        ("planner: {when: now}\n", "planner must be a mapping"),
        ("planner: {tasks: [default], per_task: {large: {}}}\n", "planner.per_task must"),
        (
            "planner: {tasks: [default], per_task: {default: {seed_rung: pi-loop}}}\n",
            "planner.per_task.default.seed_rung",
        ),
        (
            "planner: {tasks: [default], per_task: {default: {settings: {horizon: 0}}}}\n",
            "planner.per_task.default.settings",
        ),
        ("planner: {tasks: [default], per_task: {default: {when: now}}}\n", "per_task.default"),
    ]:
        bad.write_text("calibrated: {offset: {budget: 400}}\n" + text)
        with pytest.raises(ValueError, match=match):
            load_ladder(bad)


def test_a_task_can_have_its_own_planner_entry_over_the_shared_one(tmp_path):
    from training.suite.ladder import load_ladder, planner_for

    cfg = tmp_path / "ladder.yaml"
    cfg.write_text(
        "calibrated: {offset: {budget: 400}}\n"
        "planner: {tasks: [default, large], seed_rung: offset, settings: {horizon: 50},\n"
        "  per_task: {large: {seed_rung: null, settings: {controller: ppc-deep}}}}\n"
    )
    rungs = load_ladder(cfg)
    assert planner_for(rungs, "default") == {"seed_rung": "offset", "settings": {"horizon": 50}}
    assert planner_for(rungs, "large") == {
        "seed_rung": None,
        "settings": {"horizon": 50, "controller": "ppc-deep"},
    }


def test_the_ceiling_is_kept_per_task_and_reused_only_with_the_same_settings(tmp_path, monkeypatch):
    import training.suite.planner as planner
    from training.suite.suite_ceiling import ceiling

    calls = []

    def fake(task, episodes, seed, overrides=None, **settings):
        calls.append(settings)
        return {"planner": planner.PlannerSettings(**settings).to_dict(), "success_rate": 1.0}

    monkeypatch.setattr(planner, "evaluate_planner", fake)
    rungs = {"planner": {"tasks": ["default"], "seed_rung": "offset", "settings": {}}}
    policies = {"ppc+offset": "rung.json"}
    first = ceiling(tmp_path, "default", 2, 500000, rungs, policies)
    assert (tmp_path / "ceiling" / "default-s500000-k2.json").is_file()
    assert ceiling(tmp_path, "default", 2, 500000, rungs, policies) == first
    assert calls == [{"seed_policy": "rung.json"}]  # the second call read the file
    rungs["planner"]["settings"] = {"horizon": 200}
    ceiling(tmp_path, "default", 2, 500000, rungs, policies)
    ceiling(tmp_path, "default", 2, 500000, rungs, policies, {"sim.duration": 1.0})
    assert len(calls) == 3  # new settings run again; overrides always run
    kept = json.loads((tmp_path / "ceiling" / "default-s500000-k2.json").read_text())
    assert kept["planner"]["horizon"] == 200  # overridden runs are not kept


def test_suite_ceiling_refuses_a_task_the_ladder_does_not_plan(capsys):
    from training.suite.cli import main

    with pytest.raises(SystemExit):
        main(["ceiling", "--tasks", "default", "--allow-dirty"])
    assert "'default' is not among the ladder's planner.tasks" in capsys.readouterr().err


def test_the_kept_ceiling_follows_the_seed_rung_by_its_contents_not_its_path(tmp_path, monkeypatch):
    import training.suite.planner as planner
    from training.suite.suite_ceiling import ceiling

    calls = []

    def fake(task, episodes, seed, overrides=None, **settings):
        calls.append(settings["seed_policy"])
        return {"planner": planner.PlannerSettings(**settings).to_dict()}

    monkeypatch.setattr(planner, "evaluate_planner", fake)
    rungs = {"planner": {"tasks": ["default"], "seed_rung": "offset", "settings": {}}}
    for name in ("a", "b", "c"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "rung.json").write_text('{"distance": 0.1}' if name != "c" else "{}")
    ceiling(tmp_path, "default", 2, 0, rungs, {"ppc+offset": str(tmp_path / "a" / "rung.json")})
    ceiling(tmp_path, "default", 2, 0, rungs, {"ppc+offset": str(tmp_path / "b" / "rung.json")})
    assert len(calls) == 1  # another checkout's copy of the same rung: kept
    ceiling(tmp_path, "default", 2, 0, rungs, {"ppc+offset": str(tmp_path / "c" / "rung.json")})
    assert len(calls) == 2  # a different rung: planned again
