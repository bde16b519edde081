"""Stable-Baselines3 VecEnv with parameter sharing: B environments x F followers as
B * F sub-environments, all stepped by one batched core.

Sub-environment ``b * F + k`` is follower k of environment b. When an environment ends,
all its followers are done together; it is reset in the same step (SB3 convention:
``infos[i]["terminal_observation"]`` holds the last observation and
``infos[i]["TimeLimit.truncated"]`` marks truncation). Requires the ``train`` extra.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from formation_env.adapters.actions import check_action_array
from formation_env.adapters.common import start_episodes
from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.presets import resolve


class FormationSB3VecEnv(VecEnv):
    """Parameter-shared followers for SB3 (see module docstring).

    Episode seeds: environment b's first episode uses ``seed + b``; later episodes take
    ``seed + B, seed + B + 1, ...`` in the order they start.
    """

    def __init__(self, scenario: str | EnvConfig | dict = "default", num_envs: int = 8,
                 controller: Any = "ppc", seed: int = 0, **overrides: Any) -> None:
        cfg = resolve(scenario)
        if overrides:
            cfg = cfg.replace(**overrides)
        self.config = cfg
        self.sim = FormationSim(cfg, batch_size=num_envs, controller=controller)
        self.num_batch = int(num_envs)
        self.num_followers = cfg.num_followers
        obs_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (self.sim.obs_size,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.render_mode = None
        super().__init__(self.num_batch * self.num_followers, obs_space, act_space)
        self._base_seed = int(seed)
        self._next_seed = self._base_seed
        self._actions: np.ndarray | None = None
        self.episode_returns = np.zeros(self.num_batch)
        self.episode_lengths = np.zeros(self.num_batch, dtype=np.int64)

    def _take_seeds(self, n: int) -> np.ndarray:
        seeds = self._next_seed + np.arange(n)
        self._next_seed += n
        return seeds

    def seed(self, seed: int | None = None) -> Sequence[None]:
        if seed is not None:
            self._base_seed = int(seed)
            self._next_seed = int(seed)
        return [None] * self.num_envs

    def reset(self) -> np.ndarray:
        self._next_seed = self._base_seed
        obs = start_episodes(self.sim, self._take_seeds(self.num_batch))
        self.episode_returns[:] = 0.0
        self.episode_lengths[:] = 0
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        """Actions (B * F, 2): finite values clipped to [-1, 1], NaN/inf and non-numeric
        values rejected naming the sub-env (:mod:`formation_env.adapters.actions`)."""
        f = self.num_followers
        a = check_action_array(actions, (self.num_envs, 2),
                               lambda i: f"sub-env {i} (follower_{i % f} of env {i // f})")
        self._actions = a.reshape(self.num_batch, f, 2)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async must be called before step_wait")
        out = self.sim.step(self._actions, checked=True)
        self._actions = None
        f = self.num_followers
        obs = out.observation.reshape(self.num_envs, -1)
        rewards = out.reward.reshape(-1).astype(np.float32)
        done_env = out.terminated | out.truncated
        self.episode_returns += out.reward.mean(axis=1)
        self.episode_lengths += 1
        infos: list[dict[str, Any]] = [{"cost": float(c)} for c in out.cost.reshape(-1)]
        if done_env.any():
            for b in np.flatnonzero(done_env):
                for k in range(f):
                    i = b * f + k
                    infos[i]["terminal_observation"] = obs[i].copy()
                    infos[i]["TimeLimit.truncated"] = bool(out.truncated[b])
                infos[b * f]["episode"] = {"r": float(self.episode_returns[b]),
                                           "l": int(self.episode_lengths[b])}
            self.episode_returns[done_env] = 0.0
            self.episode_lengths[done_env] = 0
            new = start_episodes(self.sim, self._take_seeds(int(done_env.sum())), mask=done_env)
            obs = obs.reshape(self.num_batch, f, -1)
            obs[done_env] = new[done_env]
            obs = obs.reshape(self.num_envs, -1)
        dones = np.repeat(done_env, f)
        return obs, rewards, dones, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        raise AttributeError(f"FormationSB3VecEnv has no per-sub-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)
