"""The task suite, the calibrated constant-offset baseline, and reference-mode models in
the SB3 and evaluation paths."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import training
from formation_env import get_preset
from formation_env.observation import DESIRED_BEARING_FEATURE
from formation_env.tasks import TASKS, TRAIN_SEED, get_task, list_tasks
from training import cli
from training.evaluation.evaluate import MEAN_METRICS, evaluate
from training.evaluation.offset_policy import calibrate, offset_actions, score

SHORT = {"sim.duration": 2.0}


def test_every_task_builds_its_scenario_and_is_judged_on_full_episodes():
    assert {
        "default",
        "faults-heavy",
        "obstacles-simultaneous",
        "obstacle-behind",
        "chain-4",
        "large",
    } <= set(TASKS)
    for task in TASKS.values():
        cfg = task.config()
        assert cfg.name == task.preset
        assert cfg.termination.on_collision is False
        assert task.seed + task.episodes <= TRAIN_SEED
        assert task.headline and all(isinstance(m, str) for m in task.headline)
    assert get_task("chain-4").config().formation.parents == (0, 1, 2, 3)
    assert list(list_tasks()) == list(TASKS)
    with pytest.raises(ValueError, match="task must be one of"):
        get_task("nope")


def test_eval_task_uses_the_task_scenario_seeds_and_prints_its_headline(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = cli.main(
        [
            "eval",
            "--policy",
            "ppc",
            "--task",
            "obstacle-behind",
            "--episodes",
            "2",
            "--set",
            "sim.duration=2",
            "--json",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "task obstacle-behind, headline metrics:" in text
    assert "robot_collision_episodes" in text
    doc = json.loads(out.read_text())
    assert doc["task"] == "obstacle-behind"
    r = doc["results"][0]
    assert r["task"] == "obstacle-behind" and r["seed"] == 0 and r["episodes"] == 2
    assert doc["config"]["termination"]["on_collision"] is False
    same = evaluate("ppc", get_task("obstacle-behind").config(), 2, 0, overrides=SHORT)
    assert same["distance_error_rms"] == r["distance_error_rms"]


def test_eval_task_and_scenario_together_is_an_error(capsys):
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "ppc",
                "--task",
                "default",
                "--scenario",
                "default",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "--task and --scenario" in capsys.readouterr().err
    assert cli.main(["eval", "--policy", "ppc", "--no-progress"]) == 2
    assert "--task" in capsys.readouterr().err


def test_tasks_command_lists_every_task(capsys):
    assert cli.main(["tasks"]) == 0
    text = capsys.readouterr().out
    for name in TASKS:
        assert name in text


# ------------------------------------------------------------------ constant offset
def test_offset_policy_widens_slots_and_spreads_followers_by_their_side():
    obs = np.zeros((1, 3, 40), np.float32)
    obs[0, :, DESIRED_BEARING_FEATURE] = [0.5, -0.5, 0.0]
    a = offset_actions(-0.1, 0.3)(obs)
    np.testing.assert_array_equal(a[0, :, 0], -0.1)
    np.testing.assert_array_equal(a[0, :, 1], [0.3, -0.3, 0.0])
    a = offset_actions(-0.1, 0.0, spread=0.5)(obs)
    np.testing.assert_allclose(a[0, :, 0], [0.4, -0.6, -0.1])


def test_calibration_picks_the_best_point_on_training_seeds_and_the_file_evaluates(tmp_path):
    doc = calibrate(
        "default",
        episodes=2,
        distance_grid=(-0.04, 0.0, 0.04),
        outward_grid=(0.0, 0.1),
        spread_grid=(0.0, 0.5),
        overrides={**SHORT, "action.reference_distance_rate": 0.1},
    )
    assert doc["scenario_overrides"] == {"action.reference_distance_rate": 0.1}
    pts = doc["calibration"]["points"]
    assert doc["calibration"]["seeds"] == [TRAIN_SEED, TRAIN_SEED + 1]
    chosen = [
        p
        for p in pts
        if p["distance"] == doc["distance"]
        and p["outward"] == doc["outward"]
        and p["spread"] == doc["spread"]
    ]
    assert chosen and all(
        tuple(chosen[0]["score"]) <= tuple(p["score"])
        for p in pts
        if p["outward"] == doc["outward"]
    )
    path = tmp_path / "offset.json"
    path.write_text(json.dumps(doc))
    r = evaluate(str(path), "default", 2, 0, overrides=SHORT)
    assert r["action_mode"] == "reference" and r["controller"] == "ppc"
    zero = dict(doc, distance=0.0, outward=0.0, spread=0.0)
    path.write_text(json.dumps(zero))
    r0 = evaluate(str(path), "default", 2, 0, overrides=SHORT)
    ppc = evaluate("ppc", "default", 2, 0, overrides=SHORT)
    for k in MEAN_METRICS:  # the zero offset is the PPC exactly
        assert r0[k] == ppc[k]


def test_score_orders_safety_before_accuracy():
    safe = {
        "collision_episodes": 0,
        "connectivity_rate": 1.0,
        "funnel_violation_rate": 0.0,
        "distance_error_rms": 0.5,
    }
    crash = dict(safe, collision_episodes=1, distance_error_rms=0.01)
    assert score(safe) < score(crash)


def test_bad_policy_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps(
            {
                "kind": "constant-offset",
                "action_mode": "reference",
                "controller": "ppc",
                "distance": 3.0,
                "outward": 0.0,
            }
        )
    )
    with pytest.raises(ValueError, match="distance must be a number in"):
        evaluate(str(bad), "default", 1, 0, overrides=SHORT)
    with pytest.raises(ValueError, match="not a constant-offset"):
        evaluate(str(tmp_path / "missing.json"), "default", 1, 0, overrides=SHORT)


# ------------------------------------------------------------ reference-mode models
def _save_zero_model(env, path, sidecar):
    """A tiny SB3 PPO on ``env`` whose deterministic action is exactly 0, saved at ``path``
    with the sidecar ``sidecar`` beside it."""
    sb3 = pytest.importorskip("stable_baselines3")
    from training.learning.ppo import zero_action_mean

    model = sb3.PPO(
        "MlpPolicy",
        env,
        n_steps=8,
        batch_size=8,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": [8]},
    )
    zero_action_mean(model)
    model.save(path)
    path.with_suffix(".json").write_text(json.dumps(sidecar))


def test_saved_reference_model_with_zero_output_equals_the_ppc(tmp_path):
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    overrides = {
        "action.mode": "reference",
        "observation.controller_state": True,
        "action.reference_distance": 0.2,
    }
    env = FormationSB3VecEnv("default", num_envs=1, controller="ppc", **SHORT, **overrides)
    assert (
        env.observation_space.shape[0]
        == get_preset("default").sensing.max_obstacles * 5 + 15 + 2 + 14
    )
    path = tmp_path / "ref.zip"
    _save_zero_model(
        env,
        path,
        {
            "action_mode": "reference",
            "controller": "ppc",
            "scenario": "default",
            "scenario_overrides": {k: v for k, v in overrides.items() if k != "action.mode"},
        },
    )
    learned = evaluate(str(path), "faults-heavy", 2, 0, overrides=SHORT)
    ppc = evaluate("ppc", "faults-heavy", 2, 0, overrides=SHORT)
    assert learned["action_mode"] == "reference"
    assert learned["policy_scenario_overrides"]["observation.controller_state"] is True
    for k in (*MEAN_METRICS, "connectivity_rate", "max_abs_z"):
        assert learned[k] == ppc[k], k


def test_a_zero_model_started_at_the_calibrated_offset_is_that_baseline(tmp_path):
    """Warm start: an increment-command model whose output is 0, with the shipped
    obstacle-behind offset as its ``action.reference_start``, evaluates exactly as the
    offset's policy file."""
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv
    from training.evaluation.offset_policy import read_policy_file, start_pairs

    offset_file = (
        Path(training.__file__).resolve().parent / "models" / "offset_obstacle_behind.json"
    )
    data = read_policy_file(offset_file)
    cfg = get_task("obstacle-behind").config()
    overrides = {
        **data["scenario_overrides"],
        "action.reference_command": "increment",
        "action.reference_start": start_pairs(data, cfg),
    }
    env = FormationSB3VecEnv(
        cfg, num_envs=1, controller="ppc", **SHORT, **{"action.mode": "reference", **overrides}
    )
    path = tmp_path / "warm.zip"
    _save_zero_model(
        env,
        path,
        {
            "action_mode": "reference",
            "controller": "ppc",
            "scenario": "obstacle-behind",
            "scenario_overrides": overrides,
        },
    )
    warm = evaluate(str(path), cfg, 2, 0, overrides=SHORT)
    offset = evaluate(str(offset_file), cfg, 2, 0, overrides=SHORT)
    for k in (*MEAN_METRICS, "connectivity_rate", "max_abs_z"):
        assert warm[k] == offset[k], k
    assert warm["distance_error_rms"] > 0.05  # the start offset is in effect


def test_validation_test_and_training_seeds_are_apart():
    from formation_env.tasks import TASKS, TEST_SEED, TRAIN_SEED

    for task in TASKS.values():
        first, n = task.seeds("validation")
        test_first, test_n = task.seeds("test")
        assert first + n <= TEST_SEED and test_first == TEST_SEED
        assert test_first + test_n <= TRAIN_SEED
    with pytest.raises(ValueError, match="split"):
        TASKS["default"].seeds("train")
