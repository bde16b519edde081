"""formation_env: leader-follower formation tracking of uncertain nonholonomic mobile robots
with intermittent actuator faults, obstacles and limited communication/sensing range.

Folder map (configuration -> scenario -> batched state -> dynamics -> observations ->
adapters): ``config`` (frozen, validated dataclasses), ``presets`` (named scenarios),
``scenario_registry`` (more of them: :func:`register_scenario`, entry points),
``scenario`` (per-seed sampling), ``core`` (the batched simulator), ``dynamics``
(eq. (1)-(2), RK4), ``faults`` (eq. (3)-(4), disturbance), ``leader``, ``formation``,
``geometry`` (eq. (5)), ``perception`` / ``sensing`` (what a follower measures),
``events`` (collisions, clearance, connectivity), ``observation`` (obs and reward),
``observation_names`` (one name per observation feature), ``adapters`` (PettingZoo,
Gymnasium, SB3, TorchRL), ``render``.

Quick start::

    import formation_env
    env = formation_env.make("default", api="parallel")  # PettingZoo, PPC inner loop
    obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

from typing import Any

import gymnasium

from formation_env.config import EnvConfig
from formation_env.entry import ENV_ID, make
from formation_env.presets import get_preset, list_presets, list_scenarios, load_config
from formation_env.scenario_registry import register as register_scenario

__version__ = "0.1.0"


def parallel_env(
    scenario: Any = "default",
    controller: Any = "ppc",
    render_mode: str | None = None,
    **overrides: Any,
):
    """PettingZoo ParallelEnv (see
    :class:`formation_env.adapters.pettingzoo_env.FormationParallelEnv`)."""
    from formation_env.adapters.pettingzoo_env import FormationParallelEnv

    return FormationParallelEnv(
        scenario, controller=controller, render_mode=render_mode, **overrides
    )


def env(
    scenario: Any = "default",
    controller: Any = "ppc",
    render_mode: str | None = None,
    **overrides: Any,
):
    """PettingZoo AEC env, through PettingZoo's parallel-to-AEC converter."""
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    from formation_env.adapters.pettingzoo_env import FormationAECEnv

    return OrderEnforcingWrapper(
        FormationAECEnv(parallel_env(scenario, controller, render_mode, **overrides))
    )


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="formation_env.adapters.gymnasium_env:FormationTrackingEnv",
            vector_entry_point="formation_env.adapters.gymnasium_env:FormationVectorEnv",
            max_episode_steps=None,
        )


_register()

__all__ = [
    "EnvConfig",
    "ENV_ID",
    "env",
    "get_preset",
    "list_presets",
    "list_scenarios",
    "load_config",
    "make",
    "parallel_env",
    "register_scenario",
    "__version__",
]
