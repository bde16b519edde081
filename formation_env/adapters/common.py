"""Checks and rules shared by the adapters: reset seeds and options, the episode seeds of a
batch (:class:`EpisodeSeeds`), the episode length in steps, the scenario with overrides.

Episode length: ``sim.duration`` truncates an episode after ``sim.max_steps`` env steps
(``truncated`` only when it did not terminate on that step). A step limit given to an
adapter (PettingZoo's ``max_cycles``, Gymnasium's ``max_episode_steps``) truncates as well,
whichever limit comes first; at that limit ``truncated`` is True even when the episode
also terminates on the same step, as Gymnasium's ``TimeLimit`` wrapper does.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.presets import resolve

RESET_OPTIONS = ("episode_seed",)
"""Keys ``reset(options=...)`` understands."""
MAX_SEED = 2**63 - 1
SEED_HIGH = 2**31 - 1
"""Episode seeds drawn from a generator lie in [0, SEED_HIGH)."""


def scenario_config(scenario: Any, overrides: Mapping[str, Any]) -> EnvConfig:
    """A preset name, config file, dict or EnvConfig, with dotted overrides applied."""
    cfg = resolve(scenario)
    return cfg.replace(**dict(overrides)) if overrides else cfg


def start_episodes(sim: FormationSim, seeds: Any, mask: np.ndarray | None = None) -> np.ndarray:
    """``sim.reset(seeds, mask)``: new episodes, none of which starts in collision with an
    obstacle (scenario sampling redraws such obstacles; formation_env.scenario)."""
    return sim.reset(seeds, mask=mask)


def check_seed(name: str, value: Any) -> int:
    """An integer >= 0 (not a bool, not a float): ValueError naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not 0 <= int(value) <= MAX_SEED:
        raise ValueError(f"{name} must be an integer in [0, 2**63 - 1]; got {value!r}")
    return int(value)


def check_num_envs(value: Any) -> int:
    """The number of environments of a batched adapter: an integer >= 1 (not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 1:
        raise ValueError(f"num_envs must be an integer >= 1; got {value!r}")
    return int(value)


class EpisodeSeeds:
    """The episode seeds of B environments, the rule of the batched adapters (as each
    sub-environment of Gymnasium's sync vector env draws from its own ``np_random``):

    - :meth:`seed` ``(s)``: environment i runs episode ``s + i`` and its later episodes
      take seeds from ``numpy.random.default_rng(s + i)``; a list gives one seed (or None)
      per environment;
    - :meth:`draw` ``(mask)``: the next seed of each environment in ``mask`` from its own
      generator (one seeded from OS entropy if it was never seeded).
    """

    def __init__(self, num_envs: int) -> None:
        self.num_envs = int(num_envs)
        self.rngs: list[np.random.Generator | None] = [None] * self.num_envs

    def draw(self, mask: np.ndarray) -> np.ndarray:
        """(n,) int64 episode seeds of the n environments where ``mask`` (B,) is True."""
        seeds = []
        for i in map(int, np.flatnonzero(mask)):
            rng = self.rngs[i]
            if rng is None:
                rng = self.rngs[i] = np.random.default_rng()
            seeds.append(int(rng.integers(0, SEED_HIGH)))
        return np.asarray(seeds, dtype=np.int64)

    def seed(self, seed: Any) -> np.ndarray:
        """(B,) int64 episode seeds of a reset with ``seed`` (None: drawn, see the class
        docstring); ValueError naming ``seed`` for anything else, and then nothing
        changes."""
        b = self.num_envs
        if seed is None:
            return self.draw(np.ones(b, dtype=bool))
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            given: list[Any] = [check_seed("seed", seed) + i for i in range(b)]
        elif isinstance(seed, (list, tuple, np.ndarray)) and len(seed) == b:
            given = [None if s is None else check_seed(f"seed[{i}]", s)
                     for i, s in enumerate(seed)]
        else:
            raise ValueError(f"seed must be None, an integer >= 0 or a list of {b} of them; "
                             f"got {seed!r}")
        out = np.zeros(b, dtype=np.int64)
        for i, s in enumerate(given):
            if s is None:
                out[i] = self.draw(np.arange(b) == i)[0]
            else:
                self.rngs[i] = np.random.default_rng(s)
                out[i] = s
        return out


def check_options(options: Any) -> dict[str, Any]:
    """``reset(options=...)``: None or a dict. Of its keys only :data:`RESET_OPTIONS` mean
    something here; others are ignored (wrappers and PettingZoo's own API test pass keys
    of their own)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict (keys {RESET_OPTIONS}) or None; got "
                         f"{type(options).__name__}")
    out = {k: v for k, v in options.items() if k in RESET_OPTIONS}
    if "episode_seed" in out:
        out["episode_seed"] = check_seed("options['episode_seed']", out["episode_seed"])
    return out


def check_step_limit(name: str, value: Any) -> int | None:
    """None, or an integer >= 1: the episode length in env steps."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (env steps) or None; got {value!r}")
    return int(value)


def truncate_at(limit: int | None, steps: np.ndarray, truncated: np.ndarray) -> np.ndarray:
    """``truncated`` (B,) or'ed with "the step limit is reached" (see the module docstring)."""
    if limit is None:
        return truncated.copy()
    return truncated | (steps >= limit)


__all__ = ["MAX_SEED", "RESET_OPTIONS", "SEED_HIGH", "EpisodeSeeds", "check_num_envs",
           "check_options", "check_seed", "check_step_limit", "scenario_config",
           "start_episodes", "truncate_at"]
