"""Stable-Baselines3 VecEnv with parameter sharing: B environments x F followers as
B * F sub-environments, all stepped by one batched core.

Sub-environment ``b * F + k`` is follower k of environment b. When an environment ends,
all its followers are done together; it is reset in the same step (SB3 convention:
``infos[i]["terminal_observation"]`` holds the last observation and
``infos[i]["TimeLimit.truncated"]`` marks truncation). At that step every follower's info
also holds ``infos[i]["episode"] = {"r": return, "l": length}``, as SB3's ``VecMonitor``
reports it for each sub-environment: ``r`` the sum of that follower's rewards over the
episode (float), ``l`` its length in env steps (int). Requires the ``train`` extra.

Rendering (``render_mode="rgb_array"``): :meth:`FormationSB3VecEnv.get_images` gives one
(H, W, 3) uint8 frame per sub-environment (the followers of one environment share its
frame) and :meth:`~FormationSB3VecEnv.render` tiles one frame per environment, as SB3 tiles
a ``DummyVecEnv``'s, so ``VecVideoRecorder`` records it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, tile_images

from formation_env.adapters.actions import check_action_array
from formation_env.adapters.common import (
    check_episode_statistics,
    check_num_envs,
    check_seed,
    scenario_config,
    start_episodes,
)
from formation_env.adapters.info import robot_names
from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.observation_names import sim_observation_names
from formation_env.render import Renderer, check_render_mode

RENDER_MODES = ("rgb_array",)


class FormationSB3VecEnv(VecEnv):
    """Parameter-shared followers for SB3 (see module docstring).

    Args:
        scenario: preset name, config file, dict or :class:`EnvConfig`.
        num_envs: B, the number of environments (an integer >= 1); the VecEnv has
            ``B * F`` sub-environments.
        controller: inner loop of ``residual`` / ``reference`` mode (None: zero torque).
        seed: base of the episode seeds, an integer in [0, 2**63 - 1].
        render_mode: None or ``"rgb_array"``.
        episode_statistics: ``infos[i]["episode"]`` at episode ends (module docstring).
        **overrides: dotted config overrides, e.g. ``**{"sim.duration": 10.0}``.

    Episode seeds: environment b's first episode uses ``seed + b``; later episodes take
    ``seed + B, seed + B + 1, ...`` in the order they start.
    """

    def __init__(
        self,
        scenario: str | EnvConfig | dict = "default",
        num_envs: int = 8,
        controller: Any = "ppc",
        seed: int = 0,
        render_mode: str | None = None,
        episode_statistics: bool = True,
        **overrides: Any,
    ) -> None:
        num_envs = check_num_envs(num_envs)
        seed = check_seed("seed", seed)
        self.episode_statistics = check_episode_statistics(episode_statistics)
        check_render_mode(render_mode, RENDER_MODES)
        cfg = scenario_config(scenario, overrides)
        self.config = cfg
        self.sim = FormationSim(cfg, batch_size=num_envs, controller=controller)
        self.num_batch = num_envs
        self.num_followers = cfg.num_followers
        self.observation_names = sim_observation_names(self.sim)
        obs_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (self.sim.obs_size,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.render_mode = render_mode  # read by VecEnv.__init__ (through get_attr)
        self._renderers: list[Renderer] | None = None
        super().__init__(self.num_batch * self.num_followers, obs_space, act_space)
        metadata: dict[str, Any] = {
            **self.metadata,
            "render_fps": int(round(1.0 / cfg.sim.env_dt)),
            "robot_names": robot_names(cfg.num_followers),
        }
        self.metadata = metadata  # type: ignore[assignment]  # SB3 types it list-valued
        self._base_seed = seed
        self._next_seed = self._base_seed
        self._actions: np.ndarray | None = None
        self._returns = np.zeros((self.num_batch, self.num_followers))
        self.episode_lengths = np.zeros(self.num_batch, dtype=np.int64)

    @property
    def episode_returns(self) -> np.ndarray:
        """(B, F) float64: each follower's return so far in the running episode."""
        return self._returns

    @episode_returns.setter
    def episode_returns(self, value: Any) -> None:
        """(B, F), or (B,) (the per-environment mean return that older checkpoints hold:
        every follower of environment b then continues from that mean)."""
        arr = np.array(value, dtype=np.float64)
        if arr.shape == (self.num_batch,):
            arr = np.repeat(arr[:, None], self.num_followers, axis=1)
        if arr.shape != (self.num_batch, self.num_followers):
            raise ValueError(
                f"episode_returns must have shape ({self.num_batch}, "
                f"{self.num_followers}) or ({self.num_batch},); got {arr.shape}"
            )
        self._returns = arr

    def _take_seeds(self, n: int) -> np.ndarray:
        seeds = self._next_seed + np.arange(n)
        self._next_seed += n
        return seeds

    def seed(self, seed: int | None = None) -> Sequence[None]:
        """Set the base of the episode seeds (an integer >= 0; None changes nothing); the
        next :meth:`reset` starts from it."""
        if seed is not None:
            self._base_seed = check_seed("seed", seed)
            self._next_seed = self._base_seed
        return [None] * self.num_envs

    def reset(self) -> np.ndarray:
        self._next_seed = self._base_seed
        obs = start_episodes(self.sim, self._take_seeds(self.num_batch))
        self._returns[:] = 0.0
        self.episode_lengths[:] = 0
        if self._renderers is not None:
            for r in self._renderers:
                r.reset()
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        """Actions (B * F, 2): finite values clipped to [-1, 1], NaN/inf and non-numeric
        values rejected naming the sub-env (:mod:`formation_env.adapters.actions`)."""
        f = self.num_followers
        a = check_action_array(
            actions, (self.num_envs, 2), lambda i: f"sub-env {i} (follower_{i % f} of env {i // f})"
        )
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
        self._returns += out.reward
        self.episode_lengths += 1
        infos: list[dict[str, Any]] = [{"cost": float(c)} for c in out.cost.reshape(-1)]
        if done_env.any():
            returns = self._returns.tolist()
            for b in np.flatnonzero(done_env):
                length = int(self.episode_lengths[b])
                for k in range(f):
                    i = b * f + k
                    infos[i]["terminal_observation"] = obs[i].copy()
                    infos[i]["TimeLimit.truncated"] = bool(out.truncated[b])
                    if self.episode_statistics:
                        infos[i]["episode"] = {"r": returns[b][k], "l": length}
            self._returns[done_env] = 0.0
            self.episode_lengths[done_env] = 0
            new = start_episodes(self.sim, self._take_seeds(int(done_env.sum())), mask=done_env)
            obs = obs.reshape(self.num_batch, f, -1)
            obs[done_env] = new[done_env]
            obs = obs.reshape(self.num_envs, -1)
            if self._renderers is not None:
                for b in np.flatnonzero(done_env):
                    self._renderers[b].reset()
        dones = np.repeat(done_env, f)
        return obs, rewards, dones, infos

    # ------------------------------------------------------------------ rendering
    def formation_images(self) -> list[np.ndarray]:
        """One (H, W, 3) uint8 frame per environment (B of them); RuntimeError before
        :meth:`reset`, ValueError without ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            raise ValueError(
                "this VecEnv was built without render_mode; pass "
                "render_mode='rgb_array' to get frames"
            )
        if self.sim.state is None:
            raise RuntimeError("call reset() before rendering")
        if self._renderers is None:
            self._renderers = [Renderer(self.config) for _ in range(self.num_batch)]
        frames = [r.draw(self.sim, index=b) for b, r in enumerate(self._renderers)]
        return [img for img in frames if img is not None]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per sub-environment (B * F): follower k of environment b gets
        environment b's frame (the same array); None for each without a render mode."""
        if self.render_mode is None:
            return [None] * self.num_envs
        frames = self.formation_images()
        return [frames[i // self.num_followers] for i in range(self.num_envs)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """``rgb_array``: the frames of the B environments tiled into one (H', W', 3) uint8
        image (environment 0's frame itself when B = 1); None, with SB3's warning, without a
        render mode or for another mode."""
        if (mode or self.render_mode) != "rgb_array" or self.render_mode != "rgb_array":
            return super().render(mode)
        return tile_images(self.formation_images())

    def close(self) -> None:
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None

    # ------------------------------------------------------------------ VecEnv API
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


__all__ = ["RENDER_MODES", "FormationSB3VecEnv"]
