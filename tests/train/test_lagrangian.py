"""PPO-Lagrangian (training/learning/lagrangian.py): the penalised reward, the dual-ascent step,
the config checks, and a short run whose multiplier follows the update rule."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import training  # noqa: E402
from formation_env.adapters.sb3 import FormationSB3VecEnv  # noqa: E402
from training.learning import train as train_mod  # noqa: E402
from training.learning.lagrangian import DEFAULTS, CostPrice  # noqa: E402
from training.learning.ppo import base_env, load_run_config, make_vec_env, resolve_run_config  # noqa: E402

TINY = Path(training.__file__).resolve().parent / "configs" / "tiny.yaml"


def _price(**kw) -> CostPrice:
    return CostPrice(3, {**DEFAULTS, "lagrangian": True, **kw})


def test_penalised_reward_and_episode_costs() -> None:
    price = _price(multiplier_init=10.0)
    r = price.penalise(np.ones(3), np.array([0.0, 1.0, 2.0]), np.zeros(3, bool))
    assert r.dtype == np.float32 and r.tolist() == [1.0, -9.0, -19.0]
    price.penalise(np.ones(3), np.array([1.0, 0.0, 0.0]), np.array([True, False, True]))
    assert sorted(price.finished) == [1.0, 2.0]  # sub-env 0: 0 + 1; sub-env 2: 2 + 0
    assert price.episode_cost.tolist() == [0.0, 1.0, 0.0]


def test_dual_ascent_step_is_clipped() -> None:
    price = _price(multiplier_init=10.0, multiplier_lr=2.0, cost_limit=0.5, multiplier_max=12.0)
    assert price.update() is None and price.multiplier == 10.0  # no episode ended
    price.finished = [0.0, 1.0, 2.0]  # mean 1: +2 * (1 - 0.5)
    assert price.update() == 1.0 and price.multiplier == 11.0 and price.finished == []
    price.finished = [5.0]
    price.update()
    assert price.multiplier == 12.0  # clipped at multiplier_max
    price.finished = [0.0] * 4
    for _ in range(20):
        price.finished = [0.0]
        price.update()
    assert price.multiplier == 0.0  # never negative


def test_env_penalises_with_the_infos_cost(monkeypatch) -> None:
    cfg = load_run_config(TINY)
    cfg["constraint"]["lagrangian"] = True
    venv = base_env(make_vec_env(resolve_run_config(cfg)))
    n = venv.num_envs
    cost = np.arange(n, dtype=float) % 3

    def fake(self):
        return (
            np.zeros((n, 1)),
            np.ones(n, np.float32),
            np.zeros(n, bool),
            [{"cost": float(c)} for c in cost],
        )

    monkeypatch.setattr(FormationSB3VecEnv, "step_wait", fake)
    _, rewards, _, infos = venv.step_wait()
    assert np.array_equal(rewards, (1.0 - 10.0 * cost).astype(np.float32))
    assert [i["cost"] for i in infos] == cost.tolist()  # the infos keep the plain cost


def test_price_state_round_trip_and_hostile_values() -> None:
    price = _price(multiplier_init=3.0)
    price.penalise(np.zeros(3), np.array([1.0, 2.0, 0.0]), np.array([False, True, False]))
    meta, arrays = price.get_state()
    other = _price()
    other.set_state(meta, arrays)
    assert other.multiplier == 3.0 and other.finished == [2.0]
    assert other.episode_cost.tolist() == [1.0, 0.0, 0.0]
    for bad_meta, bad_arrays, word in [
        ({"multiplier": -1.0}, arrays, "multiplier"),
        ({"multiplier": float("nan")}, arrays, "multiplier"),
        (meta, {**arrays, "lagrangian_episode_cost": np.zeros(5)}, "shape"),
        (meta, {**arrays, "lagrangian_finished": np.array([np.inf])}, "finite"),
    ]:
        with pytest.raises(ValueError, match=word):
            other.set_state(bad_meta, bad_arrays)
        assert other.multiplier == 3.0 and other.finished == [2.0]  # unchanged


def test_config_checks_name_the_field() -> None:
    with pytest.raises(ValueError, match="constraint.multiplier_lr"):
        resolve_run_config({"constraint": {"multiplier_lr": 0.0}})
    with pytest.raises(ValueError, match="constraint.multiplier_init must be <="):
        resolve_run_config({"constraint": {"multiplier_init": 5.0, "multiplier_max": 1.0}})
    with pytest.raises(ValueError, match="unknown key 'constraint.budget'"):
        resolve_run_config({"constraint": {"budget": 1.0}})
    cfg = resolve_run_config(
        {
            "env": {"scenario_overrides": {"reward.w_cost": 10.0}},
            "constraint": {"lagrangian": True},
        }
    )
    with pytest.raises(ValueError, match="reward.w_cost must be 0"):
        make_vec_env(cfg)


def test_run_multiplier_follows_the_rule(tmp_path: Path) -> None:
    """tiny.yaml (no collisions in 2 s of the default scenario) with a cost limit of 1: each
    rollout in which episodes end lowers the multiplier by lr * (0 - 1); the checkpoints
    record it."""
    cfg = load_run_config(TINY)
    cfg["constraint"] = {**DEFAULTS, "lagrangian": True, "cost_limit": 1.0, "multiplier_lr": 2.0}
    path = tmp_path / "lag.yaml"
    path.write_text(json.dumps(cfg))  # JSON is YAML
    out = tmp_path / "run"
    assert train_mod.main(["--config", str(path), "--out", str(out), "--no-progress"]) == 0
    sim = base_env(make_vec_env(cfg)).sim
    length = round(sim.config.sim.duration / sim.config.sim.env_dt)  # env steps per episode
    n_steps, rollout = cfg["ppo"]["n_steps"], 4 * 3 * cfg["ppo"]["n_steps"]
    seen = []
    for state in sorted((out / "checkpoints").glob("rl_model_envstate_*_steps.json")):
        steps = int(state.name.split("_")[3])
        k = steps // rollout  # rollouts so far; those with an episode end:
        ends = sum(1 for r in range(k) if (r + 1) * n_steps // length > r * n_steps // length)
        multiplier = json.loads(state.read_text())["env"]["price"]["multiplier"]
        assert multiplier == pytest.approx(max(10.0 - 2.0 * ends, 0.0)), (steps, ends)
        seen.append(multiplier)
    assert len(seen) == 4 and seen[-1] < 10.0
