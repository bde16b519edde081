"""The packages ship ``py.typed`` (PEP 561) and ``formation_env.make`` is typed per ``api``
literal: a small file type-checked by mypy in a subprocess (the right assignments pass,
the wrong ones fail), with a copy of the repository's mypy cache when there is one so the
check takes seconds, not the minute of a cold run."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("formation_env", "baselines", "training")

CHECKED = """\
from typing import Any

import gymnasium

from formation_env import make
from formation_env.adapters.gymnasium_env import FormationVectorEnv
from formation_env.adapters.pettingzoo_env import FormationParallelEnv
from formation_env.adapters.sb3 import FormationSB3VecEnv
from formation_env.adapters.torchrl_env import FormationTorchRLEnv

default: FormationParallelEnv = make()
par: FormationParallelEnv = make("default", api="parallel")
positional: FormationVectorEnv = make("default", "vector", 2)
gym: gymnasium.Env[Any, Any] = make("default", api="gymnasium", max_episode_steps=10)
vec: FormationVectorEnv = make("default", api="vector", num_envs=2)
sb3: FormationSB3VecEnv = make("obstacles", api="sb3", num_envs=2, seed=3)
trl: FormationTorchRLEnv = make("default", api="torchrl", num_envs=2, seed=[1, 2])
overrides: FormationParallelEnv = make("default", **{"sim.duration": 10.0})
wrong_sb3: FormationParallelEnv = make("default", api="sb3")  # WRONG
wrong_gym: FormationVectorEnv = make("default", api="gymnasium")  # WRONG
wrong_vec: int = make("default", api="vector")  # WRONG
wrong_torchrl: FormationTorchRLEnv = make("default", api="sb3")  # WRONG
"""


def test_py_typed_markers_are_shipped():
    tomllib = (
        pytest.importorskip("tomllib")
        if sys.version_info >= (3, 11)
        else pytest.importorskip("tomli")
    )
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    package_data = data["tool"]["setuptools"]["package-data"]
    for package in PACKAGES:  # in the installed packages (CI runs against the wheel)
        installed = Path(importlib.import_module(package).__file__).parent
        assert (installed / "py.typed").is_file(), package
        assert "py.typed" in package_data[package], package


def test_make_is_typed_per_api(tmp_path):
    for module in ("mypy", "stable_baselines3", "torchrl"):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module} (the types of every api)")
    source = tmp_path / "typed_make.py"
    source.write_text(CHECKED)
    cache = tmp_path / "mypy_cache"
    if (ROOT / ".mypy_cache").is_dir():  # warm: only what changed is checked again
        shutil.copytree(ROOT / ".mypy_cache", cache)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--cache-dir",
            str(cache),
            "--no-error-summary",
            "--hide-error-context",
            "--show-error-codes",
            str(source),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    errors = [line for line in proc.stdout.splitlines() if ": error:" in line]
    lines = CHECKED.splitlines()
    flagged = {int(re.search(r":(\d+): error", e).group(1)) for e in errors}
    wrong = {i + 1 for i, line in enumerate(lines) if line.endswith("# WRONG")}
    assert flagged == wrong, (
        f"mypy flagged lines {sorted(flagged)}, expected {sorted(wrong)}:\n"
        + proc.stdout
        + proc.stderr
    )
    assert all("[assignment]" in e for e in errors), errors
