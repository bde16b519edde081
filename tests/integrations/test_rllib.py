"""RLlib training path: multi-agent PPO with one policy shared by the followers
on RLlib's PettingZoo wrapper of our env; a tiny run gives a checkpoint that
``formation eval`` (and a sweep) loads beside SB3 models; --resume continues it.

Marked ``ray``; skipped when Ray (or torch) is not installed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import training
from training.evaluation.evaluate import evaluate, jsonable, make_policy
from training.learning import train as train_mod

PACKAGE = Path(training.__file__).resolve().parent  # the installed package (CI: the wheel)
TINY = PACKAGE / "configs" / "rllib_tiny.yaml"
SHORT = {"sim.duration": 2.0}

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    pytest.importorskip("torch")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def tiny_run(ray_local, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rllib")
    assert train_mod.main(["--backend", "rllib", "--config", str(TINY), "--out", str(out)]) == 0
    return out


def test_rllib_wrapper_speaks_for_every_follower(ray_local) -> None:
    from training.learning.rllib_backend import load_config, make_env

    env = make_env(load_config(TINY))
    obs, _ = env.reset(seed=3)
    assert sorted(obs) == ["follower_0", "follower_1", "follower_2"]
    act = {a: np.zeros(2, np.float32) for a in obs}
    obs, rew, term, trunc, _ = env.step(act)
    assert set(rew) == set(act) and term["__all__"] is False and trunc["__all__"] is False


def test_tiny_run_writes_a_checkpoint_sidecar_and_progress(tiny_run: Path) -> None:
    ckpt = tiny_run / "checkpoint"
    assert (ckpt / "rllib_checkpoint.json").is_file()
    side = json.loads((tiny_run / "checkpoint.json").read_text())
    assert side == {
        "action_mode": "residual",
        "controller": "ppc",
        "scenario": "default",
        "scenario_overrides": SHORT,
        "deterministic": True,
    }
    lines = [json.loads(x) for x in (tiny_run / "progress.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == [1, 2]
    assert lines[-1]["env_steps"] == 400 and lines[-1]["agent_steps"] == 3 * 400
    info = json.loads((tiny_run / "run_info.json").read_text())
    assert info["backend"] == "rllib" and info["ray"] and info["gymnasium"]


def test_formation_eval_loads_the_checkpoint_beside_other_policies(tiny_run: Path, capsys) -> None:
    from training.cli import main

    ckpt = str(tiny_run / "checkpoint")
    spec = make_policy(ckpt)
    assert spec.action_mode == "residual" and spec.controller == "ppc" and spec.act is not None
    obs = np.zeros((2, 3, 30), np.float32)
    a = spec.act(obs)
    assert a.shape == (2, 3, 2) and np.all(np.abs(a) <= 1.0)
    assert np.array_equal(a, spec.act(obs))  # deterministic
    one = evaluate(ckpt, "default", 2, 0, overrides=SHORT)
    assert json.dumps(jsonable(one)) == json.dumps(
        jsonable(evaluate(ckpt, "default", 2, 0, overrides=SHORT))
    )
    assert (
        main(
            [
                "eval",
                "--policy",
                ckpt,
                "--policy",
                "ppc",
                "--scenario",
                "default",
                "--episodes",
                "2",
                "--set",
                "sim.duration=2",
                "--no-progress",
            ]
        )
        == 0
    )
    assert "checkpoint" in capsys.readouterr().out


def test_checkpoint_in_a_sweep_equals_formation_eval(tiny_run: Path, tmp_path: Path) -> None:
    from training.sweeps.sweep import run_sweep, summary_document, sweep_config_from_dict

    ckpt = str(tiny_run / "checkpoint")
    cfg = sweep_config_from_dict(
        {
            "grid": {
                "policies": [ckpt],
                "scenarios": ["default"],
                "overrides": {"short": SHORT},
                "episodes": 4,
                "episodes_per_cell": 2,
            }
        }
    )
    outcome = run_sweep(cfg, tmp_path, verbose=False)
    doc = summary_document(cfg, outcome.records)
    assert json.dumps(doc["results"][0], sort_keys=True) == json.dumps(
        jsonable(evaluate(ckpt, "default", 4, 0, overrides=SHORT)), sort_keys=True
    )


def test_resume_trains_on_from_the_checkpoint(tiny_run: Path, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    assert (
        train_mod.main(["--backend", "rllib", "--resume", "--out", str(run), "--iterations", "3"])
        == 0
    )
    lines = [json.loads(x) for x in (run / "progress.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in lines] == [1, 2, 3]
    assert lines[-1]["env_steps"] == 600
    with pytest.raises(SystemExit):  # a fresh run must not overwrite an existing one
        train_mod.main(["--backend", "rllib", "--config", str(TINY), "--out", str(run)])


def test_unknown_rllib_keys_are_errors(ray_local) -> None:
    from training.learning.rllib_backend import resolve_config

    with pytest.raises(ValueError, match="fcnet_hidens"):
        resolve_config({"model": {"fcnet_hidens": [8]}})
    with pytest.raises(ValueError, match="learning_rate"):
        resolve_config({"ppo": {"learning_rate": 1e-3}})
    with pytest.raises(ValueError, match="resources.bogus"):
        resolve_config({"resources": {"bogus": 1}})
    with pytest.raises(ValueError, match="env.action_mode"):
        resolve_config({"env": {"action_mode": "teleport"}})
    for bad in (0, -5.0, "long", True):
        with pytest.raises(ValueError, match="train.sample_timeout_s"):
            resolve_config({"train": {"sample_timeout_s": bad}})


def test_zero_initialised_residual_policy_is_exactly_the_ppc(ray_local, tmp_path: Path) -> None:
    import torch
    from ray.rllib.core import Columns

    from training.learning.rllib_backend import (
        POLICY_ID,
        algorithm_config,
        load_config,
        save_checkpoint,
        zero_action_mean,
    )

    cfg = load_config(TINY)
    algo = algorithm_config(cfg).build_algo()
    try:
        zero_action_mean(algo)
        save_checkpoint(algo, tmp_path, cfg)
        sampler = algo.env_runner.module[POLICY_ID]  # the env runner got the same weights
        out = sampler.forward_inference({Columns.OBS: torch.rand(4, 30)})
        assert torch.all(out[Columns.ACTION_DIST_INPUTS][:, :2] == 0)
    finally:
        algo.stop()
    ckpt = evaluate(str(tmp_path / "checkpoint"), "default", 2, 0, overrides=SHORT)
    ppc = evaluate("ppc", "default", 2, 0, overrides=SHORT)
    assert json.dumps(jsonable(ckpt["per_episode"])) == json.dumps(jsonable(ppc["per_episode"]))
