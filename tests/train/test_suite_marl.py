"""The suite's BenchMARL configurations (training/suite/suite_marl.py): how they are trained,
when a run counts as finished, which file is evaluated, and the budget that is tabled."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from training.learning import marl
from training.learning.marl import build_parser
from training.suite import cli as suite
from training.suite import suite_marl


def test_every_marl_configuration_is_in_the_plan_and_its_command_parses(tmp_path: Path) -> None:
    names = {name for name, _ in suite.PLAN}
    assert suite_marl.MARL and set(suite_marl.MARL) <= names
    for name in suite_marl.MARL:
        cmd = suite_marl.train_command(name, 3, tmp_path / f"{name}-s3")
        assert cmd[:4] == [sys.executable, "-m", "training.learning.marl", "train"]
        args = build_parser().parse_args(cmd[3:])  # the MARL CLI takes them
        assert args.seed == 3 and Path(args.out) == tmp_path / f"{name}-s3"
        task = dict(suite.PLAN)[name]
        assert args.task == task
        marl.check_args(marl.with_defaults(args))  # every flag and --set is accepted


def test_sb3_configurations_keep_formation_train(tmp_path: Path) -> None:
    cmd = suite.train_command("base_faults_heavy", 1, tmp_path)
    assert cmd[1:3] == ["-m", "training.learning.train"]
    assert Path(cmd[cmd.index("--config") + 1]).is_file()
    marl = next(iter(suite_marl.MARL))
    assert suite.train_command(marl, 1, tmp_path) == suite_marl.train_command(marl, 1, tmp_path)
    with pytest.raises(KeyError, match="base_faults_heavy"):
        suite_marl.train_command("base_faults_heavy", 1, tmp_path)


def test_finished_runs_their_policy_and_budget(tmp_path: Path) -> None:
    sb3, marl = tmp_path / "sb3", tmp_path / "marl"
    sb3.mkdir(), marl.mkdir()
    assert not suite_marl.finished(sb3) and not suite_marl.finished(marl)
    (sb3 / "summary.json").write_text(json.dumps({"timesteps": 100, "wall_clock_chain_s": 4.0}))
    doc = {"frames_collected": 60, "num_followers": 4, "wall_time_s": 12.0}
    (marl / "policy.json").write_text(json.dumps(doc))
    assert suite_marl.finished(sb3) and suite_marl.finished(marl)
    assert suite_marl.policy_of(sb3) == sb3 / "final_model.zip"
    assert suite_marl.policy_of(marl) == marl / "policy.json"
    assert suite_marl.train_info(sb3) == {
        "timesteps": 100,
        "wall_clock_s": 4.0,
        "follower_steps_per_s": 25.0,
    }
    assert suite_marl.train_info(marl)["timesteps"] == 240  # frames x followers
