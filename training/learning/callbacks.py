"""The stable-baselines3 callbacks of ``formation train`` (training/learning/train.py).

- :class:`RolloutBoundaryCheckpoint`: checkpoints at rollout boundaries only (right after a
  PPO update, before the next rollout), so that a checkpoint never holds half a rollout
  and a resumed run continues bit for bit;
- :class:`RolloutMetrics`: per-rollout formation metrics and throughput for TensorBoard;
- :class:`TqdmProgress`: a tqdm progress bar over timesteps.

:func:`make_callbacks` builds the list one training session uses.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback

from training.learning.checkpoints import CHECKPOINT_PREFIX

SaveCheckpoint = Callable[[Any, Path, dict[str, Any], float, float], Any]
"""``save(model, out, cfg, wall_clock_before, segment_start)``: writes one checkpoint."""


class RolloutBoundaryCheckpoint(CheckpointCallback):
    """SB3's CheckpointCallback, but saving when a rollout *starts* (after the previous
    PPO update) once ``save_freq`` timesteps have passed since the last save, and at
    the end of training; see training/learning/train.py."""

    def __init__(
        self,
        save_freq: int,
        out: Path,
        cfg: dict[str, Any],
        start_steps: int,
        wall_clock_before: float,
        segment_start: float,
        save: SaveCheckpoint,
    ) -> None:
        super().__init__(
            save_freq=save_freq,
            save_path=str(out / "checkpoints"),
            name_prefix=CHECKPOINT_PREFIX,
            save_vecnormalize=True,
        )
        self.out, self.cfg, self.save = out, cfg, save
        self.wall_clock_before, self.segment_start = wall_clock_before, segment_start
        self.last_saved = start_steps

    def _save(self) -> None:
        self.save(self.model, self.out, self.cfg, self.wall_clock_before, self.segment_start)
        self.last_saved = self.model.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps - self.last_saved >= self.save_freq:
            self._save()

    def _on_training_end(self) -> None:
        if self.model.num_timesteps != self.last_saved:
            self._save()


class RolloutMetrics(BaseCallback):
    """Per-rollout formation metrics and throughput for TensorBoard: mean cost per
    follower step (constraint violations), mean |distance error| [m], mean
    |bearing error| [rad], formation-episodes ended, follower-steps/s, env-steps/s."""

    def __init__(self, num_envs: int, wall_clock_before: float, segment_start: float) -> None:
        super().__init__()
        self.num_envs = num_envs  # formations (each with F followers = F SB3 envs)
        self.wall_clock_before, self.segment_start = wall_clock_before, segment_start

    def _on_rollout_start(self) -> None:
        self.t0 = time.time()
        self.n0 = self.model.num_timesteps
        self.cost = 0.0
        self.abs_ed = 0.0
        self.abs_ep = 0.0
        self.count = 0
        self.ends = 0

    def _on_step(self) -> bool:
        vec_norm = self.model.get_vec_normalize_env()
        obs = np.asarray(
            self.locals["new_obs"] if vec_norm is None else vec_norm.get_original_obs()
        )
        self.abs_ed += float(np.abs(obs[:, 0]).sum())
        self.abs_ep += float(np.abs(np.arctan2(obs[:, 1], obs[:, 2])).sum())
        self.cost += sum(i["cost"] for i in self.locals["infos"])
        self.count += obs.shape[0]
        self.ends += int(self.locals["dones"].sum())
        return True

    def _on_rollout_end(self) -> None:
        env = self.model.get_env()
        assert env is not None
        f = env.num_envs // self.num_envs
        dt = max(time.time() - self.t0, 1e-9)
        n = self.model.num_timesteps - self.n0
        rec = self.logger.record
        rec("formation/cost_per_step", self.cost / max(self.count, 1))
        rec("formation/abs_distance_error", self.abs_ed / max(self.count, 1))
        rec("formation/abs_bearing_error", self.abs_ep / max(self.count, 1))
        rec("formation/episodes_ended", self.ends // max(f, 1))
        rec("time/rollout_follower_steps_per_s", n / dt)
        rec("time/rollout_env_steps_per_s", n / f / dt)
        rec("time/wall_clock_s", self.wall_clock_before + time.time() - self.segment_start)


class TqdmProgress(BaseCallback):
    """A tqdm progress bar over timesteps (SB3's own needs ``rich`` as well)."""

    def __init__(self, desc: str) -> None:
        super().__init__()
        self.desc = desc

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        total = self.locals["total_timesteps"]
        self.bar = tqdm(
            total=total,
            initial=self.model.num_timesteps,
            unit="step",
            dynamic_ncols=True,
            mininterval=5.0,
            desc=self.desc,
        )

    def _on_step(self) -> bool:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        self.bar.update(self.model.num_timesteps - self.bar.n)
        self.bar.close()


def make_callbacks(
    out: Path,
    cfg: dict[str, Any],
    start_steps: int,
    wall_clock_before: float,
    segment_start: float,
    save: SaveCheckpoint,
) -> list[BaseCallback]:
    """The callbacks of one training session: checkpoints every
    ``train.checkpoint_every`` timesteps through ``save``, the rollout metrics, the
    multiplier (and cost critic) updates of ``constraint.lagrangian``, the stages of
    ``curriculum``, and the progress bar when ``train.progress_bar`` is on."""
    every = int(cfg["train"]["checkpoint_every"])
    cbs: list[BaseCallback] = [
        RolloutBoundaryCheckpoint(
            every, out, cfg, start_steps, wall_clock_before, segment_start, save
        ),
        RolloutMetrics(int(cfg["env"]["num_envs"]), wall_clock_before, segment_start),
    ]
    if cfg["constraint"]["lagrangian"]:
        from training.learning.cost_critic import CostCriticUpdate
        from training.learning.lagrangian import MultiplierUpdate

        cbs.append(CostCriticUpdate() if cfg["constraint"]["cost_critic"] else MultiplierUpdate())
    if cfg["curriculum"]["stages"]:
        from training.learning.curriculum import CurriculumStage

        total = int(cfg["train"]["total_timesteps"])
        cbs.append(CurriculumStage(cfg["curriculum"]["stages"], total))
    if cfg["train"]["progress_bar"]:
        cbs.append(TqdmProgress(cfg["name"]))
    return cbs


__all__ = ["RolloutBoundaryCheckpoint", "RolloutMetrics", "TqdmProgress", "make_callbacks"]
