"""The shipped training configs: every one loads, and the pure-RL ones train as the tasks
are judged (no termination at a collision: with a per-step reward that starts negative,
ending the episode early by crashing would be the optimum PPO finds)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import training  # noqa: E402
from formation_env.presets import resolve  # noqa: E402
from training.learning.ppo import load_run_config, scenario_overrides  # noqa: E402

CONFIGS = sorted((Path(training.__file__).parent / "configs").rglob("*.yaml"))
# run configs of `formation train` (sweeps, RLlib runs and the suite's ladder are others)
RUN_CONFIGS = [
    p
    for p in CONFIGS
    if not p.name.startswith(("sweep_", "rllib_")) and "\nppo:" in "\n" + p.read_text()
]


def test_configs_are_found():
    assert len(RUN_CONFIGS) >= 8, [p.name for p in CONFIGS]


@pytest.mark.parametrize("path", RUN_CONFIGS, ids=lambda p: p.stem)
def test_config_loads_and_builds_its_scenario(path):
    cfg = load_run_config(path)
    scenario = resolve(cfg["env"]["scenario"]).replace(**scenario_overrides(cfg))
    if cfg["env"]["action_mode"] == "torque":
        assert scenario.termination.on_collision is False, (
            f"{path.name}: a pure-RL run must not end episodes at a collision"
        )
