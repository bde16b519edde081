"""Every user error of the command line is one line naming the field or the file, exit code
2, found before any work; scientific notation is a number in --set and in YAML files;
--resume falls back to the newest checkpoint that loads; SIGTERM runs cleanups."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import training
from training import cli
from training.evaluation import evaluate as evaluate_mod

PACKAGE = Path(training.__file__).resolve().parent
TINY = PACKAGE / "configs" / "tiny.yaml"
EVAL = [
    "eval",
    "--policy",
    "zero",
    "--scenario",
    "default",
    "--episodes",
    "1",
    "--no-progress",
    "--set",
    "sim.duration=0.1",
]


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if an evaluation starts."""

    def boom(*args, **kwargs):
        raise AssertionError("the evaluation ran although the input was bad")

    monkeypatch.setattr(evaluate_mod, "evaluate_many", boom)


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith("formation ") and ": error: " in err, err
    for n in needles:
        assert n in err, f"{n!r} not in {err!r}"
    return err


@pytest.mark.parametrize(
    "extra,needles",
    [
        (["--json", ""], ["--json", "file name"]),
        (["--json", "{file}/res.json"], ["--json", "{file}", "not a folder"]),
        (["--json", "/proc/res.json"], ["--json", "/proc"]),
        (["--figures", "{file}"], ["--figures", "{file}"]),
        (["--set", "faults.intervals=3"], ["faults.intervals"]),
        (["--set", "sim.durashun=1"], ["durashun"]),
        (["--set", "sim.physics_dt=abc"], ["sim.physics_dt"]),
        (["--set", "=3"], ["--set", "KEY=VALUE"]),
        (["--set", "sim.duration=[1, 2"], ["--set sim.duration=[1, 2", "not valid YAML"]),
        (["--policy", "missing.zip"], ["policy must be one of", "missing.zip", "file not found"]),
        (["--batch-size", "0"], ["--batch-size"]),
    ],
)
def test_eval_user_errors_are_one_line_exit_2_before_any_work(
    extra, needles, capsys, no_work, tmp_path
):
    file = tmp_path / "a-file"
    file.write_text("")
    assert cli.main([*EVAL, *(e.replace("{file}", str(file)) for e in extra)]) == 2
    one_line_error(capsys, *(n.replace("{file}", str(file)) for n in needles))


@pytest.mark.parametrize(
    "content,needles",
    [
        (None, ["missing.yaml", "file not found"]),
        ("sim: {duration: [1, 2\n", ["bad.yaml", "not valid YAML", "line"]),
        ("- just\n- a list\n", ["bad.yaml", "mapping"]),
        ("preset: nope\n", ["bad.yaml", "scenario must be one of"]),
        ("sim: {warp: 3}\n", ["bad.yaml", "warp"]),
    ],
)
def test_bad_scenario_files_name_the_file(tmp_path, content, needles, capsys, no_work):
    path = tmp_path / ("missing.yaml" if content is None else "bad.yaml")
    if content is not None:
        path.write_text(content)
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "zero",
                "--scenario",
                str(path),
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    one_line_error(capsys, *needles)


def test_scientific_notation_in_set_and_in_files(tmp_path):
    assert cli._parse_set(["sim.physics_dt=1e-3", "reward.w_torque=5E-2", "a.b=-2.5e+1"]) == {
        "sim.physics_dt": 0.001,
        "reward.w_torque": 0.05,
        "a.b": -25.0,
    }
    path = tmp_path / "s.yaml"
    path.write_text(
        "preset: default\nsim: {physics_dt: 1e-3, controller_dt: 1e-2, duration: 1e-1}\n"
    )
    out = tmp_path / "r.json"
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "zero",
                "--scenario",
                str(path),
                "--episodes",
                "1",
                "--no-progress",
                "--set",
                "sim.env_dt=5e-2",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    cfg = json.loads(out.read_text())["config"]["sim"]
    assert cfg["physics_dt"] == 0.001 and cfg["duration"] == 0.1


def test_overlapping_obstacle_at_start_is_rejected_before_work(tmp_path, capsys, no_work):
    path = tmp_path / "s.yaml"
    path.write_text("preset: default\nobstacles: {fixed: [{x: -2.1, y: 2.1, radius: 0.5}]}\n")
    assert (
        cli.main(
            ["eval", "--policy", "ppc", "--scenario", str(path), "--episodes", "2", "--no-progress"]
        )
        == 2
    )
    one_line_error(capsys, "of follower 0 in every one of", "episode seed 0")


