"""Gymnasium adapters: a centralised single env and a batched VectorEnv.

``FormationTrackingEnv``: one environment, all followers at once: observation (F * obs,),
action (F * 2,) in [-1, 1], reward = mean follower reward, ``info["cost"]`` = total cost
(Safety-Gymnasium style), per-agent infos in ``info["agents"]``.

``FormationVectorEnv``: ``gymnasium.make_vec(..., num_envs=B)`` backed by the batched core
(no Python loop over environments in the step); same-step autoreset, the last
observation of a finished episode in ``info["final_obs"]`` with mask ``info["_final_obs"]``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from formation_env.adapters.info import reset_infos, step_infos
from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.presets import resolve
from formation_env.render import close_renderer, render_single


def _config(scenario: Any, overrides: dict[str, Any]) -> EnvConfig:
    cfg = resolve(scenario)
    return cfg.replace(**overrides) if overrides else cfg


class FormationTrackingEnv(gym.Env):
    """Centralised view of all followers of one environment (see module docstring)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(self, scenario: Any = "default", controller: Any = "ppc",
                 render_mode: str | None = None, **overrides: Any) -> None:
        self.config = _config(scenario, overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None; got {render_mode!r}")
        self.render_mode = render_mode
        self.sim = FormationSim(self.config, batch_size=1, controller=controller)
        f = self.config.num_followers
        self.observation_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (f * self.sim.obs_size,),
                                            np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (f * 2,), np.float32)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.config.sim.env_dt))}
        self._renderer = None
        self._running = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        if options and "episode_seed" in options:
            episode_seed = int(options["episode_seed"])
        obs = self.sim.reset(np.array([episode_seed]))
        self._running = True
        if self._renderer is not None:
            self._renderer.reset()
        return obs[0].reshape(-1), {"agents": reset_infos(self.sim), "episode_seed": episode_seed}

    def step(self, action):
        if not self._running:
            raise RuntimeError("call reset() before step(): no episode is running")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}; got {a.shape}")
        out = self.sim.step(a.reshape(1, -1, 2))
        term, trunc = bool(out.terminated[0]), bool(out.truncated[0])
        self._running = not (term or trunc)
        info = {"agents": step_infos(self.sim, out), "cost": float(out.cost[0].sum()),
                "algebraic_connectivity": float(out.algebraic_connectivity[0])}
        if self.render_mode == "human":
            self.render()
        return out.observation[0].reshape(-1), float(out.reward[0].mean()), term, trunc, info

    def render(self):
        return render_single(self)

    def close(self) -> None:
        close_renderer(self)


class FormationVectorEnv(VectorEnv):
    """B centralised environments stepped by one batched core (see module docstring)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, scenario: Any = "default", controller: Any = "ppc",
                 **overrides: Any) -> None:
        overrides.pop("render_mode", None)
        self.config = _config(scenario, overrides)
        self.num_envs = int(num_envs)
        self.sim = FormationSim(self.config, batch_size=self.num_envs, controller=controller)
        f = self.config.num_followers
        self.single_observation_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT,
                                                   (f * self.sim.obs_size,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (f * 2,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                              self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._seed_rng = np.random.default_rng()
        self.render_mode = None

    def _next_seeds(self, n: int) -> np.ndarray:
        return self._seed_rng.integers(0, 2**31 - 1, size=n)

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if seed is None:
            seeds = self._next_seeds(self.num_envs)
        elif isinstance(seed, (int, np.integer)):
            self._seed_rng = np.random.default_rng(int(seed))
            seeds = int(seed) + np.arange(self.num_envs)
        else:
            seeds = np.asarray(seed, dtype=np.int64).reshape(-1)
            self._seed_rng = np.random.default_rng(seeds.tolist())
        obs = self.sim.reset(seeds)
        return obs.reshape(self.num_envs, -1), {"episode_seed": np.asarray(seeds)}

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape}; got {a.shape}")
        a = a.reshape(self.num_envs, -1, 2)
        out = self.sim.step(a)
        obs = out.observation.reshape(self.num_envs, -1)
        done = out.terminated | out.truncated
        info: dict[str, Any] = {"cost": out.cost.sum(axis=1).astype(float),
                                "algebraic_connectivity": out.algebraic_connectivity}
        if done.any():
            info["final_obs"] = np.where(done[:, None], obs, 0.0).astype(np.float32)
            info["_final_obs"] = done.copy()
            new = self.sim.reset(self._next_seeds(int(done.sum())), mask=done)
            obs = np.where(done[:, None], new.reshape(self.num_envs, -1), obs)
        return (obs, out.reward.mean(axis=1), out.terminated.copy(), out.truncated.copy(), info)
