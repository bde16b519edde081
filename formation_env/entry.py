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
``make`` only picks one and passes the same arguments. ``torchrl`` needs the
``integrations`` extra (torchrl, tensordict), imported only then.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

from formation_env.config import EnvConfig
from formation_env.presets import resolve

APIS = ("parallel", "aec", "gymnasium", "vector", "sb3", "torchrl")
ENV_ID = "formation_env:FormationTracking-v0"


def scenario_of(name: Any) -> EnvConfig:
    """What ``make`` builds from ``name``: a preset name, a scenario file (.yaml, .yml,
    .json), a dict (optionally with ``preset``) or an EnvConfig.

    This is the one place where ``make`` turns a name into a scenario: named tasks (a
    scenario together with how it is evaluated) are to be looked up here too, before the
    presets, so that ``make("<task>")`` works for them with no change elsewhere.
    """
    if isinstance(name, (EnvConfig, dict, Path)):
        return resolve(name)
    if not isinstance(name, str):
        raise ValueError(f"name must be a preset name, a scenario file, a dict or an "
                         f"EnvConfig; got {type(name).__name__}")
    return resolve(name)


def make(name: Any = "default", api: str = "parallel", num_envs: int | None = None, *,
         controller: Any = "ppc", render_mode: str | None = None, info_level: str = "full",
         max_episode_steps: int | None = None, max_cycles: int | None = None,
         seed: int | None = None, device: Any = None, **overrides: Any) -> Any:
    """The environment ``name`` (see :func:`scenario_of`) as ``api`` (see module docstring).

    Args:
        controller: inner loop of ``residual`` mode (default the PPC; None = zero torque).
        render_mode: None, ``"rgb_array"`` or ``"human"`` (not for ``vector`` and
            ``torchrl``: rgb_array only; not for ``sb3``).
        info_level: ``"full"`` or ``"minimal"`` per-agent infos (docs/infos.md).
        max_episode_steps / max_cycles: the episode length in env steps (two names of the
            same thing; whichever of it and ``sim.duration`` comes first ends the episode).
        seed: ``sb3``: base of the episode seeds; ``torchrl``: ``env.set_seed(seed)``
            (the others take ``reset(seed=...)``).
        device: ``torchrl`` only: the device of its tensordicts (default ``"cpu"``).
        **overrides: dotted config overrides (``**{"sim.duration": 10}``) or whole
            sections (``sim={"duration": 10}``).
    """
    if api not in APIS:
        raise ValueError(f"api must be one of {APIS}; got {api!r}")
    if max_cycles is not None and max_episode_steps is not None:
        raise ValueError("give max_episode_steps or max_cycles (the same thing), not both")
    steps = max_cycles if max_cycles is not None else max_episode_steps
    if api in ("parallel", "aec", "gymnasium") and num_envs not in (None, 1):
        raise ValueError(f"num_envs applies to api='vector', api='sb3' and api='torchrl'; "
                         f"api={api!r} is one environment (got num_envs={num_envs!r})")
    if seed is not None and api not in ("sb3", "torchrl"):
        raise ValueError(f"seed applies to api='sb3' and api='torchrl'; with api={api!r} pass "
                         f"it to reset(seed=...)")
    if device is not None and api != "torchrl":
        raise ValueError(f"device applies to api='torchrl'; got device={device!r} with "
                         f"api={api!r}")
    if api == "torchrl":
        missing = [m for m in ("torchrl", "tensordict") if importlib.util.find_spec(m) is None]
        if missing:
            raise ImportError(f"api='torchrl' needs {' and '.join(missing)}: install the "
                              f"'integrations' extra (pip install 'formation-env[integrations]')")
    cfg = scenario_of(name)
    if overrides:
        cfg = cfg.replace(**overrides)
    if api in ("parallel", "aec"):
        from formation_env import env as aec_env
        from formation_env import parallel_env

        build = parallel_env if api == "parallel" else aec_env
        return build(cfg, controller=controller, render_mode=render_mode,
                     info_level=info_level, max_cycles=steps)
    if api == "gymnasium":
        import gymnasium

        return gymnasium.make(ENV_ID, scenario=cfg, controller=controller,
                              render_mode=render_mode, info_level=info_level,
                              max_episode_steps=steps)
    if api == "vector":
        import gymnasium

        return gymnasium.make_vec(ENV_ID, num_envs=1 if num_envs is None else num_envs,
                                  vectorization_mode="vector_entry_point", scenario=cfg,
                                  controller=controller, render_mode=render_mode,
                                  info_level=info_level, max_episode_steps=steps)
    if api == "torchrl":
        from formation_env.adapters.torchrl_env import FormationTorchRLEnv

        return FormationTorchRLEnv(cfg, num_envs=1 if num_envs is None else num_envs,
                                   controller=controller,
                                   device="cpu" if device is None else device,
                                   render_mode=render_mode, info_level=info_level,
                                   max_episode_steps=steps, seed=seed)
    if render_mode is not None or steps is not None or info_level != "full":
        raise ValueError("api='sb3' takes no render_mode, episode step limit or info_level")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    return FormationSB3VecEnv(cfg, num_envs=8 if num_envs is None else num_envs,
                              controller=controller, seed=0 if seed is None else seed)


__all__ = ["APIS", "make", "scenario_of"]
