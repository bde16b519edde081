"""Named benchmark tasks: a preset, the settings it is judged with, and its headline metrics.

A task fixes what a comparison on it means: the scenario (a preset plus overrides), that
every episode runs its full length (termination on collision off, so every collision,
obstacle hit and disconnection is counted, not only the first), the held-out evaluation
seeds (episode k uses seed ``seed + k``; training uses seeds from ``TRAIN_SEED`` on, which
no task evaluates) and the metrics a result on it is read by (the names of
``formation eval``'s results; every headline starts with the success rate and the slot
error, :data:`HEADLINE_FIRST`). ``formation tasks`` lists them; ``formation eval --task
NAME`` evaluates on one.

The tasks are the situations where the paper's controller (the reference) is either at
its best or measured to fail: ``default`` and ``faults-heavy`` (it holds every objective;
the question is whether a learned policy tracks tighter without more chattering),
``obstacles-simultaneous`` and ``obstacle-behind`` (followers collide with each other:
only tree edges are protected), ``chain-4`` and ``large`` (errors grow down a deep tree).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from formation_env.config import EnvConfig
from formation_env.presets import get_preset

TRAIN_SEED = 1_000_000
"""Training episodes (and the calibration of baselines) use seeds from here on; every task
evaluates on seeds below it."""
TEST_SEED = 500_000
"""The test split: the published tables evaluate episode k on seed ``TEST_SEED + k``, once,
at the end. Nothing is tuned or selected on these seeds: baselines are calibrated on
training seeds, models and configurations are chosen on each task's validation seeds
(``Task.seed ..``, also the CLI's default), which lie below ``TEST_SEED``."""

JUDGED = (("termination.on_collision", False),)
"""The settings every task is judged with: episodes run their full length."""


@dataclass(frozen=True)
class Task:
    """One benchmark task.

    Attributes:
        name: the task's name.
        preset: the scenario preset it runs.
        description: one line.
        headline: the result metrics it is read by, most important first.
        overrides: dotted scenario overrides on top of the preset and :data:`JUDGED`.
        episodes: episodes of an evaluation (validation seeds ``seed .. seed + episodes -
            1``; the test split's are ``TEST_SEED ..``).
        seed: first validation seed (the CLI's default).
    """

    name: str
    preset: str
    description: str
    headline: tuple[str, ...]
    overrides: tuple[tuple[str, Any], ...] = ()
    episodes: int = 32
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ValueError(
                f"task {self.name}: episodes must be an integer >= 1; got {self.episodes!r}"
            )
        if not isinstance(self.seed, int) or not 0 <= self.seed <= TEST_SEED - self.episodes:
            raise ValueError(
                f"task {self.name}: seed must leave the validation seeds below "
                f"the test split's {TEST_SEED}; got {self.seed!r}"
            )

    def seeds(self, split: str = "validation") -> tuple[int, int]:
        """(first seed, episodes) of ``split``: "validation" (``seed``, the CLI's default)
        or "test" (:data:`TEST_SEED`, for the published tables only)."""
        if split == "validation":
            return self.seed, self.episodes
        if split == "test":
            return TEST_SEED, self.episodes
        raise ValueError(f"split must be 'validation' or 'test'; got {split!r}")

    def settings(self) -> dict[str, Any]:
        """The dotted overrides the task adds to its preset."""
        return {**dict(JUDGED), **dict(self.overrides)}

    def config(self, **overrides: Any) -> EnvConfig:
        """The task's scenario, plus the caller's dotted ``overrides`` (which win)."""
        return get_preset(self.preset, **{**self.settings(), **overrides})


HEADLINE_FIRST = ("success_rate", "slot_error_rms")
"""Every task's headline starts with these: the share of episodes that held the formation
safely and the world-frame slot error (``formation_env.metrics``), which no trade between
distance and bearing, nor a drive through an obstacle, can improve."""
_TRACKING = (
    *HEADLINE_FIRST,
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
    "connectivity_rate",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
)
_SAFETY = (
    *HEADLINE_FIRST,
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "connectivity_rate",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
)
_DEPTH = (
    *HEADLINE_FIRST,
    "connectivity_rate",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "funnel_violation_rate",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
)

_NO_DETOUR = (("success.slot_error", 0.25),)
"""Tasks with no obstacle on the slots judge success with a slot-error RMS of 0.25 m (8 %
of the 3 m spacing; the PPC holds 0.05-0.10 m there); the others keep the scenario
default of 1.0 m, which admits the detours obstacles force (``formation_env.metrics``)."""

TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task(
            "default",
            "default",
            "paper-like faults, no obstacles: tracking accuracy and "
            "chattering where the paper's setting holds",
            _TRACKING,
            _NO_DETOUR,
        ),
        Task(
            "faults-heavy",
            "faults-heavy",
            "random intermittent faults plus two obstacles: "
            "tracking accuracy under faults, without extra chattering",
            _TRACKING,
        ),
        Task(
            "obstacles-simultaneous",
            "obstacles-simultaneous",
            "two followers meet obstacles "
            "at once and swing into each other (the reference collides in every episode)",
            _SAFETY,
        ),
        Task(
            "obstacle-behind",
            "obstacle-behind",
            "an obstacle on the slot straight behind a "
            "follower's leader, where the avoidance rule aims at it",
            _SAFETY,
        ),
        Task(
            "chain-4",
            "chain-4",
            "a chain of depth 4: errors amplify down the chain",
            _DEPTH,
            _NO_DETOUR,
        ),
        Task("large", "large", "16 followers in two chains of 8 (depth 8)", _DEPTH, _NO_DETOUR),
    )
}


def list_tasks() -> dict[str, str]:
    """Task name -> one-line description."""
    return {name: task.description for name, task in TASKS.items()}


def get_task(name: str) -> Task:
    """The task ``name`` (one of :data:`TASKS`)."""
    if name not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}; got {name!r}")
    return TASKS[name]


__all__ = [
    "HEADLINE_FIRST",
    "JUDGED",
    "TASKS",
    "TEST_SEED",
    "TRAIN_SEED",
    "Task",
    "get_task",
    "list_tasks",
]
