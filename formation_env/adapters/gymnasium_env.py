"""Gymnasium adapters: a centralised single env and a batched VectorEnv.

``FormationTrackingEnv``: one environment, all followers at once: observation (F * obs,),
action (F * 2,) in [-1, 1], reward = mean follower reward, ``info["cost"]`` = total cost
(Safety-Gymnasium style), per-agent infos in ``info["agents"]`` (docs/infos.md).
``observation_format="dict"``: the observation is a ``spaces.Dict`` of named groups
instead, ``{group: (F, n_group)}`` (:mod:`formation_env.adapters.observation_dict`).

``FormationVectorEnv``: ``gymnasium.make_vec(..., num_envs=B,
vectorization_mode="vector_entry_point")`` backed by the batched core (no Python loop
over environments in the step). It autoresets like Gymnasium's sync and async vector
envs (``AutoresetMode.NEXT_STEP``): the step that ends an episode returns its last
observation; the next step ignores that environment's action and returns the first
observation of a new episode, reward 0, ``terminated`` and ``truncated`` False, and the
reset's info. Step by step it gives what ``SyncVectorEnv`` over ``FormationTrackingEnv``
gives for the same id, seeds and actions (observations, rewards, flags, infos and the
episode seeds of later episodes).

``autoreset_mode=AutoresetMode.SAME_STEP`` (or ``"SameStep"``): the step that ends an
episode starts the next one at once and returns its first observation, with the ended
episode's last observation in ``info["final_obs"]`` (an object array (B,): None, or the
(F * obs,) float32 observation where ``info["_final_obs"]`` is True) and that step's info
in ``info["final_info"]`` (the vector layout, masked by ``info["_final_info"]``; the
per-follower episode statistics are there); reward, ``terminated`` and ``truncated`` are
the ended episode's. As ``SyncVectorEnv(..., autoreset_mode=SAME_STEP)``. The mode is in
``metadata["autoreset_mode"]`` and ``autoreset_mode``. ``agent_infos=False`` leaves the
per-agent dicts (``info["agents"]``) out: the infos are then flat (B,) arrays of the
environment-level keys, as TorchRL's ``GymWrapper`` reads them (it cannot take nested
dicts).

Both follow the action rule of :mod:`formation_env.adapters.actions` and take the episode
length in steps as ``max_episode_steps`` (:mod:`formation_env.adapters.common`).

Episode statistics, per follower: at the step that ends an episode,
``info["agents"][agent]["episode"] = {"r": return, "l": length}`` (the follower's summed
reward, float, and the length in env steps, int; ``episode_statistics=False`` leaves them
out) whenever the env itself ends the episode: a termination, ``sim.duration`` or its own
``max_episode_steps``. A ``TimeLimit`` put around the single env by ``gymnasium.make(...,
max_episode_steps=N)`` cuts episodes where the env cannot see it, so there are none at
such a cut; ``formation_env.make(..., api="gymnasium", max_episode_steps=N)`` gives the
env the same limit as its ``TimeLimit`` (both truncate at the same step), so its infos
have them. The vector env (which takes ``max_episode_steps`` itself) always has them and
lays them out as ``SyncVectorEnv`` does (arrays over the environments with ``_episode``,
``_r`` and ``_l`` masks, True where an episode ended). The environment-level
``info["episode"]`` is left to Gymnasium's ``RecordEpisodeStatistics`` (which refuses an
info that already has it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from formation_env.adapters.actions import check_action_array
from formation_env.adapters.common import (
    SEED_HIGH,
    EpisodeSeeds,
    check_autoreset_mode,
    check_episode_statistics,
    check_flag,
    check_num_envs,
    check_observation_format,
    check_options,
    check_seed,
    check_step_limit,
    episode_stats,
    scenario_config,
    start_episodes,
    truncate_at,
)
from formation_env.adapters.info import (
    ENV_LEVEL_KEYS,
    agent_infos,
    agent_names,
    info_keys,
    only_where,
    reset_arrays,
    robot_names,
    select,
    step_arrays,
    vector_infos,
)
from formation_env.adapters.observation_dict import dict_observation, dict_space
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.observation_names import observation_groups, sim_observation_names
from formation_env.render import (
    Renderer,
    check_render_mode,
    close_renderer,
    render_single,
    usable_render_modes,
)


def _env_level(arrays: dict[str, np.ndarray], seeds: np.ndarray) -> dict[str, np.ndarray]:
    """Environment-level info values (B,): total cost, lambda_2 (full level), diverged and
    the episode seed."""
    top = {"cost": arrays["cost"].sum(axis=1).astype(np.float64)}
    if "algebraic_connectivity" in arrays:
        top["algebraic_connectivity"] = np.asarray(
            arrays["algebraic_connectivity"][:, 0], dtype=np.float64
        )
    top["diverged"] = np.asarray(arrays["diverged"][:, 0], dtype=np.bool_)
    top["episode_seed"] = np.array(seeds, dtype=np.int64)  # a copy: not the state's array
    return top


def add_vector_episode_stats(
    info: dict[str, Any], ended: np.ndarray, returns: np.ndarray, lengths: np.ndarray
) -> None:
    """Put the per-follower episode statistics of the environments in ``ended`` (B,) into
    the vector info, in ``SyncVectorEnv``'s layout: ``info["agents"][agent]["episode"] =
    {"r": (B,) float64, "_r": mask, "l": (B,) int64, "_l": mask}`` beside
    ``info["agents"][agent]["_episode"]`` (zeros and False where no episode ended);
    ``returns`` (B, F) [reward units], ``lengths`` (B,) env steps."""
    mask = np.asarray(ended, dtype=np.bool_)
    agents = info["agents"]
    for k, name in enumerate(agent_names(returns.shape[1])):
        r = np.where(mask, returns[:, k], 0.0).astype(np.float64)
        length = np.where(mask, lengths, 0).astype(np.int64)
        agents[name]["episode"] = {"r": r, "_r": mask.copy(), "l": length, "_l": mask.copy()}
        agents[name]["_episode"] = mask.copy()


class FormationTrackingEnv(gym.Env):
    """Centralised view of all followers of one environment (see module docstring).

    ``info_level``: ``"full"`` or ``"minimal"`` per-agent infos; ``max_episode_steps``: an
    episode length in env steps besides ``sim.duration`` (``gymnasium.make(...,
    max_episode_steps=N)`` applies Gymnasium's own ``TimeLimit`` instead, to the same
    effect); ``episode_statistics``: the per-follower episode statistics at episode ends
    (module docstring); ``observation_format``: ``"flat"`` (F * obs,) or ``"dict"``
    ``{group: (F, n_group)}`` float32 (:attr:`observation_groups`).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        scenario: Any = "default",
        controller: Any = "ppc",
        render_mode: str | None = None,
        info_level: str = "full",
        max_episode_steps: int | None = None,
        episode_statistics: bool = True,
        observation_format: str = "flat",
        **overrides: Any,
    ) -> None:
        self.config = scenario_config(scenario, overrides)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.observation_format = check_observation_format(observation_format)
        self.info_keys = info_keys(info_level)
        self.max_steps = check_step_limit("max_episode_steps", max_episode_steps)
        self.episode_statistics = check_episode_statistics(episode_statistics)
        self.render_mode = render_mode
        self.sim = FormationSim(self.config, batch_size=1, controller=controller)
        self.observation_names = sim_observation_names(self.sim)
        """One name per feature of one follower's block of the observation
        (:mod:`formation_env.observation_names`; the observation is F such blocks)."""
        self.observation_groups = observation_groups(self.observation_names)
        """Group -> slice of a follower's block (the keys of the dict observation)."""
        f = self.config.num_followers
        self.observation_space = spaces.Box(
            -OBS_LIMIT, OBS_LIMIT, (f * self.sim.obs_size,), np.float32
        )
        if self.observation_format == "dict":
            self.observation_space = dict_space(
                spaces.Box(-OBS_LIMIT, OBS_LIMIT, (f, self.sim.obs_size), np.float32),
                self.observation_groups,
            )
        self.action_space = spaces.Box(-1.0, 1.0, (f * 2,), np.float32)
        self.metadata = {
            **self.metadata,
            "render_fps": int(round(1.0 / self.config.sim.env_dt)),
            "render_modes": usable_render_modes(self.metadata["render_modes"]),
            "robot_names": robot_names(f),
        }
        self._renderer = None
        self._running = False
        self._returns = np.zeros(f)  # (F,) each follower's return so far
        self._length = 0  # env steps of the running episode

    def _observation(self, obs: np.ndarray) -> Any:
        """The observation of ``obs`` (F, obs) float32 in :attr:`observation_format`."""
        if self.observation_format == "dict":
            return dict_observation(obs, self.observation_groups)
        return obs.reshape(-1)

    def _info(self, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        top = _env_level(arrays, self.sim.require_state().episode.seeds)
        return {"agents": agent_infos(arrays), **{k: v[0].item() for k, v in top.items()}}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = check_options(options)
        if seed is not None:
            seed = check_seed("seed", seed)
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, SEED_HIGH)) if seed is None else seed
        episode_seed = opts.get("episode_seed", episode_seed)
        self._running = False  # until the new episode has started
        obs = start_episodes(self.sim, np.array([episode_seed]))
        self._returns[:] = 0.0
        self._length = 0
        self._running = True
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return self._observation(obs[0]), self._info(reset_arrays(self.sim, self.info_keys))

    def step(self, action):
        if not self._running:
            raise RuntimeError("call reset() before step(): no episode is running")
        f = self.config.num_followers
        a = check_action_array(action, self.action_space.shape, lambda i: f"follower_{i}")
        out = self.sim.step(a.reshape(1, f, 2), checked=True)
        term = bool(out.terminated[0])
        trunc = bool(truncate_at(self.max_steps, self.sim.require_state().steps, out.truncated)[0])
        self._running = not (term or trunc)
        info = self._info(step_arrays(self.sim, out, self.info_keys))
        self._returns += out.reward[0]
        self._length += 1
        if self.episode_statistics and (term or trunc):
            for name, stats in zip(
                info["agents"], episode_stats(self._returns, self._length), strict=True
            ):
                info["agents"][name]["episode"] = stats
        if self.render_mode == "human":
            self.render()
        return self._observation(out.observation[0]), float(out.reward[0].mean()), term, trunc, info

    def render(self):
        return render_single(self)

    def close(self) -> None:
        close_renderer(self)


