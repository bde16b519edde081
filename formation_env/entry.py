"""``formation_env.make``: one entry point for every API the package offers.

``make(name, api=..., num_envs=..., **overrides)`` builds the environment of a preset, a
scenario file, a plain dict or an :class:`~formation_env.config.EnvConfig`, with dotted
overrides, as one of:

==============  ===============================================================  ==========
``api``         what it returns                                                  num_envs
==============  ===============================================================  ==========
``parallel``    PettingZoo ``ParallelEnv`` (:class:`FormationParallelEnv`)        None or 1
``aec``         PettingZoo ``AECEnv`` (order-enforced)                            None or 1
``gymnasium``   ``gymnasium.make`` of ``FormationTracking-v0`` (centralised)       None or 1
``vector``      ``gymnasium.make_vec`` backed by the batched core                 B (def. 1)
``sb3``         SB3 ``VecEnv`` of B formations x F followers (shared policy)      B (def. 8)
``torchrl``     TorchRL ``EnvBase``, batch [B], agent group ``follower``          B (def. 1)
==============  ===============================================================  ==========

The constructors (``parallel_env``, ``env``, ``gymnasium.make``, ...) stay as they are;
``make`` only picks one and passes the same arguments, after the same argument checks for
every ``api`` (:func:`formation_env.adapters.common.check_make_arguments`: ``num_envs``,
``seed``, ``device``, the options of some apis: ``autoreset_mode`` and ``agent_infos``
(``vector``), ``observation_format`` (``parallel``, ``aec``, ``gymnasium``); the
overrides' types, :mod:`formation_env.adapters.field_types`; ``controller``, a
registered name of :func:`formation_env.registry.controller_names`,
:func:`~formation_env.adapters.common.check_controller`).
``torchrl`` needs the ``integrations`` extra (torchrl, tensordict), imported only then.

Type checkers see the class of each ``api`` literal (``typing.overload``; the package
ships ``py.typed``): ``env: FormationParallelEnv = make("default")`` checks, and
``make("default", api="sb3")`` is a :class:`~formation_env.adapters.sb3.FormationSB3VecEnv`.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

from formation_env.config import EnvConfig
from formation_env.presets import resolve

if TYPE_CHECKING:  # the return types of make(); none of these is imported at run time here
    import gymnasium
    import numpy as np
    from pettingzoo import AECEnv

    from formation_env.adapters.gymnasium_env import FormationVectorEnv
    from formation_env.adapters.pettingzoo_env import FormationParallelEnv
    from formation_env.adapters.sb3 import FormationSB3VecEnv
    from formation_env.adapters.torchrl_env import FormationTorchRLEnv

APIS = ("parallel", "aec", "gymnasium", "vector", "sb3", "torchrl")
ENV_ID = "FormationTracking-v0"
"""The Gymnasium id of the centralised env (registered when ``formation_env`` is imported)."""
MODULE_ENV_ID = f"formation_env:{ENV_ID}"
"""The same id with its module: ``gymnasium.make`` imports ``formation_env`` first."""


def scenario_of(name: Any) -> EnvConfig:
    """What ``make`` builds from ``name``: a preset name, a scenario file (.yaml, .yml,
    .json), a dict (optionally with ``preset``) or an EnvConfig.

    This is the one place where ``make`` turns a name into a scenario: named tasks (a
    scenario together with how it is evaluated) are to be looked up here too, before the
    presets, so that ``make("<task>")`` works for them with no change elsewhere.
    """
    if isinstance(name, dict):
        from formation_env.adapters.field_types import check_field_types

        check_field_types(name)
    if isinstance(name, (EnvConfig, dict, Path)):
        return resolve(name)
    if not isinstance(name, str):
        raise ValueError(
            f"name must be a preset name, a scenario file, a dict or an "
            f"EnvConfig; got {type(name).__name__}"
        )
    return resolve(name)


@overload
def make(
    name: Any = ...,
    api: Literal["parallel"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> FormationParallelEnv: ...
@overload
def make(
    name: Any = ...,
    api: Literal["aec"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> AECEnv[str, np.ndarray, np.ndarray]: ...
@overload
def make(
    name: Any = ...,
    api: Literal["gymnasium"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> gymnasium.Env[np.ndarray, np.ndarray]: ...
@overload
def make(
    name: Any = ...,
    api: Literal["vector"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> FormationVectorEnv: ...
@overload
def make(
    name: Any = ...,
    api: Literal["sb3"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> FormationSB3VecEnv: ...
@overload
def make(
    name: Any = ...,
    api: Literal["torchrl"] = ...,
    num_envs: int | None = ...,
    *,
    controller: Any = ...,
    render_mode: str | None = ...,
    info_level: str = ...,
    max_episode_steps: int | None = ...,
    max_cycles: int | None = ...,
    seed: int | Sequence[int | None] | None = ...,
    device: Any = ...,
    episode_statistics: bool = ...,
    autoreset_mode: Any = ...,
    observation_format: str = ...,
    agent_infos: bool = ...,
    **overrides: Any,
) -> FormationTorchRLEnv: ...
@overload
def make(*args: Any, **kwargs: Any) -> Any: ...  # an api in a variable, **{"a.b": v}, ...


def make(
    name: Any = "default",
    api: str = "parallel",
    num_envs: int | None = None,
    *,
    controller: Any = "ppc",
    render_mode: str | None = None,
    info_level: str = "full",
    max_episode_steps: int | None = None,
    max_cycles: int | None = None,
    seed: Any = None,
    device: Any = None,
    episode_statistics: bool = True,
    autoreset_mode: Any = None,
    observation_format: str = "flat",
    agent_infos: bool = True,
    **overrides: Any,
) -> Any:
    """The environment ``name`` (see :func:`scenario_of`) as ``api`` (see module docstring).

    Args:
        controller: inner loop of ``residual`` mode (default the PPC; None = zero torque).
        render_mode: None, ``"rgb_array"`` or ``"human"`` (``vector``, ``sb3`` and
            ``torchrl``: ``"rgb_array"`` only).
        info_level: ``"full"`` or ``"minimal"`` per-agent infos (docs/infos.md).
        max_episode_steps / max_cycles: the episode length in env steps (two names of the
            same thing; whichever of it and ``sim.duration`` comes first ends the episode).
        seed: ``sb3``: base of the episode seeds (an integer >= 0); ``torchrl``:
            ``env.set_seed(seed)`` (an integer >= 0 or one per environment); the others
            take ``reset(seed=...)`` (a seed here is an error, after its value is checked).
        device: ``torchrl`` only: the device of its tensordicts (default ``"cpu"``).
        episode_statistics: each follower's episode return and length in the infos at
            its episode's end (``infos[agent]["episode"]``, ``info["agents"][agent]
            ["episode"]``, SB3's ``infos[i]["episode"]``; docs/infos.md); False keeps
            the reset's keys at every step (TorchRL's ``PettingZooWrapper`` needs that).
            ``torchrl`` has none of its own (TorchRL's ``RewardSum`` and ``StepCounter``
            transforms are its convention), so it takes either value.
        autoreset_mode: ``vector`` only: ``gymnasium.vector.AutoresetMode.NEXT_STEP`` (the
            default, as None) or ``SAME_STEP`` (or ``"NextStep"``, ``"SameStep"``; the
            ended episode's last observation in ``infos["final_obs"]``; docs/infos.md).
        observation_format: ``"flat"`` (default) or ``"dict"``: ``parallel``, ``aec`` and
            ``gymnasium`` only, a ``gymnasium.spaces.Dict`` of the named groups of
            :func:`formation_env.observation_names.observation_groups` (``env.
            observation_groups``), the same values as the flat arrays.
        agent_infos: ``vector`` only: False leaves the per-agent dicts out of the infos
            (flat (B,) arrays, as TorchRL's ``GymWrapper`` needs them).
        **overrides: dotted config overrides (``**{"sim.duration": 10}``) or whole
            sections (``sim={"duration": 10}``).
    """
    if api not in APIS:
        raise ValueError(f"api must be one of {APIS}; got {api!r}")
    if max_cycles is not None and max_episode_steps is not None:
        raise ValueError("give max_episode_steps or max_cycles (the same thing), not both")
    steps = max_cycles if max_cycles is not None else max_episode_steps
    from formation_env.adapters.common import (
        check_controller,
        check_make_arguments,
        check_step_limit,
    )

    # every API, before anything is built (gymnasium.make would hand the value to its
    # TimeLimit wrapper unchecked)
    steps = check_step_limit("max_cycles" if max_cycles is not None else "max_episode_steps", steps)
    from formation_env.adapters.field_types import check_field_types

    n = check_make_arguments(
        api,
        num_envs=num_envs,
        seed=seed,
        device=device,
        episode_statistics=episode_statistics,
        autoreset_mode=autoreset_mode,
        observation_format=observation_format,
        agent_infos=agent_infos,
    )
    if api == "sb3" and (steps is not None or info_level != "full"):
        raise ValueError(
            "api='sb3' takes no episode step limit (max_episode_steps, "
            "max_cycles) and no info_level (its infos are SB3's: cost and the "
            "episode statistics)"
        )
    if api == "torchrl":
        missing = [m for m in ("torchrl", "tensordict") if importlib.util.find_spec(m) is None]
        if missing:
            raise ImportError(
                f"api='torchrl' needs {' and '.join(missing)}: install the "
                f"'integrations' extra (pip install 'formation-env[integrations]')"
            )
    cfg = scenario_of(name)
    if overrides:
        check_field_types(overrides)
        cfg = cfg.replace(**overrides)
    # a registered name (plug-ins included), None or an object; torque mode ignores it
    check_controller(controller if cfg.action.uses_controller else None)
    if api in ("parallel", "aec"):
        from formation_env import env as aec_env
        from formation_env import parallel_env

        build = parallel_env if api == "parallel" else aec_env
        return build(
            cfg,
            controller=controller,
            render_mode=render_mode,
            info_level=info_level,
            max_cycles=steps,
            episode_statistics=episode_statistics,
            observation_format=observation_format,
        )
    if api == "gymnasium":
        import gymnasium

        env = gymnasium.make(
            MODULE_ENV_ID,
            scenario=cfg,
            controller=controller,
            render_mode=render_mode,
            info_level=info_level,
            max_episode_steps=steps,
            episode_statistics=episode_statistics,
            observation_format=observation_format,
        )
        if steps is not None:  # the env's own limit too (the same step as the TimeLimit):
            env.unwrapped.max_steps = steps  # type: ignore[attr-defined]  # its infos see the end
        return env
    if api == "vector":
        import gymnasium

        return gymnasium.make_vec(
            MODULE_ENV_ID,
            num_envs=n,
            vectorization_mode="vector_entry_point",
            scenario=cfg,
            controller=controller,
            render_mode=render_mode,
            info_level=info_level,
            max_episode_steps=steps,
            episode_statistics=episode_statistics,
            autoreset_mode="NextStep" if autoreset_mode is None else autoreset_mode,
            agent_infos=agent_infos,
        )
    if api == "torchrl":
        from formation_env.adapters.torchrl_env import FormationTorchRLEnv

        return FormationTorchRLEnv(
            cfg,
            num_envs=n,
            controller=controller,
            device="cpu" if device is None else device,
            render_mode=render_mode,
            info_level=info_level,
            max_episode_steps=steps,
            seed=seed,
        )
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    return FormationSB3VecEnv(
        cfg,
        num_envs=n,
        controller=controller,
        seed=0 if seed is None else seed,
        render_mode=render_mode,
        episode_statistics=episode_statistics,
    )


__all__ = ["APIS", "make", "scenario_of"]
