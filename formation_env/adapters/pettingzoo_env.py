"""PettingZoo parallel environment: a batch-of-one view of :class:`FormationSim`.

Agents ``follower_0 .. follower_{N-1}``; each observes only what it senses (see
:mod:`formation_env.observation`) and acts with two normalised wheel torques in [-1, 1]
([right, left]). All agents of the environment end together.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from formation_env.adapters.info import agent_names, float_list, reset_infos, step_infos
from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.observation import OBS_LIMIT
from formation_env.presets import resolve
from formation_env.render import close_renderer, render_single

# |a| above this is out of [-1, 1] (a tolerance for float32 rounding); actions are clipped
_ACTION_BOUND = 1.0 + 1e-6


def _seed_from(rng: np.random.Generator) -> int:
    return int(rng.integers(0, 2**31 - 1))


class FormationParallelEnv(ParallelEnv):
    """Leader-follower formation tracking as a PettingZoo ParallelEnv.

    Args:
        scenario: preset name, config file, dict or :class:`EnvConfig`.
        controller: inner-loop controller for ``residual`` mode (default ``"ppc"``).
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        **overrides: dotted config overrides, e.g. ``**{"action.mode": "torque"}``.
    """

    RENDER_MODES = ("rgb_array", "human")
    metadata = {"name": "formation_v0", "render_modes": list(RENDER_MODES),
                "render_fps": 20, "is_parallelizable": True}

    def __init__(self, scenario: str | EnvConfig | dict = "default", controller: Any = "ppc",
                 render_mode: str | None = None, **overrides: Any) -> None:
        cfg = resolve(scenario)
        if overrides:
            cfg = cfg.replace(**overrides)
        if render_mode is not None and render_mode not in self.RENDER_MODES:
            raise ValueError(f"render_mode must be one of {self.RENDER_MODES} or None; "
                             f"got {render_mode!r}")
        self.config = cfg
        self.render_mode = render_mode
        self.sim = FormationSim(cfg, batch_size=1, controller=controller)
        self.possible_agents = agent_names(cfg.num_followers)
        self.agents: list[str] = []
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / cfg.sim.env_dt))}
        obs_space = spaces.Box(-OBS_LIMIT, OBS_LIMIT, (self.sim.obs_size,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self._seed_rng: np.random.Generator | None = None
        self._renderer = None
        self.episode_seed: int | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` fixes this episode and seeds the sequence of later
        unseeded resets; ``options={"episode_seed": s}`` runs episode s exactly."""
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
            self._seed_rng = np.random.default_rng(int(seed))
            episode_seed = int(seed)
        else:
            if self._seed_rng is None:
                self._seed_rng = np.random.default_rng()
            episode_seed = _seed_from(self._seed_rng)
        if options and "episode_seed" in options:
            episode_seed = int(options["episode_seed"])
        self.episode_seed = episode_seed
        obs = self.sim.reset(np.array([episode_seed]))
        self.agents = list(self.possible_agents)
        if self._renderer is not None:
            self._renderer.reset()
        if self.render_mode == "human":
            self.render()
        return ({a: obs[0, k] for k, a in enumerate(self.agents)}, reset_infos(self.sim))

    def _action_array(self, actions: dict) -> np.ndarray:
        """(1, F, 2) float64 array of a dict of actions; ValueError naming the first bad agent.

        One stacked conversion and one range check (which also rejects NaN and inf); only
        bad input goes through the per-agent checks, which find the error to report.
        """
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action; got {type(actions).__name__}")
        unknown = actions.keys() - set(self.agents)
        if unknown:
            raise ValueError(f"actions for unknown or finished agents {sorted(unknown)}; live "
                             f"agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions missing for agents {missing}")
        names = self.possible_agents
        try:
            arr = np.array([actions[a] for a in names], dtype=np.float64)
        except (TypeError, ValueError):  # ragged or not numeric: reported per agent below
            return self._checked_action_array(actions)
        if arr.shape != (len(names), 2) or not (np.abs(arr) <= _ACTION_BOUND).all():
            return self._checked_action_array(actions)
        return arr.reshape(1, len(names), 2)

    def _checked_action_array(self, actions: dict) -> np.ndarray:
        """Agent by agent: shape, then finiteness, then range; raises on the first bad one."""
        arr = np.zeros((1, len(self.possible_agents), 2))
        for k, a in enumerate(self.possible_agents):
            val = np.asarray(actions[a], dtype=np.float64)
            if val.shape != (2,):
                raise ValueError(f"action of {a} must have shape (2,); got {val.shape}")
            if not np.all(np.isfinite(val)):
                raise ValueError(f"action of {a} must be finite (no NaN or inf); got {val}")
            if np.any(np.abs(val) > _ACTION_BOUND):
                raise ValueError(f"action of {a} must be in [-1, 1]; got {val}")
            arr[0, k] = val
        return arr

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("call reset() before step(): no episode is running")
        arr = self._action_array(actions)
        out = self.sim.step(arr)
        infos = step_infos(self.sim, out)
        names = self.agents
        obs = dict(zip(names, out.observation[0]))
        rewards = dict(zip(names, float_list(out.reward[0])))
        term = bool(out.terminated[0])
        trunc = bool(out.truncated[0])
        terminations = dict.fromkeys(names, term)
        truncations = dict.fromkeys(names, trunc)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state: all followers' observations concatenated."""
        s = self.sim.last_sensing
        if s is None:
            raise RuntimeError("call reset() before state()")
        from formation_env.observation import observe

        return observe(self.config, s, self.sim._require_state().inner_torque)[0].reshape(-1)

    @property
    def state_space(self) -> spaces.Box:
        n = self.sim.obs_size * len(self.possible_agents)
        return spaces.Box(-OBS_LIMIT, OBS_LIMIT, (n,), np.float32)

    def render(self):
        return render_single(self)

    def close(self) -> None:
        close_renderer(self)
