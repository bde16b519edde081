"""The suite's plan: every (configuration, task) the suite trains and judges, the training
seeds, and where the configurations and the shipped models live. Read by the suite's
command line (:mod:`training.suite.cli`) and by :mod:`training.reproduce`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "suite"
MODELS = Path(__file__).resolve().parents[1] / "models"
SEEDS = (0, 1, 2, 3, 4)
"""Training seeds of every configuration (a reviewer's minimum of five)."""
PLAN: tuple[tuple[str, str], ...] = (
    ("base_faults_heavy", "faults-heavy"),
    ("base_obstacle_behind", "obstacle-behind"),
    ("base_obstacles_simultaneous", "obstacles-simultaneous"),
    ("base_large", "large"),
    ("ref_faults_heavy", "faults-heavy"),
    ("ref_obstacles_simultaneous", "obstacles-simultaneous"),
    ("ref_obstacle_behind", "obstacle-behind"),
    ("res_faults_heavy", "faults-heavy"),
    ("res_obstacles_simultaneous", "obstacles-simultaneous"),
    ("res_obstacle_behind", "obstacle-behind"),
    ("pure_faults_heavy", "faults-heavy"),
    ("warm_obstacle_behind", "obstacle-behind"),
    ("warm_obstacles_simultaneous", "obstacles-simultaneous"),
    ("lag_obstacle_behind", "obstacle-behind"),
    ("lag_hi_obstacle_behind", "obstacle-behind"),
    ("lagc_obstacle_behind", "obstacle-behind"),
    ("lagc_lim_obstacle_behind", "obstacle-behind"),
    ("lagc_obstacles_simultaneous", "obstacles-simultaneous"),
    ("lagc_cur_obstacles_simultaneous", "obstacles-simultaneous"),
    ("lagc_faults_heavy", "faults-heavy"),
    ("lagc_loop_obstacle_behind", "obstacle-behind"),
    ("lagc_loop_obstacles_simultaneous", "obstacles-simultaneous"),
    ("lagc_loop_explore_obstacle_behind", "obstacle-behind"),
    ("lagc_large", "large"),
    ("lagc_long_large", "large"),
    ("abl_fh_no_controller_state", "faults-heavy"),
    ("abl_fh_neighbours", "faults-heavy"),
    ("abl_fh_absolute_reward", "faults-heavy"),
    ("abl_fh_half_budget", "faults-heavy"),
    ("mappo_faults_heavy", "faults-heavy"),  # BenchMARL (training.suite.suite_marl)
    ("ippo_faults_heavy", "faults-heavy"),  # BenchMARL
    ("masac_faults_heavy", "faults-heavy"),  # BenchMARL, off-policy
    ("mappo_ref_faults_heavy", "faults-heavy"),  # BenchMARL, reference interface
)
"""(config name under training/configs/suite, the task it is judged on)."""


def selected(label: str, only: Sequence[str] | None) -> bool:
    """Whether ``label`` (a configuration name, or a run's ``<name>-s<seed>``) is among
    those ``--only`` picks: it contains one of the strings (every label when None)."""
    return only is None or any(o in label for o in only)


__all__ = ["CONFIGS", "MODELS", "PLAN", "SEEDS", "selected"]
