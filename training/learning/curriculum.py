"""A curriculum of episodes for ``formation train``: the ``curriculum`` section of a run
config.

``stages`` is a list of ``{until: U, overrides: {dotted field: value}}`` with ``U`` rising
in (0, 1]: while the run has fewer than ``U x train.total_timesteps`` timesteps, the
episodes that start are sampled with that stage's overrides (fields of
:data:`formation_env.scenario.EPISODE_FIELDS`, which only the sampling at reset reads:
``obstacles.stagger``, ``obstacles.encounter_time``, ``obstacles.lateral_offset``); from
the last ``until`` on, with the task's own configuration. Episodes running when a stage
ends finish as they started. ``[]`` (the default): no curriculum.

The stage is chosen when a rollout starts (where checkpoints are written, after the PPO
update) from the run's timesteps alone, and the first episodes are sampled in stage 0, so a
resumed run continues bit for bit. The model's evaluation sidecar holds the task's
configuration, never a stage's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

DEFAULTS: dict[str, Any] = {"stages": []}


def check_curriculum(section: Mapping[str, Any], config: Any = None) -> list[dict[str, Any]]:
    """The ``curriculum`` section checked (against the run's scenario ``config``, an
    :class:`formation_env.config.EnvConfig`, when given; else the override names only):
    the stages as plain dicts. ValueError naming the field (``curriculum.stages[i].until``
    ...) and what it allows."""
    from formation_env.config import EnvConfig
    from formation_env.scenario import episode_config

    if config is None:
        config = EnvConfig()

    stages = section.get("stages")
    if not isinstance(stages, list):
        raise ValueError(f"curriculum.stages must be a list of stages; got {stages!r}")
    out, last = [], 0.0
    for i, stage in enumerate(stages):
        where = f"curriculum.stages[{i}]"
        if not isinstance(stage, Mapping) or set(stage) != {"until", "overrides"}:
            raise ValueError(f"{where} must be a mapping of until and overrides; got {stage!r}")
        until = stage["until"]
        if (
            isinstance(until, bool)
            or not isinstance(until, (int, float))
            or not last < until <= 1.0
        ):
            raise ValueError(
                f"{where}.until must be a number in ({last:g}, 1] (rising fractions of "
                f"train.total_timesteps); got {until!r}"
            )
        try:
            episode_config(config, stage["overrides"])
        except ValueError as e:
            raise ValueError(f"{where}.overrides: {e}") from None
        out.append({"until": float(until), "overrides": dict(stage["overrides"])})
        last = float(until)
    return out


def stage_index(stages: Sequence[Mapping[str, Any]], timesteps: int, total: int) -> int:
    """The stage a run is in after ``timesteps`` of ``total``; ``len(stages)``: past them."""
    for i, stage in enumerate(stages):
        if timesteps < stage["until"] * total:
            return i
    return len(stages)


def stage_overrides(stages: Sequence[Mapping[str, Any]], timesteps: int, total: int) -> dict:
    """The episode overrides after ``timesteps`` of ``total`` (``{}`` past the stages)."""
    i = stage_index(stages, timesteps, total)
    return dict(stages[i]["overrides"]) if i < len(stages) else {}


class CurriculumStage(BaseCallback):
    """Sets the simulator's episode overrides of the run's stage at the start of training
    and of every rollout; logs ``curriculum/stage``."""

    def __init__(self, stages: Sequence[Mapping[str, Any]], total: int) -> None:
        super().__init__()
        self.stages, self.total = list(stages), int(total)

    def _apply(self) -> None:
        from training.learning.ppo import base_env

        steps = int(self.model.num_timesteps)
        sim = base_env(self.model.get_env()).sim
        sim.set_episode_overrides(stage_overrides(self.stages, steps, self.total))
        self.logger.record("curriculum/stage", stage_index(self.stages, steps, self.total))

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        return True


__all__ = [
    "DEFAULTS",
    "CurriculumStage",
    "check_curriculum",
    "stage_index",
    "stage_overrides",
]
