"""A training run interrupted after a checkpoint and resumed, beside the same run whole:
the set-up of the bit-for-bit resume tests (tests/train/test_cost_critic.py,
tests/train/test_curriculum.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from stable_baselines3 import PPO

from training.learning import train as train_mod


def train_whole_and_cut(
    config: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, checkpoints: int = 2
) -> tuple[Path, Path]:
    """Train ``config`` into ``tmp_path/whole``, and into ``tmp_path/cut`` interrupted (as
    by Ctrl-C) right after its ``checkpoints``-th checkpoint, then resumed; the folders."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert train_mod.main(["--config", str(config), "--out", str(whole), "--no-progress"]) == 0
    real_save = train_mod.save_checkpoint
    calls = []

    def save_then_crash(model, *args, **kwargs):
        real_save(model, *args, **kwargs)
        calls.append(1)
        if len(calls) == checkpoints:
            raise KeyboardInterrupt(f"simulated interruption after checkpoint {checkpoints}")

    monkeypatch.setattr(train_mod, "save_checkpoint", save_then_crash)
    assert train_mod.main(["--config", str(config), "--out", str(cut), "--no-progress"]) == 130
    monkeypatch.setattr(train_mod, "save_checkpoint", real_save)
    assert train_mod.main(["--resume", "--out", str(cut), "--no-progress"]) == 0
    return whole, cut


def assert_same_final_policy(a: Path, b: Path) -> None:
    """The final models of run folders ``a`` and ``b`` have equal parameters, bit for bit."""
    pa = PPO.load(a / "final_model.zip", device="cpu").policy.state_dict()
    pb = PPO.load(b / "final_model.zip", device="cpu").policy.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
