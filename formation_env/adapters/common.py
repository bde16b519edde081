"""Checks and rules shared by the adapters: reset seeds and options, the episode seeds of a
batch (:class:`EpisodeSeeds`, :func:`seed_values`), the episode length in steps, the
scenario with overrides (their types first, :mod:`formation_env.adapters.field_types`),
the episode statistics (:func:`episode_stats`), and the argument checks of
``formation_env.make``, the same for every api (:func:`check_make_arguments`, and
:func:`check_controller` against the registry's names), among them the options of one api
or a few: the vector env's ``autoreset_mode`` (:func:`check_autoreset_mode`) and
``agent_infos``, the dict observations of PettingZoo and Gymnasium
(:func:`check_observation_format`).

Episode length: ``sim.duration`` truncates an episode after ``sim.max_steps`` env steps
(``truncated`` only when it did not terminate on that step). A step limit given to an
adapter (PettingZoo's ``max_cycles``, Gymnasium's ``max_episode_steps``) truncates as well,
whichever limit comes first; at that limit ``truncated`` is True even when the episode
also terminates on the same step, as Gymnasium's ``TimeLimit`` wrapper does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from formation_env import registry
from formation_env.adapters.field_types import check_field_types
from formation_env.config import EnvConfig
from formation_env.controller import InnerController
from formation_env.core import FormationSim
from formation_env.presets import resolve

RESET_OPTIONS = ("episode_seed",)
"""Keys ``reset(options=...)`` understands."""
MAX_SEED = 2**63 - 1
SEED_HIGH = 2**31 - 1
"""Episode seeds drawn from a generator lie in [0, SEED_HIGH)."""


def scenario_config(scenario: Any, overrides: Mapping[str, Any]) -> EnvConfig:
    """A preset name, config file, dict or EnvConfig, with dotted overrides applied; a
    value of the wrong kind in a dict or an override is a
    :class:`~formation_env.adapters.field_types.FieldTypeError` naming the field."""
    if isinstance(scenario, Mapping):
        check_field_types(scenario)
    cfg = resolve(scenario)
    if not overrides:
        return cfg
    check_field_types(overrides)
    return cfg.replace(**dict(overrides))


def start_episodes(sim: FormationSim, seeds: Any, mask: np.ndarray | None = None) -> np.ndarray:
    """``sim.reset(seeds, mask)``: new episodes, none of which starts in collision with an
    obstacle (scenario sampling redraws such obstacles; formation_env.scenario)."""
    return sim.reset(seeds, mask=mask)


def check_seed(name: str, value: Any) -> int:
    """An integer >= 0 (not a bool, not a float): ValueError naming ``name`` otherwise."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or not 0 <= int(value) <= MAX_SEED
    ):
        raise ValueError(f"{name} must be an integer in [0, 2**63 - 1]; got {value!r}")
    return int(value)


def seed_values(seed: Any, num_envs: int) -> list[int | None] | None:
    """The rule of a batch's ``seed`` argument (``reset(seed=...)`` of the vector env,
    ``set_seed`` of the TorchRL env, ``make(..., seed=...)``): None, an integer in
    [0, 2**63 - 1] (environment i gets ``seed + i``), or a list of ``num_envs`` of them
    (or None). Returns None or one value per environment; ValueError naming ``seed``
    otherwise (a float, a bool or a string is an error, never truncated or parsed)."""
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return [check_seed("seed", seed) + i for i in range(num_envs)]
    if isinstance(seed, (list, tuple, np.ndarray)) and len(seed) == num_envs:
        return [None if s is None else check_seed(f"seed[{i}]", s) for i, s in enumerate(seed)]
    raise ValueError(
        f"seed must be None, an integer >= 0 or a list of {num_envs} of them; got {seed!r}"
    )