def test_model_trained_on_another_scenario_is_warned_about(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    models = PACKAGE / "models"
    shipped = json.loads((models / "selection.json").read_text())["tasks"]["faults-heavy"]
    model = models / shipped["shipped"]
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                str(model),
                "--scenario",
                "no-faults",
                "--episodes",
                "1",
                "--no-progress",
                "--set",
                "sim.duration=0.1",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "warning" in err and "faults-heavy" in err and "no-faults" in err


# ----------------------------------------------------------------------------- train
def _train(*argv: str) -> int:
    from training.learning import train

    return train.main([*argv, "--no-progress"])


@pytest.mark.parametrize(
    "content,needles",
    [
        ("ppo: {n_step: 8}\n", ["run.yaml", "ppo.n_step"]),
        ("env: {num_envs: 0}\n", ["run.yaml", "env.num_envs", ">= 1"]),
        ("env: {num_envs: many}\n", ["run.yaml", "env.num_envs"]),
        ("env: {scenario: nope}\n", ["run.yaml", "env.scenario", "nope"]),
        ("env: {scenario_overrides: {sim.physics_dt: -1}}\n", ["run.yaml", "sim.physics_dt"]),
        ("env: {controller: pid}\n", ["run.yaml", "env.controller", "pid"]),
        ("ppo: {learning_rate: fast}\n", ["run.yaml", "ppo.learning_rate"]),
        ("train: {progress_bar: 3}\n", ["run.yaml", "train.progress_bar"]),
        ("env: [1, 2\n", ["run.yaml", "not valid YAML"]),
        (
            "policy: {net_arch: {pi: [-3]}}\n",
            ["run.yaml", "policy.net_arch", "positive integers", "-3"],
        ),
        ("ppo: {gamma: 5}\n", ["run.yaml", "ppo.gamma", "(0, 1]"]),
        ("ppo: {gae_lambda: 7}\n", ["run.yaml", "ppo.gae_lambda", "[0, 1]"]),
        ("ppo: {use_sde: maybe}\n", ["run.yaml", "ppo.use_sde", "true or false"]),
        ("ppo: {target_kl: abc}\n", ["run.yaml", "ppo.target_kl", "null or a finite number > 0"]),
        ("env: {scenario_overrides: [1, 2]}\n", ["run.yaml", "env.scenario_overrides", "mapping"]),
        ("name: '../..'\n", ["run.yaml", "name must be a plain folder name", "'../..'"]),
        ("policy: {log_std_init: abc}\n", ["run.yaml", "policy.log_std_init", "finite number"]),
    ],
)
def test_train_config_errors_are_one_line(tmp_path, content, needles, capsys):
    pytest.importorskip("stable_baselines3")
    path = tmp_path / "run.yaml"
    path.write_text(content)
    out = tmp_path / "out"
    assert _train("--config", str(path), "--out", str(out)) == 2
    one_line_error(capsys, *needles)
    assert not out.exists()  # nothing was written


def test_train_argument_errors_are_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "out"
    assert _train("--config", str(TINY), "--out", str(out), "--timesteps", "-5") == 2
    one_line_error(capsys, "--timesteps", ">= 1")
    assert _train("--config", str(tmp_path / "missing.yaml"), "--out", str(out)) == 2
    one_line_error(capsys, "missing.yaml", "not found")
    assert _train("--resume", "--out", str(out)) == 2
    one_line_error(capsys, "--resume", "config.yaml")
    assert _train("--out", str(out)) == 2
    one_line_error(capsys, "--config")
    assert not out.exists()
    out.mkdir()
    (out / "config.yaml").write_text(TINY.read_text())
    assert _train("--resume", "--out", str(out)) == 2
    one_line_error(capsys, "--resume", "no complete checkpoint")
    (tmp_path / "a-file").write_text("")
    assert _train("--config", str(TINY), "--out", str(tmp_path / "a-file" / "run")) == 2
    one_line_error(capsys, "--out")


def test_scientific_notation_in_a_run_config(tmp_path):
    pytest.importorskip("stable_baselines3")
    from training.common.errors import check_run_numbers
    from training.learning.ppo import load_run_config

    path = tmp_path / "run.yaml"
    path.write_text("ppo: {learning_rate: 3e-4}\ntrain: {total_timesteps: 1e6}\n")
    cfg = load_run_config(path)
    assert cfg["ppo"]["learning_rate"] == 3e-4
    check_run_numbers(cfg, str(path))
    assert cfg["train"]["total_timesteps"] == 1_000_000 and isinstance(
        cfg["train"]["total_timesteps"], int
    )


# ----------------------------------------------------------------------------- SIGTERM
def test_sigterm_runs_finally_blocks(tmp_path):
    marker = tmp_path / "cleaned"
    code = textwrap.dedent(f"""
        import os, signal, time
        from training.common.errors import exit_on_sigterm
        exit_on_sigterm()
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)
        finally:
            open({str(marker)!r}, "w").write("yes")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 143 and marker.read_text() == "yes", res.stderr
