"""SIGINT / SIGTERM of train, eval and demo: one line on stderr, exit code 130 / 143, the
newest checkpoint complete and nothing half written (the rest of the run hardening:
tests/train/test_run_hardening.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_no_temporary_files

import training
from training.common import interrupts, runlock
from training.learning import checkpoints

PACKAGE = Path(training.__file__).resolve().parent
ROOT = PACKAGE.parent
TINY = PACKAGE / "configs" / "tiny.yaml"


def test_a_signal_inside_numbas_compiler_callback_is_delivered_again_after_it():
    """Raised inside llvmlite's ctypes callback, the interruption would be printed as
    "Exception ignored" and lost; the handler sends the signal again instead."""
    import types

    inside = types.SimpleNamespace(
        f_code=types.SimpleNamespace(co_filename="/x/llvmlite/binding/executionengine.py"),
        f_back=None,
    )
    with interrupts.signals_interrupt():
        handler = signal.getsignal(signal.SIGINT)
        with pytest.raises(interrupts.Interrupted) as info:
            handler(signal.SIGINT, inside)  # returns: no exception inside the callback
            time.sleep(5)  # the signal sent again lands here
        assert info.value.signum == signal.SIGINT


def test_a_signal_inside_a_deferred_block_is_raised_after_it():
    done: list[str] = []
    before = signal.getsignal(signal.SIGTERM)
    with interrupts.signals_interrupt():
        with pytest.raises(interrupts.Interrupted) as info:
            with interrupts.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                done.append("the block ran to its end")
        assert info.value.signum == signal.SIGTERM and done
        assert interrupts.exit_code(info.value) == 143
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)  # not reached: the handler raises at once
    assert interrupts.exit_code(KeyboardInterrupt()) == 130
    assert signal.getsignal(signal.SIGTERM) == before  # restored


def test_sigint_during_a_checkpoint_completes_it_then_ends_in_one_line(
    tmp_path, capsys, monkeypatch
):
    """A real SIGINT in the middle of writing the first checkpoint (after its model zip,
    before its env state): the checkpoint is finished, then the run ends with exit code
    130, one line naming the checkpoint, the partial summary and no final model."""
    pytest.importorskip("stable_baselines3")
    from training.learning import train

    real = train.write_sidecar
    calls = []

    def sidecar_then_ctrl_c(path, cfg):
        calls.append(path)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)
        return real(path, cfg)

    monkeypatch.setattr(train, "write_sidecar", sidecar_then_ctrl_c)
    out = tmp_path / "run"
    assert (
        train.main(
            ["--config", str(TINY), "--out", str(out), "--no-progress", "--timesteps", "100000"]
        )
        == 130
    )
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith("formation train: interrupted by SIGINT") and "384 timesteps" in err
    assert f"--resume --out {out}" in err
    assert [s for s, _ in checkpoints.complete_checkpoints(out)] == [384]
    partial = json.loads((out / train.INTERRUPTED_FILE).read_text())
    assert partial["signal"] == "SIGINT" and partial["checkpoint_timesteps"] == 384
    assert not (out / "summary.json").exists() and not (out / "final_model.zip").exists()
    assert_no_temporary_files(out)
    with runlock.acquire(out):  # the lock was released
        pass


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "training.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _signal_when(proc: subprocess.Popen, ready, sig: int, timeout: float = 120.0):
    """Send ``sig`` once ``ready()`` holds; (exit code, stdout, stderr)."""
    try:
        t0 = time.monotonic()
        while not ready():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() - t0 < timeout, "the command did not start in time"
            time.sleep(0.05)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
        return proc.returncode, out, err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_sigterm_ends_a_training_process_with_143_and_a_complete_checkpoint(tmp_path):
    pytest.importorskip("stable_baselines3")
    config = tmp_path / "small.yaml"  # rollouts of 1 x 3 x 16 = 48 timesteps
    config.write_text(
        TINY.read_text()
        .replace("num_envs: 4", "num_envs: 1")
        .replace("n_steps: 32", "n_steps: 16")
        .replace("batch_size: 128", "batch_size: 48")
        .replace("checkpoint_every: 384", "checkpoint_every: 48")
    )
    out = tmp_path / "run"
    proc = _start(
        [
            "train",
            "--config",
            str(config),
            "--out",
            str(out),
            "--no-progress",
            "--timesteps",
            "10000000",
        ]
    )
    rc, _, err = _signal_when(
        proc,
        lambda: bool(list(out.glob("checkpoints/rl_model_envstate_*_steps.json"))),
        signal.SIGTERM,
    )
    assert rc == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("formation train: interrupted by SIGTERM")
    complete = checkpoints.complete_checkpoints(out)
    assert complete and all(s % 48 == 0 for s, _ in complete)
    steps = complete[-1][0]
    meta = json.loads(checkpoints.ckpt_file(out, "envstate_", steps, "json").read_text())
    assert meta["num_timesteps"] == steps
    with np.load(checkpoints.ckpt_file(out, "envstate_", steps, "npz")) as data:
        assert "rng.torch" in data.files
    assert (
        json.loads((out / "summary_interrupted.json").read_text())["checkpoint_timesteps"] == steps
    )
    assert not (out / "summary.json").exists()
    assert_no_temporary_files(out)


def test_sigterm_of_eval_is_one_line_and_143(tmp_path):
    figures, result = tmp_path / "figures", tmp_path / "res.json"
    proc = _start(
        [
            "eval",
            "--policy",
            "ppc",
            "--scenario",
            "default",
            "--episodes",
            "64",
            "--no-progress",
            "--json",
            str(result),
            "--figures",
            str(figures),
        ]
    )
    rc, _, err = _signal_when(proc, figures.is_dir, signal.SIGTERM)  # made before it runs
    assert rc == 143 and err.strip() == "formation eval: interrupted by SIGTERM", err
    assert not result.exists()


def test_sigint_of_demo_is_one_line_and_130(tmp_path):
    out = tmp_path / "demo"
    proc = _start(["demo", "--out", str(out), "--no-progress", "--set", "sim.duration=120"])
    first = []
    rc, _, err = _signal_when(
        proc, lambda: first or first.append(proc.stdout.readline()), signal.SIGINT
    )
    assert first[0].startswith("formation demo:"), first
    assert rc == 130 and err.strip() == "formation demo: interrupted by SIGINT", err
    assert not (out / "results.json").exists()
