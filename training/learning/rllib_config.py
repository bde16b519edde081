"""The run config of ``formation train --backend rllib`` (its keys:
:mod:`training.learning.rllib_backend`): :data:`DEFAULTS`, a YAML file merged over them with every
key checked (``ppo`` and ``model`` against RLlib's own arguments) and every value
validated, and the evaluation sidecar a checkpoint gets.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from formation_env.config import ACTION_MODES

DEFAULTS: dict[str, Any] = {
    "name": "rllib",
    "seed": 1_000_000,
    "env": {
        "scenario": "default",
        "scenario_overrides": {},
        "action_mode": "residual",
        "controller": "ppc",
    },
    "resources": {
        "num_cpus": 2,
        "num_env_runners": 0,
        "num_envs_per_env_runner": 1,
        "num_cpus_per_env_runner": 1,
        "torch_threads": 1,
    },
    "ppo": {
        "train_batch_size_per_learner": 4000,
        "minibatch_size": 500,
        "num_epochs": 5,
        "lr": 3.0e-4,
        "gamma": 0.99,
        "lambda_": 0.95,
        "clip_param": 0.2,
        "entropy_coeff": 0.0,
        "vf_loss_coeff": 0.5,
        "grad_clip": 0.5,
    },
    "model": {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh", "vf_share_layers": False},
    "train": {
        "iterations": 10,
        "checkpoint_every": 1,
        "rollout_fragment_length": "auto",
        "sample_timeout_s": 600.0,
    },
    "init": {"zero_action_mean": True},
}
_FREE = {"env.scenario_overrides", "ppo", "model"}  # keys checked by RLlib itself


def _merge(base: Mapping[str, Any], new: Mapping[str, Any], path: str = "") -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for key, val in new.items():
        where = f"{path}.{key}" if path else key
        if key not in base and path not in _FREE:
            raise ValueError(f"rllib run config: unknown key {where!r}; allowed: {sorted(base)}")
        if isinstance(base.get(key), Mapping) and where not in _FREE:
            if not isinstance(val, Mapping):
                raise ValueError(f"rllib run config: {where} must be a mapping; got {val!r}")
            out[key] = _merge(base[key], val, where)
        elif where in _FREE:
            if not isinstance(val, Mapping):
                raise ValueError(f"rllib run config: {where} must be a mapping; got {val!r}")
            out[key] = {**copy.deepcopy(dict(base.get(key) or {})), **copy.deepcopy(dict(val))}
        else:
            out[key] = copy.deepcopy(val)
    return out


def resolve_config(data: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults + ``data``, every key checked, values validated; a fresh plain dict."""
    from formation_env.presets import resolve
    from formation_env.validation import check

    cfg = _merge(DEFAULTS, data or {})
    env = cfg["env"]
    check(
        env["action_mode"] in ACTION_MODES,
        "env.action_mode",
        f"one of {ACTION_MODES}",
        env["action_mode"],
    )
    if env["action_mode"] != "torque":  # any registered controller, plug-ins included
        from training.evaluation.policies import check_controller_name

        check_controller_name(env["controller"], "env.controller")
    resolve(env["scenario"]).replace(**env_overrides(cfg))  # a bad override fails here
    res, train = cfg["resources"], cfg["train"]
    for key, low in (
        ("num_cpus", 1),
        ("num_env_runners", 0),
        ("num_envs_per_env_runner", 1),
        ("torch_threads", 1),
    ):
        check(
            isinstance(res[key], int) and res[key] >= low,
            f"resources.{key}",
            f"an integer >= {low}",
            res[key],
        )
    check(
        isinstance(cfg["init"]["zero_action_mean"], bool),
        "init.zero_action_mean",
        "true or false",
        cfg["init"]["zero_action_mean"],
    )
    for key in ("iterations", "checkpoint_every"):
        check(
            isinstance(train[key], int) and train[key] >= 1,
            f"train.{key}",
            "an integer >= 1",
            train[key],
        )
    timeout = train["sample_timeout_s"]
    check(
        isinstance(timeout, (int, float)) and not isinstance(timeout, bool) and timeout > 0,
        "train.sample_timeout_s",
        "a number of seconds > 0",
        timeout,
    )
    check(isinstance(cfg["seed"], int) and cfg["seed"] >= 0, "seed", "an integer >= 0", cfg["seed"])
    _check_rllib_keys(cfg)
    return cfg


def _check_rllib_keys(cfg: Mapping[str, Any]) -> None:
    """``ppo`` keys must be arguments of ``PPOConfig.training`` and ``model`` keys fields of
    RLlib's ``DefaultModelConfig`` (RLlib would ignore a misspelled model key)."""
    import dataclasses
    import inspect

    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    allowed = {
        n
        for f in (PPOConfig.training, AlgorithmConfig.training)
        for n in inspect.signature(f).parameters
    } - {"self", "kwargs"}
    fields = {f.name for f in dataclasses.fields(DefaultModelConfig)}
    for section, names in (("ppo", allowed), ("model", fields)):
        unknown = sorted(set(cfg[section]) - names)
        if unknown:
            raise ValueError(
                f"rllib run config: unknown key(s) {unknown} in {section}; allowed: {sorted(names)}"
            )


def load_config(path: str | Path) -> dict[str, Any]:
    """Read a YAML run config and resolve it against :data:`DEFAULTS`."""
    from formation_env import yamlio

    data = yamlio.load_file(path) or {}  # names the file; limits, no duplicate keys
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a run config must be a mapping")
    return resolve_config(data)


def env_overrides(cfg: Mapping[str, Any]) -> dict[str, Any]:
    env = cfg["env"]
    return {**dict(env["scenario_overrides"]), "action.mode": env["action_mode"]}


def sidecar(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The evaluation sidecar ``checkpoint.json`` (keys of
    :func:`training.evaluation.evaluate.read_model_metadata`)."""
    env = cfg["env"]
    residual = env["action_mode"] != "torque"  # an inner loop runs
    overrides = {k: v for k, v in dict(env["scenario_overrides"]).items() if k != "action.mode"}
    return {
        "action_mode": env["action_mode"],
        "controller": env["controller"] if residual else None,
        "scenario": env["scenario"],
        "scenario_overrides": overrides,
        "deterministic": True,
    }


__all__ = ["DEFAULTS", "env_overrides", "load_config", "resolve_config", "sidecar"]