class FormationVectorEnv(VectorEnv):
    """B centralised environments stepped by one batched core (see module docstring).

    ``autoreset_mode``: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (or their
    values ``"NextStep"``, ``"SameStep"``); ``agent_infos``: False leaves the per-agent
    info dicts out (module docstring); the other arguments as
    :class:`FormationTrackingEnv`'s.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = "default",
        controller: Any = "ppc",
        render_mode: str | None = None,
        info_level: str = "full",
        max_episode_steps: int | None = None,
        episode_statistics: bool = True,
        autoreset_mode: Any = AutoresetMode.NEXT_STEP,
        agent_infos: bool = True,
        **overrides: Any,
    ) -> None:
        # first: gymnasium's __del__ closes an env whose constructor raised below
        self._renderers: list[Renderer] | None = None
        num_envs = check_num_envs(num_envs)
        self.autoreset_mode = check_autoreset_mode(autoreset_mode)
        """What this env does when an episode ends (module docstring), as in
        ``metadata["autoreset_mode"]``: Gymnasium's convention, read by its wrappers and
        by TorchRL's ``GymWrapper``."""
        self.agent_infos = check_flag("agent_infos", agent_infos)
        self.config = scenario_config(scenario, overrides)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.info_keys = info_keys(info_level)
        if not self.agent_infos:  # only what the environment-level keys are made of
            self.info_keys = tuple(k for k in self.info_keys if k in ENV_LEVEL_KEYS)
        self.max_steps = check_step_limit("max_episode_steps", max_episode_steps)
        self.episode_statistics = check_episode_statistics(episode_statistics)
        self.num_envs = int(num_envs)
        self.sim = FormationSim(self.config, batch_size=self.num_envs, controller=controller)
        self.observation_names = sim_observation_names(self.sim)
        """One name per feature of one follower's block of an environment's observation."""
        f = self.config.num_followers
        self.single_observation_space = spaces.Box(
            -OBS_LIMIT, OBS_LIMIT, (f * self.sim.obs_size,), np.float32
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (f * 2,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {
            **self.metadata,
            "render_fps": int(round(1.0 / self.config.sim.env_dt)),
            "robot_names": robot_names(f),
            "autoreset_mode": self.autoreset_mode,
        }
        self.render_mode = render_mode
        self._seeds = EpisodeSeeds(self.num_envs)  # the episode seeds of each environment
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._running = False
        self._returns = np.zeros((self.num_envs, f))  # (B, F) returns so far
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)  # (B,) env steps so far

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        opts = check_options(options)
        seeds = self._seeds.seed(seed)  # a rejected seed changes nothing
        if "episode_seed" in opts:
            seeds = np.full(self.num_envs, opts["episode_seed"], dtype=np.int64)
        self._running = False  # until the new episodes have started
        obs = start_episodes(self.sim, seeds)
        self._autoreset[:] = False
        self._returns[:] = 0.0
        self._lengths[:] = 0
        self._running = True
        if self._renderers is not None:
            for r in self._renderers:
                r.reset()
        arrays = reset_arrays(self.sim, self.info_keys)
        return obs.reshape(self.num_envs, -1), self._infos(arrays, seeds)

    def _infos(self, arrays: dict[str, np.ndarray], seeds: np.ndarray) -> dict[str, Any]:
        """The vector info of info ``arrays`` (B, F, ...) and episode ``seeds`` (B,)."""
        return vector_infos(arrays, _env_level(arrays, seeds), self.agent_infos)

    def step(self, actions):
        if not self._running:
            raise RuntimeError("call reset() before step(): no episode is running")
        b, f = self.num_envs, self.config.num_followers
        a = check_action_array(
            actions, self.action_space.shape, lambda i: f"follower_{i % f} of env {i // f}"
        )
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            return self._step_same_step(a)
        again = self._autoreset.copy()  # environments whose episode ended last step
        if again.any():  # they start their new episode now and take no step with it
            start_episodes(self.sim, self._seeds.draw(again), mask=again)
        out = self.sim.step(
            a.reshape(b, f, 2), checked=True, active=~again if again.any() else None
        )
        obs = out.observation.reshape(b, -1)  # the reset observation where `again`
        reward = out.reward.mean(axis=1)  # 0 where `again`
        term = out.terminated.copy()  # False where `again`
        trunc = truncate_at(self.max_steps, self.sim.require_state().steps, out.truncated)
        arrays = step_arrays(self.sim, out, self.info_keys)
        if again.any():
            trunc &= ~again
            arrays = select(again, reset_arrays(self.sim, self.info_keys), arrays)
        self._autoreset = term | trunc
        info = self._infos(arrays, self.sim.require_state().episode.seeds)
        if again.any():  # the autoresetting environments start their count at zero
            ran = ~again
            self._returns[again] = 0.0
            self._lengths[again] = 0
            self._returns[ran] += out.reward[ran]
            self._lengths[ran] += 1
        else:
            self._returns += out.reward
            self._lengths += 1
        if self.episode_statistics and self.agent_infos and self._autoreset.any():
            add_vector_episode_stats(info, self._autoreset, self._returns, self._lengths)
        return obs, reward, term, trunc, info

    def _step_same_step(self, a: np.ndarray):
        """One step in ``SAME_STEP`` mode (module docstring) of the checked actions ``a``
        (B, F * 2): the environments whose episode ends start the next one at once."""
        b, f = self.num_envs, self.config.num_followers
        out = self.sim.step(a.reshape(b, f, 2), checked=True)
        obs = out.observation.reshape(b, -1)
        reward = out.reward.mean(axis=1)
        term = out.terminated.copy()
        trunc = truncate_at(self.max_steps, self.sim.require_state().steps, out.truncated)
        arrays = step_arrays(self.sim, out, self.info_keys)
        self._returns += out.reward
        self._lengths += 1
        done = term | trunc
        info = self._infos(arrays, self.sim.require_state().episode.seeds)
        if not done.any():
            return obs, reward, term, trunc, info
        if self.episode_statistics and self.agent_infos:
            add_vector_episode_stats(info, done, self._returns, self._lengths)
        final_info = only_where(done, info)  # copies: the resets below leave them alone
        final_obs = np.full(b, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = obs[i].copy()
        fresh = start_episodes(self.sim, self._seeds.draw(done), mask=done).reshape(b, -1)
        obs = np.where(done[:, None], fresh, obs)
        self._returns[done] = 0.0
        self._lengths[done] = 0
        arrays = select(done, reset_arrays(self.sim, self.info_keys), arrays)
        info = self._infos(arrays, self.sim.require_state().episode.seeds)
        info.update(
            final_obs=final_obs,
            _final_obs=done.copy(),
            final_info=final_info,
            _final_info=done.copy(),
        )
        return obs, reward, term, trunc, info

    def render(self):
        """``rgb_array``: one frame per environment (a tuple, as the sync vector env gives)."""
        if self.render_mode is None:
            return None
        if self.sim.state is None:
            raise RuntimeError("call reset() before render()")
        if self._renderers is None:
            self._renderers = [Renderer(self.config) for _ in range(self.num_envs)]
        return tuple(r.draw(self.sim, index=i) for i, r in enumerate(self._renderers))

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None
