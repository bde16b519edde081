"""BenchMARL tasks: every named task of :mod:`formation_env.tasks` as a BenchMARL task, on
the native batched TorchRL env (``formation_env.make(..., api="torchrl")``).

A BenchMARL experiment needs no glue code::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from formation_env.integrations.benchmarl import FormationTask

    task = FormationTask.FAULTS_HEAVY.get_from_yaml()     # or get_task("faults-heavy")
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml()).run()

Written against BenchMARL 1.5.2 (its ``Task`` enum / ``TaskClass`` API; it pins
torchrl < 0.12: tested with torchrl 0.11.1 and tensordict 0.11.0). Needs ``benchmarl``
(``pip install "formation-env[benchmarl]"``); importing this module without it raises
ImportError.

What BenchMARL gets (one task = one :class:`FormationTaskClass`):

- the env: :class:`~formation_env.adapters.torchrl_env.FormationTorchRLEnv` with BenchMARL's
  ``num_envs`` as its batch and BenchMARL's device; continuous actions only (wheel torques
  in [-1, 1]); one group ``follower`` (``follower_0`` .. ``follower_{F-1}``);
- ``observation_spec``: ``("follower", "observation")``; ``state_spec``: the centralised
  ``"state"`` (every follower's observation, concatenated), which MAPPO's critic reads;
  ``info_spec``: ``("follower", "info")`` (the keys of ``info_level``, which BenchMARL logs
  as ``collection/follower/info/<key>``); ``action_spec``: ``("follower", "action")``;
- ``max_steps``: one episode (``sim.duration`` in env steps, or ``max_steps`` if shorter),
  the length of BenchMARL's evaluation rollouts;
- seeds: an experiment of seed ``s`` runs environment ``i`` on episode seed
  ``seed_offset + EXPERIMENT_SEED_STRIDE * s + i`` first (later episodes from that
  environment's generator, the TorchRL env's rule). ``seed_offset`` defaults to
  :data:`~formation_env.tasks.TRAIN_SEED`, so BenchMARL's training and its in-training
  evaluation never see the validation and test seeds that ``formation eval --task``
  judges a policy on.

A task's configuration is a plain dict (``task.config``; fields of :class:`TaskConfig`):
``preset`` and ``overrides`` fix the scenario (the task's preset and its settings,
:meth:`formation_env.tasks.Task.settings`: episodes run their full length, the task's
success threshold); ``controller``, ``info_level``, ``max_steps``, ``seed_offset`` and
``render`` are the env's options. ``get_task(config=...)`` and ``get_from_yaml(path)`` take
some fields and keep the task's defaults for the others.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import yaml
from benchmarl.environments.common import Task, TaskClass
from torchrl.data import Composite
from torchrl.envs import EnvBase

from formation_env.adapters.common import check_seed, check_step_limit, scenario_config
from formation_env.adapters.info import INFO_LEVELS, robot_names
from formation_env.adapters.torchrl_env import GROUP
from formation_env.entry import make
from formation_env.tasks import TASKS, TRAIN_SEED
from formation_env.tasks import get_task as formation_task

ENV_NAME = "formation_env"
"""BenchMARL's environment name of these tasks (``experiment.environment_name``)."""
EXPERIMENT_SEED_STRIDE = 100_000
"""Experiment seed ``s`` starts its episode seeds at ``seed_offset + s * stride`` (disjoint
ranges for seeds of fewer environments than this; the stride of ``formation train``)."""


@dataclass
class TaskConfig:
    """The configuration of a task (``task.config`` is ``asdict`` of this).

    Attributes:
        preset: the scenario preset (:func:`formation_env.presets.get_preset`).
        overrides: dotted scenario overrides on top of it (``{"sim.duration": 10.0}``).
        controller: the inner loop of ``residual`` mode (a registered name; None: zero
            torque).
        info_level: ``"minimal"`` (six keys per follower) or ``"full"`` infos
            (docs/infos.md).
        max_steps: an episode length in env steps besides ``sim.duration`` (None: the
            duration alone).
        seed_offset: first episode seed of experiment seed 0 (module docstring).
        render: build the env with ``render_mode="rgb_array"`` so that BenchMARL renders
            its evaluation rollouts (environment 0; slow).
    """

    preset: str
    overrides: dict[str, Any]
    controller: str | None = "ppc"
    info_level: str = "minimal"
    max_steps: int | None = None
    seed_offset: int = TRAIN_SEED
    render: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.preset, str):
            raise ValueError(f"preset must be a preset name; got {self.preset!r}")
        if not isinstance(self.overrides, Mapping):
            raise ValueError(
                f"overrides must be a dict of dotted scenario overrides; got {self.overrides!r}"
            )
        self.overrides = dict(self.overrides)
        if self.info_level not in INFO_LEVELS:
            raise ValueError(f"info_level must be one of {INFO_LEVELS}; got {self.info_level!r}")
        self.max_steps = check_step_limit("max_steps", self.max_steps)
        self.seed_offset = check_seed("seed_offset", self.seed_offset)
        if not isinstance(self.render, bool):
            raise ValueError(f"render must be true or false; got {self.render!r}")
        scenario_config(self.preset, self.overrides)  # the scenario builds (ValueError)

    def episode_steps(self) -> int:
        """Env steps of one episode: ``sim.duration``'s, or ``max_steps`` if fewer."""
        steps = scenario_config(self.preset, self.overrides).sim.max_steps
        return steps if self.max_steps is None else min(steps, self.max_steps)


