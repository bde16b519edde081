"""The ``formation`` command line: demo outputs, eval JSON schema, delegation."""

from __future__ import annotations

import json
import sys
import types

import pytest

from formation_env.config import from_dict
from training import cli

RESULT_METRICS = (
    "distance_error_rms",
    "bearing_error_rms",
    "connectivity_rate",
    "collision_episodes",
    "min_obstacle_clearance",
    "funnel_violation_rate",
    "torque_rms",
    "torque_variation",
)


def test_scenarios_lists_presets(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("default", "obstacles", "faults-heavy", "large"):
        assert name in out


def test_demo_writes_figures_gif_and_results(tmp_path, capsys):
    out = tmp_path / "demo"
    assert (
        cli.main(
            [
                "demo",
                "--out",
                str(out),
                "--episodes",
                "2",
                "--seed",
                "3",
                "--duration",
                "1",
                "--no-progress",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "ppc" in printed and "dist RMS [m]" in printed
    for name in (
        "trajectories.png",
        "errors.png",
        "torques.png",
        "estimates.png",
        "results.json",
        "episode0.npz",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover
        Image = None
    if Image is not None:
        with Image.open(out / "episode.gif") as gif:
            assert gif.n_frames > 1
    doc = json.loads((out / "results.json").read_text())
    (r,) = doc["results"]
    assert r["policy"] == "ppc" and r["scenario"] == "default"
    assert r["episodes"] == 2 and r["seed"] == 3
    assert doc["config"]["sim"]["duration"] == 1.0
    assert doc["command"].startswith("formation demo")
    from formation_env.compiled import jit

    assert ("kernels ready in" if jit.AVAILABLE else "numpy path") in printed


def test_warmup_compiles_or_loads_the_kernels(capsys, monkeypatch):
    """``formation warmup``: the physics alone, then the PPC env step, each timed."""
    from formation_env import warmup

    calls = []
    real = warmup.warm_up
    monkeypatch.setattr(warmup, "warm_up", lambda c: calls.append(c) or real(c))
    assert cli.main(["warmup"]) == 0
    printed = capsys.readouterr().out
    assert "warm-up done in" in printed
    from formation_env.compiled import jit

    if jit.AVAILABLE:
        assert calls == [None, "ppc"] and printed.count("kernels ready in") == 2


def test_eval_json_schema(tmp_path, capsys):
    path = tmp_path / "res.json"
    argv = [
        "eval",
        "--policy",
        "ppc",
        "--policy",
        "zero",
        "--scenario",
        "obstacles",
        "--episodes",
        "2",
        "--seed",
        "7",
        "--json",
        str(path),
        "--set",
        "sim.duration=1",
        "--no-progress",
    ]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "ppc" in printed and "zero" in printed
    doc = json.loads(path.read_text())
    assert set(doc) == {"results", "version", "git_commit", "config", "command"}
    assert isinstance(doc["version"], str)
    assert doc["git_commit"] is None or isinstance(doc["git_commit"], str)
    assert from_dict(doc["config"]).name == "obstacles"
    assert doc["command"] == "formation " + " ".join(argv)
    assert [r["policy"] for r in doc["results"]] == ["ppc", "zero"]
    for r in doc["results"]:
        assert r["scenario"] == "obstacles" and r["episodes"] == 2 and r["seed"] == 7
        for key in RESULT_METRICS:
            assert key in r, key
        for key in ("distance_error_rms", "torque_rms", "connectivity_rate"):
            lo, hi = r[f"{key}_ci95"]
            assert lo <= r[key] <= hi
        assert 0.0 <= r["connectivity_rate"] <= 1.0
        assert [e["seed"] for e in r["per_episode"]] == [7, 8]
    assert doc["results"][1]["funnel_violation_rate"] is None  # zero has no funnels
    json.dumps(doc, allow_nan=False)


def test_eval_is_reproducible_from_the_cli(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    base = [
        "eval",
        "--policy",
        "classical",
        "--scenario",
        "default",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--duration",
        "1",
        "--no-progress",
        "--json",
    ]
    assert cli.main(base + [str(a)]) == 0
    assert cli.main(base + [str(b), "--batch-size", "1"]) == 0
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["results"] == rb["results"]


def test_eval_figures(tmp_path):
    figs = tmp_path / "figs"
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "classical",
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--duration",
                "1",
                "--no-progress",
                "--no-gif",
                "--figures",
                str(figs),
            ]
        )
        == 0
    )
    folder = figs / "classical"
    for name in ("trajectories.png", "errors.png", "torques.png", "episode0.npz"):
        assert (folder / name).is_file(), name
    assert not (folder / "estimates.png").exists()  # the classical controller has no estimates
    assert not (folder / "episode.gif").exists()


def test_eval_bad_policy_is_a_message_not_a_traceback(capsys):
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "nope",
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "policy must be one of" in capsys.readouterr().err


def test_eval_bad_override_is_a_message(capsys):
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "zero",
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--set",
                "sim.durashun=1",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "durashun" in capsys.readouterr().err


def test_delegation_passes_the_arguments(monkeypatch):
    seen = {}
    fake = types.ModuleType("training.bench")
    fake.main = lambda argv: seen.setdefault("argv", argv) and 0
    monkeypatch.setitem(sys.modules, "training.bench", fake)
    assert cli.main(["bench", "--quick", "-n", "3"]) == 0
    assert seen["argv"] == ["--quick", "-n", "3"]


def test_delegation_to_a_missing_module_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "training.bench", None)  # import raises ModuleNotFoundError
    assert cli.main(["bench"]) == 2
    assert "training.bench" in capsys.readouterr().err


def test_train_help_reaches_the_training_module(capsys):
    pytest.importorskip("training.learning.train")
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "--help"])
    assert exc.value.code == 0
    assert "formation train" in capsys.readouterr().out


def test_set_values_are_parsed_as_yaml():
    assert cli._parse_set(
        [
            "sim.duration=2.5",
            "faults.kind=none",
            "action.saturate=true",
            "formation.bearing=[0.5, -0.5, 0]",
        ]
    ) == {
        "sim.duration": 2.5,
        "faults.kind": "none",
        "action.saturate": True,
        "formation.bearing": [0.5, -0.5, 0],
    }
    with pytest.raises(ValueError, match="KEY=VALUE"):
        cli._parse_set(["no-equals-sign"])
