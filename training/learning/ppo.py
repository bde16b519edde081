"""Building the batched, parameter-shared vec env and the SB3 PPO model from a run config.

A run config (``training/configs/*.yaml``) is a mapping with these sections; every key is
checked (unknown keys raise ``ValueError``) and filled from :data:`DEFAULTS`:

``name``
    Run name (the default output directory is ``runs/<name>``: a plain folder name).
``seed``
    Seed of PPO itself: torch, numpy and Python RNGs (weights init, action sampling,
    minibatch order).
``env``
    ``scenario`` (preset name or scenario file), ``scenario_overrides`` (dotted keys,
    e.g. ``{"sim.duration": 2}``), ``action_mode`` (``residual`` | ``reference`` | ``torque``),
    ``controller`` (inner loop in residual mode, e.g. ``ppc``; ignored for ``torque``),
    ``num_envs`` (B environments stepped by one batched core; SB3 sees B x F sub-envs,
    one per follower, sharing one policy) and ``seed`` (episode seeds of training are
    ``seed, seed + 1, ...`` in the order episodes start; keep them away from the
    held-out evaluation seeds), ``base_policy`` (null, or a policy file of ``formation
    calibrate``: the learned action is added to that baseline's action, whose interface
    overrides the run shares; the file's content is embedded on reading,
    :mod:`training.evaluation.base_policy`).
``normalize``
    ``reward``: VecNormalize return-based reward scaling (training only; observations
    are never normalised, so a saved policy needs no extra statistics at evaluation).
``constraint``
    ``lagrangian`` (false: costs only through the scenario's ``reward.w_cost``; true:
    PPO-Lagrangian, a price per violation-step learned by dual ascent on the episode cost,
    :mod:`training.learning.lagrangian`), ``cost_limit``, ``multiplier_init``, ``multiplier_lr``,
    ``multiplier_max``, and ``cost_critic`` (true: the price enters through a separate
    cost critic's advantages instead of the reward, :mod:`training.learning.cost_critic`),
    ``cost_critic_lr``, ``cost_critic_epochs``.
``curriculum``
    ``stages``: a list of ``{until, overrides}`` (``[]``: none); until the fraction
    ``until`` of ``train.total_timesteps``, episodes are sampled with ``overrides``
    (fields only the sampling reads, e.g. ``obstacles.stagger``), then with the task's
    own configuration (:mod:`training.learning.curriculum`).
``ppo``
    Keyword arguments of :class:`stable_baselines3.PPO` (``n_steps`` is per sub-env).
``policy``
    ``net_arch``, ``activation_fn`` (``tanh`` | ``relu``), ``log_std_init``,
    ``ortho_init`` and ``zero_init_action_mean``: when true, the last layer of the
    action mean (``action_net``) starts at exactly zero weight and bias, so the fresh
    policy's deterministic action is exactly 0 and residual training starts *at* the
    PPC. SB3's default (orthogonal init, gain 0.01) only makes it small, not zero.
``train``
    ``total_timesteps`` (SB3 timesteps = follower steps: one vec step of B envs x F
    followers counts B x F), ``checkpoint_every`` (timesteps between checkpoints),
    ``keep_checkpoints`` (null: keep every checkpoint; N: after a checkpoint is written,
    delete the older complete ones beyond the newest N), ``progress_bar``, ``device``
    (``cpu``, ``auto``, ``cuda[:N]``, ``mps``; a device this machine lacks is an error),
    ``torch_threads``, ``log_interval``.

Time units: a *timestep* is one follower's env step (SB3's ``num_timesteps``); an
*env step* is one step of one formation (F followers), ``env_dt`` of simulated time.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.adapters.sb3 import FormationSB3VecEnv
from training.evaluation import base_policy
from training.learning import curriculum, lagrangian
from training.learning.run_checks import check_run_fields

DEFAULTS: dict[str, Any] = {
    "name": "run",
    "seed": 0,
    "env": {
        "scenario": "default",
        "scenario_overrides": {},
        "action_mode": "residual",
        "controller": "ppc",
        "num_envs": 64,
        "seed": 1_000_000,
        "base_policy": None,
    },
    "normalize": {"reward": True},
    "constraint": dict(lagrangian.DEFAULTS),
    "curriculum": copy.deepcopy(curriculum.DEFAULTS),
    "ppo": {
        "n_steps": 256,
        "batch_size": 4096,
        "n_epochs": 5,
        "learning_rate": 3.0e-4,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "target_kl": None,
        "use_sde": False,
        "sde_sample_freq": -1,
    },
    "policy": {
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "activation_fn": "tanh",
        "log_std_init": -1.0,
        "ortho_init": True,
        "zero_init_action_mean": True,
    },
    "train": {
        "total_timesteps": 1_000_000,
        "checkpoint_every": 100_000,
        "keep_checkpoints": None,
        "progress_bar": True,
        "device": "cpu",
        "torch_threads": 1,
        "log_interval": 1,
    },
}

_FREE_MAPPINGS = {"env.scenario_overrides", "policy.net_arch"}  # copied as given


def _merge_checked(
    base: Mapping[str, Any], new: Mapping[str, Any], path: str = ""
) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for key, val in new.items():
        where = f"{path}.{key}" if path else key
        if key not in base:
            raise ValueError(f"run config: unknown key {where!r}; allowed: {sorted(base)}")
        if isinstance(base[key], Mapping) and where not in _FREE_MAPPINGS:
            if not isinstance(val, Mapping):
                raise ValueError(f"run config: {where} must be a mapping; got {val!r}")
            out[key] = _merge_checked(base[key], val, where)
        else:
            out[key] = copy.deepcopy(val)
    return out


def resolve_run_config(data: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults + ``data`` with every key checked (unknown keys; each field's type and
    range, :func:`training.learning.run_checks.check_run_fields`: one ValueError line naming the
    dotted field and what it allows); returns a fresh plain dict."""
    cfg = _merge_checked(DEFAULTS, data or {})
    check_run_fields(cfg)  # every field's type and range (training/learning/run_checks.py)
    con = cfg["constraint"]
    if con["multiplier_init"] > con["multiplier_max"]:
        raise ValueError(
            f"constraint.multiplier_init must be <= constraint.multiplier_max "
            f"({con['multiplier_max']:g}); got {con['multiplier_init']:g}"
        )
    if con["cost_critic"] and not con["lagrangian"]:
        raise ValueError("constraint.cost_critic needs constraint.lagrangian: true")
    cfg["curriculum"]["stages"] = curriculum.check_curriculum(cfg["curriculum"])
    mode = cfg["env"]["action_mode"]
    env = cfg["env"]
    env["base_policy"] = base_policy.resolve(env["base_policy"])
    if env["base_policy"] is not None:
        if mode != "reference":
            raise ValueError(f"env.base_policy needs env.action_mode 'reference'; got {mode!r}")
        if env["controller"] != env["base_policy"]["controller"]:
            raise ValueError(
                f"env.controller {env['controller']!r} differs from the base "
                f"policy's {env['base_policy']['controller']!r}"
            )
        base_policy.interface_overrides(env["base_policy"], env["scenario_overrides"])
    return cfg