def check_num_envs(value: Any) -> int:
    """The number of environments of a batched adapter: an integer >= 1 (not a bool)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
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
        given = seed_values(seed, b)
        if given is None:
            return self.draw(np.ones(b, dtype=bool))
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
        raise ValueError(
            f"options must be a dict (keys {RESET_OPTIONS}) or None; got {type(options).__name__}"
        )
    out = {k: v for k, v in options.items() if k in RESET_OPTIONS}
    if "episode_seed" in out:
        out["episode_seed"] = check_seed("options['episode_seed']", out["episode_seed"])
    return out


def check_step_limit(name: str, value: Any) -> int | None:
    """None, or an integer >= 1: the episode length in env steps."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1 (env steps) or None; got {value!r}")
    return int(value)


SINGLE_APIS = ("parallel", "aec", "gymnasium")
"""``make`` APIs of one environment (``num_envs`` None or 1)."""
SEEDED_APIS = ("sb3", "torchrl")
"""``make`` APIs that take ``seed`` (the others take ``reset(seed=...)``)."""
DEFAULT_NUM_ENVS = {"vector": 1, "sb3": 8, "torchrl": 1}
OBSERVATION_FORMATS = ("flat", "dict")
"""``observation_format``: ``"flat"`` arrays (the default) or a ``gymnasium.spaces.Dict`` of
named groups (:func:`formation_env.observation_names.observation_groups`)."""
DICT_OBSERVATION_APIS = ("parallel", "aec", "gymnasium")
"""``make`` APIs that take ``observation_format="dict"``."""
AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
"""The autoreset modes of the batched vector env (``api="vector"``); NEXT_STEP is the
default."""


def check_observation_format(value: Any) -> str:
    """``"flat"`` or ``"dict"`` (:data:`OBSERVATION_FORMATS`); ValueError otherwise."""
    if not isinstance(value, str) or value not in OBSERVATION_FORMATS:
        raise ValueError(f"observation_format must be one of {OBSERVATION_FORMATS}; got {value!r}")
    return value


def check_autoreset_mode(value: Any) -> AutoresetMode:
    """The vector env's autoreset mode: ``gymnasium.vector.AutoresetMode.NEXT_STEP`` or
    ``SAME_STEP``, or its value (``"NextStep"``, ``"SameStep"``) or name
    (``"next_step"``, ``"same_step"``, any case); ValueError (one line) otherwise,
    ``DISABLED`` included."""
    mode: AutoresetMode | None = None
    if isinstance(value, AutoresetMode):
        mode = value
    elif isinstance(value, str):
        for m in AutoresetMode:
            if value == m.value or value.upper() == m.name:
                mode = m
    if mode not in AUTORESET_MODES:
        allowed = tuple(m.value for m in AUTORESET_MODES)
        raise ValueError(
            f"autoreset_mode must be one of {allowed} (gymnasium.vector."
            f"AutoresetMode.NEXT_STEP or SAME_STEP); got {value!r}"
        )
    assert mode is not None
    return mode


def check_controller(controller: Any) -> Any:
    """The ``controller`` argument of ``make`` and the adapters: None (zero torque), a
    registered name (:func:`formation_env.registry.controller_names`: built-in and
    entry-point controllers alike) or an InnerController object; ValueError (one line,
    listing the registered names) otherwise."""
    if controller is None or isinstance(controller, InnerController):
        return controller
    if isinstance(controller, str):
        if controller not in registry.controller_names():
            raise ValueError(f"controller: {registry.unknown_message(controller)}")
        return controller
    raise ValueError(
        "controller must be None, a registered controller name "
        f"{registry.controller_names()}, or an object with reset(mask, sensing), "
        f"step(sensing, dt) and funnel_violation; got {controller!r}"
    )


