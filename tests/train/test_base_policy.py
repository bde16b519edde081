"""A learned residual on a calibrated baseline (``env.base_policy``): the fresh policy is
the baseline bit for bit, in training and at evaluation; the model carries its base; a
run that contradicts the base's interface is refused naming the key."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import training  # noqa: E402
from training.evaluation.evaluate import evaluate  # noqa: E402
from training.evaluation.pi_policy import pi_actions  # noqa: E402
from training.evaluation.policies import read_model_metadata  # noqa: E402
from training.learning import train as train_mod  # noqa: E402
from training.learning.ppo import (  # noqa: E402
    TrainingVecEnv,
    base_env,
    load_run_config,
    make_model,
    make_vec_env,
    resolve_run_config,
    scenario_overrides,
)

PACKAGE = Path(training.__file__).resolve().parent
BASE = PACKAGE / "models" / "ladder_pi_loop_default.json"


def _cfg(**env):
    cfg = load_run_config(PACKAGE / "configs" / "tiny.yaml")
    cfg["normalize"]["reward"] = False
    cfg["env"].update({"num_envs": 2, "action_mode": "reference", "base_policy": str(BASE), **env})
    return resolve_run_config(cfg)


def test_the_policy_file_is_embedded_and_its_interface_imposed() -> None:
    cfg = _cfg()
    base = cfg["env"]["base_policy"]
    file = json.loads(BASE.read_text())
    assert base["kind"] == "pi-loop" and base["k_distance"] == file["k_distance"]
    assert "calibration" not in base  # the search record stays in the file
    over = scenario_overrides(cfg)
    for key, val in file["scenario_overrides"].items():
        assert over[key] == val
    assert resolve_run_config(cfg)["env"]["base_policy"] == base  # embedded content re-reads


def test_a_contradicting_interface_or_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="action.reference_command"):
        _cfg(scenario_overrides={"sim.duration": 2.0, "action.reference_command": "offset"})
    with pytest.raises(ValueError, match="action.reference_margin: the base policy was calibrated"):
        _cfg(scenario_overrides={"action.reference_margin": 0.5})
    with pytest.raises(ValueError, match="env.base_policy needs env.action_mode"):
        _cfg(action_mode="residual")
    with pytest.raises(ValueError, match="env.base_policy: policy file 'nope.json' not found"):
        _cfg(base_policy="nope.json")
    with pytest.raises(ValueError, match="k_distance"):
        _cfg(base_policy={**json.loads(BASE.read_text()), "k_distance": -1.0})


def _rollout(venv, act, steps: int) -> list[np.ndarray]:
    obs = venv.reset()
    out = [obs.copy()]
    for _ in range(steps):
        obs, rew, _, _ = venv.step(act(obs))
        out += [obs.copy(), rew.copy(), base_env(venv).sim.state.followers.copy()]
    return out


def test_zero_learned_action_in_training_is_the_base_bit_for_bit() -> None:
    cfg = _cfg()
    wrapped = make_vec_env(cfg)
    assert base_env(wrapped) is not wrapped
    base = pi_actions(
        cfg["env"]["base_policy"]["k_distance"],
        cfg["env"]["base_policy"]["k_bearing"],
        cfg["env"]["base_policy"]["k_rate"],
    )
    plain = TrainingVecEnv(
        cfg["env"]["scenario"],
        num_envs=2,
        controller="ppc",
        seed=cfg["env"]["seed"],
        **scenario_overrides(cfg),
    )
    got = _rollout(wrapped, lambda o: np.zeros((o.shape[0], 2), np.float32), 30)
    want = _rollout(plain, lambda o: base(o).astype(np.float32), 30)
    assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    # the base moved the reference: not the PPC alone
    ppc = TrainingVecEnv(
        cfg["env"]["scenario"],
        num_envs=2,
        controller="ppc",
        seed=cfg["env"]["seed"],
        **scenario_overrides(cfg),
    )
    alone = _rollout(ppc, lambda o: np.zeros((o.shape[0], 2), np.float32), 30)
    assert not all(np.array_equal(a, b) for a, b in zip(got, alone, strict=True))


def test_a_resumed_wrapper_reads_the_current_observation() -> None:
    """After a checkpoint restore SB3 keeps its own observation and never calls reset():
    the wrapper then takes the simulator's current observation."""
    cfg = _cfg()
    fresh, resumed = make_vec_env(cfg), make_vec_env(cfg)
    fresh.reset()
    base_env(resumed).reset()  # the inner env only, as a restore leaves it
    zeros = np.zeros((fresh.num_envs, 2), np.float32)
    a, b = fresh.step(zeros)[0], resumed.step(zeros)[0]
    assert np.array_equal(a, b)


def test_a_saved_fresh_model_evaluates_as_its_base(tmp_path: Path) -> None:
    cfg = _cfg()
    model = make_model(cfg, make_vec_env(cfg))
    path = tmp_path / "model.zip"
    model.save(path)
    train_mod.write_sidecar(path, cfg)
    meta = read_model_metadata(path)
    assert meta["base_policy"]["kind"] == "pi-loop"
    overrides = {"sim.duration": 3.0}
    keys = (
        "slot_error_rms",
        "distance_error_rms",
        "bearing_error_rms",
        "torque_variation",
        "per_episode",
    )
    learned = evaluate(str(path), "default", episodes=3, seed=7, overrides=overrides)
    base = evaluate(str(BASE), "default", episodes=3, seed=7, overrides=overrides)
    assert {k: learned[k] for k in keys} == {k: base[k] for k in keys}
    # the same model without its base in the sidecar is the PPC in this interface
    side = json.loads(path.with_suffix(".json").read_text())
    del side["base_policy"]
    path.with_suffix(".json").write_text(json.dumps(side))
    bare = evaluate(str(path), "default", episodes=3, seed=7, overrides=overrides)
    assert bare["distance_error_rms"] != base["distance_error_rms"]