def load_run_config(path: str | Path) -> dict[str, Any]:
    """Read a YAML run config and resolve it against :data:`DEFAULTS`."""
    from formation_env import yamlio

    data = yamlio.load_file(path) or {}  # names the file; 1e-3 is a float
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a run config must be a mapping")
    return resolve_run_config(data)


def controller_of(cfg: Mapping[str, Any]) -> str | None:
    """The inner-loop controller name (None in torque mode)."""
    env = cfg["env"]
    return env["controller"] if env["action_mode"] != "torque" else None


def scenario_overrides(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted scenario overrides including ``action.mode``."""
    env = cfg["env"]
    base = base_policy.interface_overrides(env.get("base_policy"), env["scenario_overrides"])
    return {**base, **dict(env["scenario_overrides"]), "action.mode": env["action_mode"]}


def sidecar(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The evaluation sidecar ``<model>.json`` (read by
    :func:`training.evaluation.policies.read_model_metadata`)."""
    env = cfg["env"]
    overrides = {k: v for k, v in scenario_overrides(cfg).items() if k != "action.mode"}
    out = {
        "action_mode": env["action_mode"],
        "controller": controller_of(cfg),
        "scenario": env["scenario"],
        "scenario_overrides": overrides,
    }
    if env.get("base_policy") is not None:
        out["base_policy"] = copy.deepcopy(env["base_policy"])
    return out


def make_vec_env(cfg: Mapping[str, Any]):
    """The SB3 vec env of a run: one batched :class:`FormationSB3VecEnv` of
    ``num_envs`` formations x F followers (no Python loop over environments), wrapped in
    ``VecNormalize(norm_obs=False)`` when ``normalize.reward``."""
    env_cfg = cfg["env"]
    venv = TrainingVecEnv(
        env_cfg["scenario"],
        num_envs=int(env_cfg["num_envs"]),
        controller=controller_of(cfg),
        seed=int(env_cfg["seed"]),
        **scenario_overrides(cfg),
    )
    if cfg["constraint"]["lagrangian"]:
        if venv.config.reward.w_cost != 0.0:
            raise ValueError(
                "constraint.lagrangian prices the cost itself; the scenario's reward.w_cost "
                f"must be 0 (env.scenario_overrides), got {venv.config.reward.w_cost:g}"
            )
        venv.price = lagrangian.CostPrice(venv.num_envs, cfg["constraint"])
    stages = curriculum.check_curriculum(cfg["curriculum"], venv.config)
    if stages:  # the first episodes are stage 0's (training.learning.curriculum)
        total = int(cfg["train"]["total_timesteps"])
        venv.sim.set_episode_overrides(curriculum.stage_overrides(stages, 0, total))
    venv = base_policy.wrap(venv, env_cfg.get("base_policy"))
    if cfg["constraint"]["lagrangian"] and cfg["constraint"]["cost_critic"]:
        from training.learning import cost_critic

        cost_critic.attach(base_env(venv).price, int(venv.observation_space.shape[0]), cfg)
    if cfg["normalize"]["reward"]:
        from stable_baselines3.common.vec_env import VecNormalize

        return VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=cfg["ppo"]["gamma"])
    return venv