def check_make_arguments(
    api: str,
    num_envs: Any = None,
    seed: Any = None,
    device: Any = None,
    episode_statistics: Any = True,
    autoreset_mode: Any = None,
    observation_format: Any = "flat",
    agent_infos: Any = True,
) -> int:
    """The checks of ``formation_env.make``'s own arguments, the same for every ``api``,
    before anything is built: ``num_envs`` (None or an integer >= 1, and 1 for the APIs
    of one environment), ``seed`` (its value first, then whether this API takes one),
    ``device`` (TorchRL only), ``episode_statistics`` (a bool), ``autoreset_mode`` (None
    or :func:`check_autoreset_mode`; ``vector`` only), ``observation_format``
    (:func:`check_observation_format`; ``"dict"`` for :data:`DICT_OBSERVATION_APIS`
    only) and ``agent_infos`` (a bool; False for ``vector`` only). Returns the number of
    environments (the API's default when ``num_envs`` is None); ValueError naming the
    argument otherwise. ``make`` checks its ``controller`` with :func:`check_controller`
    once the scenario is known (torque mode ignores it)."""
    if num_envs is None:
        n = DEFAULT_NUM_ENVS.get(api, 1)
    else:
        n = check_num_envs(num_envs)
        if api in SINGLE_APIS and n != 1:
            raise ValueError(
                f"num_envs must be 1 or None with api={api!r} (one environment); "
                f"batches are api='vector', api='sb3' and api='torchrl' "
                f"(got num_envs={num_envs!r})"
            )
    if seed is not None:
        if api == "torchrl":
            seed_values(seed, n)  # as set_seed takes it: an integer or one per environment
        else:
            check_seed("seed", seed)
        if api not in SEEDED_APIS:
            raise ValueError(
                f"seed applies to api='sb3' and api='torchrl'; with api={api!r} "
                f"pass it to reset(seed=...)"
            )
    if device is not None and api != "torchrl":
        raise ValueError(f"device applies to api='torchrl'; got device={device!r} with api={api!r}")
    check_episode_statistics(episode_statistics)
    if autoreset_mode is not None:
        check_autoreset_mode(autoreset_mode)
        if api != "vector":
            raise ValueError(
                f"autoreset_mode applies to api='vector'; got "
                f"autoreset_mode={autoreset_mode!r} with api={api!r}"
            )
    if check_observation_format(observation_format) != "flat" and api not in DICT_OBSERVATION_APIS:
        *first, last = map(repr, DICT_OBSERVATION_APIS)
        raise ValueError(
            f"observation_format={observation_format!r} applies to api="
            f"{', '.join(first)} or {last}; got api={api!r}"
        )
    if not check_flag("agent_infos", agent_infos) and api != "vector":
        raise ValueError(f"agent_infos=False applies to api='vector'; got api={api!r}")
    return n


def check_flag(name: str, value: Any) -> bool:
    """A bool switch of the adapters (``name`` in the message): ValueError otherwise."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool; got {value!r}")
    return bool(value)


def check_episode_statistics(value: Any) -> bool:
    """The ``episode_statistics`` switch of the adapters: a bool (ValueError otherwise)."""
    return check_flag("episode_statistics", value)


def episode_stats(returns: np.ndarray, length: int) -> list[dict[str, Any]]:
    """``{"r": return, "l": length}`` per agent of one environment: ``returns`` (F,)
    float64 sums of each agent's rewards [reward units], ``length`` env steps."""
    return [{"r": r, "l": int(length)} for r in np.asarray(returns, dtype=np.float64).tolist()]


def truncate_at(limit: int | None, steps: np.ndarray, truncated: np.ndarray) -> np.ndarray:
    """``truncated`` (B,) or'ed with "the step limit is reached" (see the module docstring)."""
    if limit is None:
        return truncated.copy()
    return truncated | (steps >= limit)


__all__ = [
    "AUTORESET_MODES",
    "DEFAULT_NUM_ENVS",
    "DICT_OBSERVATION_APIS",
    "MAX_SEED",
    "OBSERVATION_FORMATS",
    "RESET_OPTIONS",
    "SEEDED_APIS",
    "SEED_HIGH",
    "SINGLE_APIS",
    "EpisodeSeeds",
    "check_autoreset_mode",
    "check_controller",
    "check_episode_statistics",
    "check_flag",
    "check_make_arguments",
    "check_observation_format",
    "check_num_envs",
    "episode_stats",
    "check_options",
    "check_seed",
    "check_step_limit",
    "scenario_config",
    "seed_values",
    "start_episodes",
    "truncate_at",
]
