"""TorchRL: a native batched ``EnvBase`` over the batched core, in the multi-agent layout of
TorchRL's ``VmasEnv`` (one agent group, the followers).

``formation_env.make(name, api="torchrl", num_envs=B, device="cpu")`` builds it; it needs
the ``integrations`` extra (torchrl, tensordict), imported only when this module is.

Layout (B environments, F followers, ``obs = sim.obs_size`` features; leaves only, at the
root and under ``"next"`` alike; the batch size is ``[B]``, the group's ``[B, F]``):

=====================================  ============  ========  =========================
key                                    shape         dtype     meaning
=====================================  ============  ========  =========================
``("follower", "observation")``        [B, F, obs]   float32   what each follower senses
                                                               (formation_env.observation)
``("follower", "action")``             [B, F, 2]     float32   wheel torques [right, left]
                                                               in [-1, 1] (normalised)
``("follower", "reward")``             [B, F, 1]     float32   per-follower reward
``("follower", "info", key)``          [B, F, 1]     float32,  the per-agent infos of the
                                       or [B, F, n]  bool,     info level (docs/infos.md):
                                                               float64 values as float32,
                                                               flags as bool, ``leader``
                                                               int64
``"state"``                            [B, F * obs]  float32   the centralised state: all
                                                               followers' observations,
                                                               concatenated (critics)
``"episode_seed"``                     [B, 1]        int64     seed of the running episode
``"done"``, ``"terminated"``,          [B, 1]        bool      at the root only, as
``"truncated"``                                                ``VmasEnv`` does
=====================================  ============  ========  =========================

Units: observations are the scaled features of :mod:`formation_env.observation` (within
+-OBS_LIMIT), rewards dimensionless, infos in m, rad, s and N m (docs/infos.md).

Rules shared with the other adapters (formation_env.adapters):

- actions: :func:`~formation_env.adapters.actions.check_action_array`, as the vector env:
  finite values outside [-1, 1] are clipped; NaN, inf or a wrong shape raise ValueError
  naming the follower and the environment, before anything of the environment changes;
- episode ends: ``sim.duration`` and ``max_episode_steps`` (adapters.common); an ended
  environment is reset by TorchRL (``"_reset"`` mask [B, 1] at the root: only the masked
  environments start a new episode, the others go on untouched). Stepping an ended
  environment without resetting it raises RuntimeError;
- seeds: :class:`~formation_env.adapters.common.EpisodeSeeds`, the vector env's rule:
  after ``set_seed(s)`` environment i's next episode is ``s + i`` and its later episodes
  take seeds from ``default_rng(s + i)``, so the same seed gives the same rollout, bit for
  bit, and the episodes the vector env runs after ``reset(seed=s)``. Without a seed each
  environment draws from a generator seeded by the OS;
- rendering: ``render_mode="rgb_array"``; ``render()`` draws environment 0 (H, W, 3) uint8.

TorchRL's partial steps (a ``"_step"`` mask, written by ``rollout(break_when_all_done=True)``)
are not supported: the batch steps together (RuntimeError).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from formation_env.adapters.actions import check_action_array
from formation_env.adapters.common import (
    EpisodeSeeds,
    check_num_envs,
    check_step_limit,
    scenario_config,
    start_episodes,
    truncate_at,
)
from formation_env.adapters.info import (
    SCALAR_KEYS,
    VECTOR_KEYS,
    info_keys,
    reset_arrays,
    robot_names,
    step_arrays,
)
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.observation_names import sim_observation_names
from formation_env.render import Renderer, check_render_mode

GROUP = "follower"
"""The agent group: every follower, one shared spec (TorchRL's MARL convention)."""
RENDER_MODES = ("rgb_array",)
DONE_KEYS = ("done", "terminated", "truncated")


def _info_dtype(key: str) -> tuple[np.dtype, torch.dtype]:
    """numpy and torch dtypes of an info key in the tensordict (module docstring)."""
    kind = SCALAR_KEYS.get(key, float)
    if kind is bool:
        return np.dtype(np.bool_), torch.bool
    if kind is int:
        return np.dtype(np.int64), torch.int64
    return np.dtype(np.float32), torch.float32


class FormationTorchRLEnv(EnvBase):
    """B formations stepped together by one :class:`FormationSim`, as a TorchRL env (layout
    and rules in the module docstring).

    Args:
        scenario: preset name, config file, dict or :class:`~formation_env.config.EnvConfig`.
        num_envs: B, an integer >= 1.
        controller: the inner loop of ``residual`` / ``reference`` mode (None: zero torque).
        device: where the tensordicts live (the physics runs in numpy on the CPU).
        render_mode: None or ``"rgb_array"``.
        info_level: ``"full"`` or ``"minimal"`` per-agent infos (docs/infos.md).
        max_episode_steps: an episode length in env steps besides ``sim.duration``.
        seed: if given, ``set_seed(seed)`` right away.
        **overrides: dotted config overrides, e.g. ``**{"sim.duration": 10.0}``.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(
        self,
        scenario: Any = "default",
        num_envs: int = 1,
        controller: Any = "ppc",
        device: Any = "cpu",
        render_mode: str | None = None,
        info_level: str = "full",
        max_episode_steps: int | None = None,
        seed: int | None = None,
        **overrides: Any,
    ) -> None:
        b = check_num_envs(num_envs)
        config = scenario_config(scenario, overrides)
        check_render_mode(render_mode, RENDER_MODES)
        keys = info_keys(info_level)
        max_steps = check_step_limit("max_episode_steps", max_episode_steps)
        super().__init__(device=device, batch_size=torch.Size([b]))
        self.config = config
        self.num_envs = b
        self.num_followers = config.num_followers
        self.info_keys = keys
        self.info_level = info_level
        self.max_steps = max_steps
        self.render_mode = render_mode
        self.sim = FormationSim(config, batch_size=b, controller=controller)
        self.observation_names = sim_observation_names(self.sim)
        """One name per feature of ``("follower", "observation")``'s last axis."""
        self.metadata = {
            **self.metadata,
            "render_fps": int(round(1.0 / config.sim.env_dt)),
            "robot_names": robot_names(self.num_followers),
        }
        self.episode_seeds = EpisodeSeeds(b)
        self._pending = np.full(b, -1, dtype=np.int64)  # set_seed: the next episode's seed
        self._ended = np.zeros(b, dtype=bool)  # episode over, waiting for its reset
        self._renderer: Renderer | None = None
        self._layout = {key: (_info_dtype(key)[0], self._info_shape(key)) for key in keys}
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _info_shape(self, key: str) -> tuple[int, int, int]:
        return (self.num_envs, self.num_followers, VECTOR_KEYS.get(key, 1))

    def _make_specs(self) -> None:
        b, f, n = self.num_envs, self.num_followers, self.sim.obs_size
        dev = self.device
        info = {}
        for key in self.info_keys:
            shape = self._info_shape(key)
            dtype = _info_dtype(key)[1]
            info[key] = (
                Categorical(2, shape, dtype=torch.bool, device=dev)
                if dtype is torch.bool
                else Unbounded(shape, dtype=dtype, device=dev)
            )
        group_obs = Composite(
            observation=Bounded(-OBS_LIMIT, OBS_LIMIT, (b, f, n), dtype=torch.float32, device=dev),
            info=Composite(info, shape=(b, f), device=dev),
            shape=(b, f),
            device=dev,
        )
        self.observation_spec = Composite(
            {
                GROUP: group_obs,
                "state": Bounded(
                    -OBS_LIMIT, OBS_LIMIT, (b, f * n), dtype=torch.float32, device=dev
                ),
                "episode_seed": Unbounded((b, 1), dtype=torch.int64, device=dev),
            },
            shape=(b,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    action=Bounded(-1.0, 1.0, (b, f, 2), dtype=torch.float32, device=dev),
                    shape=(b, f),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    reward=Unbounded((b, f, 1), dtype=torch.float32, device=dev),
                    shape=(b, f),
                    device=dev,
                )
            },
            shape=(b,),
            device=dev,
        )
        self.done_spec = Composite(
            {k: Categorical(2, (b, 1), dtype=torch.bool, device=dev) for k in DONE_KEYS},
            shape=(b,),
            device=dev,
        )

    # ------------------------------------------------------------------ tensors
    def _infos(self, arrays: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Info arrays (B, F) or (B, F, n) -> tensors of the spec (fresh memory: the
        simulator writes some of its arrays in place later)."""
        out = {}
        for key, val in arrays.items():
            dtype, shape = self._layout[key]
            out[key] = torch.from_numpy(np.array(val, dtype=dtype).reshape(shape))
        return out

    def _output(
        self,
        obs: np.ndarray,
        arrays: dict[str, np.ndarray],
        done: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        reward: np.ndarray | None = None,
    ) -> TensorDictBase:
        """The tensordict of a reset (``reward`` None) or a step: obs (B, F, obs) float32,
        flags (B,) bool, reward (B, F)."""
        b, f = self.num_envs, self.num_followers
        group: dict[str, Any] = {
            "observation": torch.from_numpy(obs),
            "info": TensorDict(self._infos(arrays), batch_size=(b, f)),
        }
        if reward is not None:
            group["reward"] = torch.from_numpy(reward.astype(np.float32).reshape(b, f, 1))
        seeds = np.array(self.sim.require_state().episode.seeds, dtype=np.int64)
        return TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(b, f)),
                "state": torch.from_numpy(obs.reshape(b, -1).copy()),
                "episode_seed": torch.from_numpy(seeds.reshape(b, 1)),
                "done": torch.from_numpy(done.reshape(b, 1).copy()),
                "terminated": torch.from_numpy(terminated.reshape(b, 1).copy()),
                "truncated": torch.from_numpy(truncated.reshape(b, 1).copy()),
            },
            batch_size=(b,),
            device=self.device,
        )

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        """``set_seed(s)``: the next episode of environment i is ``s + i``; None changes
        nothing. A bad seed raises the vector env's ValueError and changes nothing."""
        if seed is None:
            return
        self._pending[:] = self.episode_seeds.seed(seed)

    def _next_seeds(self, mask: np.ndarray) -> np.ndarray:
        """(B,) episode seeds of the environments in ``mask`` (others -1): the seeds
        ``set_seed`` set, else the next of each environment's generator."""
        seeds = np.full(self.num_envs, -1, dtype=np.int64)
        given = mask & (self._pending >= 0)
        seeds[given] = self._pending[given]
        seeds[mask & ~given] = self.episode_seeds.draw(mask & ~given)
        self._pending[mask] = -1
        return seeds

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        """New episodes where ``tensordict["_reset"]`` ([B, 1] bool) is True (everywhere
        without it); returns every environment's values (TorchRL keeps the old ones of the
        environments not reset)."""
        b = self.num_envs
        mask = np.ones(b, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(b).cpu().numpy().astype(bool)
        if self.sim.state is None and not mask.all():
            raise RuntimeError(
                "the first reset must reset every environment (a '_reset' mask all True, or none)"
            )
        if mask.any():
            seeds = self._next_seeds(mask)
            start_episodes(self.sim, seeds[mask], mask=None if mask.all() else mask)
            self._ended &= ~mask
            if self._renderer is not None and mask[0]:
                self._renderer.reset()
        obs = self.sim.observation()
        # the environments not reset keep their values (TorchRL merges by the mask)
        done = self._ended.copy()
        return self._output(obs, reset_arrays(self.sim, self.info_keys), done, done, done)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        """One env step of every environment with ``("follower", "action")`` [B, F, 2]
        (the action rule of the module docstring); returns the "next" values."""
        b, f = self.num_envs, self.num_followers
        partial = tensordict.get("_step", None)
        if partial is not None and not bool(partial.all()):
            raise RuntimeError(
                "partial steps ('_step' mask) are not supported: the batch "
                "steps together; reset ended environments ('_reset') instead "
                "(rollout(break_when_any_done=False) does)"
            )
        action = tensordict.get((GROUP, "action"))
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu().numpy()
        a = check_action_array(action, (b, f, 2), lambda i: f"follower_{i % f} of env {i // f}")
        if self._ended.any():
            raise RuntimeError(
                f"environments {np.flatnonzero(self._ended).tolist()} are done; "
                "reset them (a '_reset' mask) before stepping"
            )
        out = self.sim.step(a, checked=True)
        term = out.terminated.copy()
        trunc = truncate_at(self.max_steps, self.sim.require_state().steps, out.truncated)
        self._ended = term | trunc
        arrays = step_arrays(self.sim, out, self.info_keys)
        return self._output(out.observation, arrays, self._ended, term, trunc, out.reward)

    # ------------------------------------------------------------------ extras
    def render(self) -> np.ndarray | None:
        """``rgb_array``: the frame (H, W, 3) uint8 of environment 0; None without a
        render mode."""
        if self.render_mode is None:
            return None
        if self.sim.state is None:
            raise RuntimeError("call reset() before render()")
        if self._renderer is None:
            self._renderer = Renderer(self.config)
        return self._renderer.draw(self.sim, index=0)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(scenario={self.config.name!r}, num_envs={self.num_envs}, "
            f"num_followers={self.num_followers}, device={self.device})"
        )


__all__ = ["DONE_KEYS", "GROUP", "RENDER_MODES", "FormationTorchRLEnv"]