def base_env(venv):
    """The :class:`TrainingVecEnv` under any VecEnv wrappers."""
    while hasattr(venv, "venv"):
        venv = venv.venv
    return venv


class TrainingVecEnv(FormationSB3VecEnv):
    """:class:`FormationSB3VecEnv` whose episode seeds come only from the run config.

    SB3 calls ``env.seed(algorithm_seed)`` when it builds or loads a model; that would
    tie the training episodes to the PPO seed and, on resume, rewind them. Here
    ``seed()`` is a no-op; use :meth:`set_episode_seed` to change the base seed.

    :meth:`get_state` / :meth:`set_state` save and restore everything that evolves (the
    batched simulator with its inner controller, the seed counter, the running episode
    returns, the cost price of ``constraint.lagrangian``), so a resumed run continues the
    very same episodes.

    ``price`` (a :class:`training.learning.lagrangian.CostPrice`, or None): when set, the rewards
    are ``r - multiplier * cost`` (the env's infos keep the plain ``cost``).
    """

    price: lagrangian.CostPrice | None = None

    def step_wait(self):
        obs, rewards, dones, infos = super().step_wait()
        if self.price is not None:
            cost = np.fromiter((i["cost"] for i in infos), dtype=float, count=len(infos))
            rewards = self.price.penalise(rewards, cost, dones)
        return obs, rewards, dones, infos

    def seed(self, seed: int | None = None):
        return [None] * self.num_envs

    def set_episode_seed(self, seed: int) -> None:
        FormationSB3VecEnv.seed(self, seed)

    def get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """(JSON-able data, arrays): plain data, no pickled code
        (:mod:`formation_env.state_io`)."""
        from formation_env.state_io import sim_state

        meta, arrays = sim_state(self.sim)
        arrays = {
            **arrays,
            "episode_returns": self.episode_returns.copy(),
            "episode_lengths": self.episode_lengths.copy(),
        }
        meta = {"sim": meta, "base_seed": self._base_seed, "next_seed": self._next_seed}
        if self.price is not None:
            price_meta, price_arrays = self.price.get_state()
            meta["price"] = price_meta
            arrays.update(price_arrays)
        return meta, arrays

    def set_state(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        from formation_env.state_io import restore_sim_state

        restore_sim_state(self.sim, meta["sim"], arrays)
        self._base_seed = int(meta["base_seed"])
        self._next_seed = int(meta["next_seed"])
        self.episode_returns = np.array(arrays["episode_returns"], dtype=float)
        self.episode_lengths = np.array(arrays["episode_lengths"], dtype=np.int64)
        if self.price is not None:
            if "price" not in meta:
                raise ValueError("the checkpoint has no cost price (constraint.lagrangian)")
            self.price.set_state(meta["price"], arrays)


def zero_action_mean(model) -> None:
    """Set the action-mean layer of ``model``'s policy to exactly zero (weights and
    bias): the deterministic action is 0 for every observation, i.e. the pure inner loop."""
    import torch

    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()


def make_model(cfg: Mapping[str, Any], env, tensorboard_log: str | None = None):
    """A fresh SB3 PPO for ``env`` with every hyper-parameter from ``cfg``."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(int(cfg["train"]["torch_threads"]))
    pol = cfg["policy"]
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pol["activation_fn"]]
    policy_kwargs = {
        "net_arch": copy.deepcopy(pol["net_arch"]),
        "activation_fn": act,
        "log_std_init": float(pol["log_std_init"]),
        "ortho_init": bool(pol["ortho_init"]),
    }
    model = PPO(
        "MlpPolicy",
        env,
        policy_kwargs=policy_kwargs,
        seed=int(cfg["seed"]),
        device=cfg["train"]["device"],
        tensorboard_log=tensorboard_log,
        verbose=0,
        **copy.deepcopy(dict(cfg["ppo"])),
    )
    if pol["zero_init_action_mean"]:
        zero_action_mean(model)
    return model


__all__ = [
    "DEFAULTS",
    "TrainingVecEnv",
    "base_env",
    "controller_of",
    "load_run_config",
    "make_model",
    "make_vec_env",
    "resolve_run_config",
    "scenario_overrides",
    "sidecar",
    "zero_action_mean",
]
