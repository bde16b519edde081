"""PettingZoo parallel environment: a batch-of-one view of :class:`FormationSim`.

Agents ``follower_0 .. follower_{N-1}``; each observes only what it senses (see
:mod:`formation_env.observation`) and acts with two normalised wheel torques in [-1, 1]
([right, left]). All agents of the environment end together.

Episode statistics: at the step that ends an episode, ``infos[agent]["episode"] = {"r":
return, "l": length}`` for every agent (``r`` the sum of that agent's rewards over the
episode, float; ``l`` the episode's length in env steps, int), unless built with
``episode_statistics=False``: tensor wrappers that build their specs from the reset infos
(TorchRL's ``PettingZooWrapper``) need every step to have the reset's keys.

``observation_format="dict"``: each agent's observation is a ``spaces.Dict`` of named
groups, ``{group: (n_group,)}`` float32 (:mod:`formation_env.adapters.observation_dict`);
``state()`` stays the flat (F * obs,) array.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from formation_env.adapters.actions import check_action_dict, check_agent_action
from formation_env.adapters.common import (
    check_episode_statistics,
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
    agent_infos,
    agent_names,
    float_list,
    info_keys,
    reset_arrays,
    robot_names,
    step_arrays,
)
from formation_env.adapters.observation_dict import dict_observation, dict_space
from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.observation_names import observation_groups, sim_observation_names
from formation_env.render import (
    check_render_mode,
    close_renderer,
    render_single,
    usable_render_modes,
)


def _seed_from(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1))


class FormationParallelEnv(ParallelEnv):
    """Leader-follower formation tracking as a PettingZoo ParallelEnv.

    Args:
        scenario: preset name, config file, dict or :class:`EnvConfig`.
        controller: inner-loop controller for ``residual`` mode (default ``"ppc"``).
        render_mode: None, ``"rgb_array"`` or ``"human"`` (needs a display).
        info_level: ``"full"`` (every info key) or ``"minimal"`` (see
            :mod:`formation_env.adapters.info`).
        max_cycles: episode length in env steps (None: ``sim.duration`` alone decides;
            otherwise whichever comes first, see :mod:`formation_env.adapters.common`).
        episode_statistics: add ``infos[agent]["episode"]`` at each episode's end (module
            docstring); False keeps the reset's keys at every step.
        observation_format: ``"flat"`` (obs,) or ``"dict"`` ``{group: (n_group,)}``
            observations (module docstring; :attr:`observation_groups`).
        **overrides: dotted config overrides, e.g. ``**{"action.mode": "torque"}``.

    Actions follow :mod:`formation_env.adapters.actions`: finite values are clipped to
    [-1, 1]; NaN, inf and non-numeric values raise ``ValueError`` naming the agent.
    """

    RENDER_MODES = ("rgb_array", "human")
    metadata = {
        "name": "formation_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | EnvConfig | dict = "default",
        controller: Any = "ppc",
        render_mode: str | None = None,
        info_level: str = "full",
        max_cycles: int | None = None,
        episode_statistics: bool = True,
        observation_format: str = "flat",
        **overrides: Any,
    ) -> None:
        cfg = scenario_config(scenario, overrides)
        check_render_mode(render_mode, self.RENDER_MODES)
        self.observation_format = check_observation_format(observation_format)
        self.info_keys = info_keys(info_level)
        self.info_level = info_level
        self.max_cycles = check_step_limit("max_cycles", max_cycles)
        self.episode_statistics = check_episode_statistics(episode_statistics)
        self.config = cfg
        self.render_mode = render_mode
        self.sim = FormationSim(cfg, batch_size=1, controller=controller)
        self.observation_names = sim_observation_names(self.sim)
        """One name per observation feature (:mod:`formation_env.observation_names`)."""
        self.observation_groups = observation_groups(self.observation_names)
        """Group -> slice of the flat observation (the keys of the dict observation)."""
        self.possible_agents = agent_names(cfg.num_followers)
        self.agents: list[str] = []
        self.metadata = {
            **self.metadata,
            "render_fps": int(round(1.0 / cfg.sim.env_dt)),
            "render_modes": usable_render_modes(self.RENDER_MODES),
            "robot_names": robot_names(cfg.num_followers),
        }
        box = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (self.sim.obs_size,), np.float32)
        obs_space: spaces.Space = (
            box if self.observation_format == "flat" else dict_space(box, self.observation_groups)
        )
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self._seed_rng: np.random.Generator | None = None
        self._renderer = None
        self.episode_seed: int | None = None
        self._returns = np.zeros(cfg.num_followers)  # (F,) each agent's return so far
        self._length = 0  # env steps of the running episode

    def observation_space(self, agent: str) -> spaces.Space:
        """Box (obs,) float32 in [-OBS_LIMIT, OBS_LIMIT], or its Dict of groups."""
        return self.observation_spaces[agent]

    def _observations(self, obs: np.ndarray) -> dict[str, Any]:
        """Each agent's observation of ``obs`` (F, obs) float32, in
        :attr:`observation_format`."""
        if self.observation_format == "dict":
            return {
                a: dict_observation(obs[k], self.observation_groups)
                for k, a in enumerate(self.agents)
            }
        return dict(zip(self.agents, obs, strict=True))

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` fixes this episode and seeds the sequence of later
        unseeded resets; ``options={"episode_seed": s}`` runs episode s exactly."""
        opts = check_options(options)
        if seed is not None:
            episode_seed = check_seed("seed", seed)
            self._seed_rng = np.random.default_rng(episode_seed)
        else:
            if self._seed_rng is None:
                self._seed_rng = np.random.default_rng()
            episode_seed = _seed_from(self._seed_rng)
        episode_seed = opts.get("episode_seed", episode_seed)
        self.episode_seed = episode_seed
        self.agents = []  # until the new episode has started
        obs = start_episodes(self.sim, np.array([episode_seed]))
        self._returns[:] = 0.0
        self._length = 0
        self.agents = list(self.possible_agents)
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        infos = agent_infos(reset_arrays(self.sim, self.info_keys))
        return self._observations(obs[0]), infos

    def _action_array(self, actions: dict) -> np.ndarray:
        """(1, F, 2) float64 array of a dict of actions (the rule of
        :mod:`formation_env.adapters.actions`); ValueError naming the first bad agent."""
        return check_action_dict(actions, self.agents, self.possible_agents)

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("call reset() before step(): no episode is running")
        arr = self._action_array(actions)
        out = self.sim.step(arr, checked=True)
        infos = agent_infos(step_arrays(self.sim, out, self.info_keys))
        names = self.agents
        obs = self._observations(out.observation[0])
        rewards = dict(zip(names, float_list(out.reward[0]), strict=True))
        term = bool(out.terminated[0])
        trunc = bool(truncate_at(self.max_cycles, self.sim.require_state().steps, out.truncated)[0])
        terminations = dict.fromkeys(names, term)
        truncations = dict.fromkeys(names, trunc)
        self._returns += out.reward[0]
        self._length += 1
        if term or trunc:
            if self.episode_statistics:
                for name, stats in zip(
                    names, episode_stats(self._returns, self._length), strict=True
                ):
                    infos[name]["episode"] = stats
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state (F * obs,) float32: all followers' observations concatenated,
        follower 0 first, every feature of the layout (optional neighbour slots,
        reference offsets and controller state included), as :attr:`state_space`."""
        if self.sim.last_sensing is None:
            raise RuntimeError("call reset() before state()")
        return self.sim.observation()[0].reshape(-1)

    @property
    def state_space(self) -> spaces.Box:
        """Box (F * obs,) float32 in [-OBS_LIMIT, OBS_LIMIT]."""
        n = self.sim.obs_size * len(self.possible_agents)
        return spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n,), np.float32)

    def render(self):
        return render_single(self)

    def close(self) -> None:
        close_renderer(self)


class FormationAECEnv(parallel_to_aec_wrapper):
    """The AEC view of :class:`FormationParallelEnv` (PettingZoo's parallel-to-AEC
    conversion) that checks each agent's action when that agent acts: a bad action raises
    ``ValueError`` naming the agent right away and nothing is stored; a finite one is
    clipped to [-1, 1] (the rule of :mod:`formation_env.adapters.actions`)."""

    @property
    def observation_names(self) -> tuple[str, ...]:
        """The parallel env's :attr:`FormationParallelEnv.observation_names`."""
        return self.env.observation_names

    @property
    def observation_groups(self) -> dict[str, slice]:
        """The parallel env's :attr:`FormationParallelEnv.observation_groups`."""
        return self.env.observation_groups

    def step(self, action: Any):
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            action = check_agent_action(agent, action)
        return super().step(action)