def task_config(name: str) -> dict[str, Any]:
    """The default configuration (a dict of :class:`TaskConfig`'s fields) of the task
    ``name`` of :data:`formation_env.tasks.TASKS`."""
    task = formation_task(name)
    return asdict(TaskConfig(preset=task.preset, overrides=task.settings()))


def _checked(config: Mapping[str, Any]) -> dict[str, Any]:
    """``config`` as :class:`TaskConfig` checks it; ValueError naming unknown fields."""
    known = {f.name for f in fields(TaskConfig)}
    unknown = sorted(set(config) - known)
    if unknown:
        raise ValueError(f"unknown task config fields {unknown}; the fields are {sorted(known)}")
    missing = [name for name in ("preset", "overrides") if name not in config]
    if missing:
        raise ValueError(f"task config lacks the fields {missing}")
    return asdict(TaskConfig(**config))


def _read_yaml(path: str | Path) -> dict[str, Any]:
    """A task YAML file's fields (a mapping; Hydra's ``defaults:`` list dropped, as
    BenchMARL does)."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a task config must be a mapping; got {type(data).__name__}")
    data.pop("defaults", None)
    return data


def _only(spec: Composite, key: tuple[str, ...]) -> Composite:
    """``spec`` (cloned) with the entry ``key`` alone (its parents kept, their other
    entries dropped)."""
    spec = spec.clone()
    node = spec
    for part in key:
        for other in [k for k in node.keys() if k != part]:
            del node[other]
        node = node[part]
    return spec


class FormationTaskClass(TaskClass):
    """A formation_env task for BenchMARL (module docstring); ``config`` holds the fields
    of :class:`TaskConfig`. Build one with :class:`FormationTask` or :func:`get_task`."""

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        super().__init__(name=name, config=_checked(config or {}))

    def _options(self) -> TaskConfig:
        return TaskConfig(**self.config)

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError(
                "formation_env tasks have continuous actions only (wheel "
                "torques); use an algorithm with continuous actions"
            )
        opts = self._options()
        env_seed = (
            None
            if seed is None
            else opts.seed_offset + EXPERIMENT_SEED_STRIDE * check_seed("seed", seed)
        )
        return functools.partial(
            make,
            opts.preset,
            api="torchrl",
            num_envs=num_envs,
            controller=opts.controller,
            info_level=opts.info_level,
            max_episode_steps=opts.max_steps,
            render_mode="rgb_array" if opts.render else None,
            seed=env_seed,
            device=device,
            **opts.overrides,
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        """The env provides a centralised ``"state"`` (for BenchMARL versions that ask)."""
        return True

    def has_render(self, env: EnvBase) -> bool:
        return bool(self.config["render"])

    def max_steps(self, env: EnvBase) -> int:
        return self._options().episode_steps()

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        followers = env.full_action_spec_unbatched[GROUP, "action"].shape[0]
        return {GROUP: robot_names(followers)[1:]}

    def observation_spec(self, env: EnvBase) -> Composite:
        return _only(env.full_observation_spec_unbatched, (GROUP, "observation"))

    def info_spec(self, env: EnvBase) -> Composite | None:
        return _only(env.full_observation_spec_unbatched, (GROUP, "info"))

    def state_spec(self, env: EnvBase) -> Composite | None:
        return _only(env.full_observation_spec_unbatched, ("state",))

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME


class FormationTask(Task):
    """The tasks of :data:`formation_env.tasks.TASKS` as BenchMARL's task enum: member
    ``FAULTS_HEAVY`` is task ``"faults-heavy"``. ``get_from_yaml()`` (no path) and
    ``get_task()`` give the task's default configuration (:func:`task_config`); a config or
    a YAML file given replaces the fields it names."""

    DEFAULT = None
    FAULTS_HEAVY = None
    OBSTACLES_SIMULTANEOUS = None
    OBSTACLE_BEHIND = None
    CHAIN_4 = None
    LARGE = None

    @staticmethod
    def associated_class() -> type[FormationTaskClass]:
        return FormationTaskClass

    @property
    def task_name(self) -> str:
        """The name in :data:`formation_env.tasks.TASKS` (``"faults-heavy"``)."""
        return self.name.lower().replace("_", "-")

    def default_config(self) -> dict[str, Any]:
        """The task's default configuration (:func:`task_config`)."""
        return task_config(self.task_name)

    def get_task(self, config: dict[str, Any] | None = None) -> FormationTaskClass:
        """The task, with ``config``'s fields in place of the defaults'."""
        return FormationTaskClass(
            name=self.name, config={**self.default_config(), **(config or {})}
        )

    def get_from_yaml(self, path: str | Path | None = None) -> FormationTaskClass:
        """The task with its default configuration, or with the fields of the YAML file
        ``path`` in place of the defaults' (BenchMARL's ``defaults:`` list is ignored)."""
        return self.get_task(None if path is None else _read_yaml(path))


def get_task(name: str, config: dict[str, Any] | None = None) -> FormationTaskClass:
    """The BenchMARL task ``name`` (``"faults-heavy"``, or the member name
    ``"FAULTS_HEAVY"``), with ``config``'s fields in place of the defaults'."""
    member = str(name).upper().replace("-", "_")
    if member not in FormationTask.__members__:
        raise ValueError(f"task must be one of {tuple(TASKS)}; got {name!r}")
    return FormationTask.__members__[member].get_task(config)


__all__ = [
    "ENV_NAME",
    "EXPERIMENT_SEED_STRIDE",
    "FormationTask",
    "FormationTaskClass",
    "TaskConfig",
    "get_task",
    "task_config",
]
