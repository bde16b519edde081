"""The suite's multi-agent configurations: MAPPO / IPPO trained with BenchMARL
(:mod:`training.learning.marl`) beside the SB3 runs, evaluated and tabled like them.

A configuration of :data:`MARL` is trained by ``python -m training.suite run`` with
``python -m training.learning.marl train ARGS --seed S --out OUT/<name>-s<S>`` (that needs the
``benchmarl`` extra in the interpreter running the suite); a run is finished when its
``policy.json`` exists, and ``evaluate`` runs that file (torch only) as it runs an SB3
``final_model.zip``. ``ship`` never takes these runs: the shipped models are SB3 zips.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _train_args(
    algorithm: str, frames: int = 360_000, iters: int = 10, sets: tuple[str, ...] = ()
) -> tuple[str, ...]:
    """The ``train`` arguments of a ``faults-heavy`` configuration: the algorithm, its frame
    budget, ``--minibatch-iters`` and ``--set`` overrides."""
    head = ("--task", "faults-heavy", "--algorithm", algorithm, "--frames", str(frames))
    return (*head, "--minibatch-iters", str(iters), *(x for kv in sets for x in ("--set", kv)))


MARL: dict[str, tuple[str, ...]] = {
    # MAPPO (centralised critic on the formation's state), BenchMARL's defaults except the
    # budget (60 iterations of 6000 frames) and 10 instead of 45 minibatch passes per
    # iteration (45 spend 85 % of the time in the update: 233 against 961 frames/s here)
    "mappo_faults_heavy": _train_args("mappo"),
    # IPPO: the same budget and passes, each follower's critic on its own observation only
    "ippo_faults_heavy": _train_args("ippo"),
    # MAPPO in the reference interface (the commanded offsets, +-0.2 m / +-0.1 rad, the
    # integral loop's band, tracked by the PPC) with base_faults_heavy's reward (relative to
    # the PPC alone, the slot term, torque variation and costs): the SB3 residual's set-up
    # without its base policy (BenchMARL composes none), so it starts at the PPC
    "mappo_ref_faults_heavy": _train_args(
        "mappo",
        sets=(
            "action.mode=reference",
            "action.reference_distance=0.2",
            "action.reference_bearing=0.1",
            "observation.controller_state=true",
            "reward.relative=true",
            "reward.distance_scale=0.01",
            "reward.bearing_scale=0.3",
            "reward.w_slot=1.0",
            "reward.slot_scale=1.0",
            "reward.w_smooth=10.0",
            "reward.w_cost=10.0",
            "termination.on_collision=false",
        ),
    ),
    # MASAC (off-policy, centralised critic): BenchMARL's defaults except the budget, 10
    # collections of 6000 frames with 200 optimizer steps each (its 1000 take ~55 ms a
    # step here: 360000 frames would be ~55 CPU-minutes a run)
    "masac_faults_heavy": _train_args("masac", frames=60_000, iters=200),
}
"""Configuration name -> the arguments of ``python -m training.learning.marl train`` (without
``--seed`` and ``--out``)."""


def is_marl(name: str) -> bool:
    """Whether ``name`` is a configuration of :data:`MARL`."""
    return name in MARL


def finished(run: Path) -> bool:
    """Whether the run folder holds a finished run (SB3: ``summary.json``; MARL:
    ``policy.json``)."""
    return (run / "summary.json").exists() or (run / "policy.json").exists()


def policy_of(run: Path) -> Path:
    """The file ``formation eval`` runs for a finished run folder."""
    return run / "policy.json" if (run / "policy.json").exists() else run / "final_model.zip"


def train_command(name: str, seed: int, run: Path) -> list[str]:
    """The command that trains seed ``seed`` of the :data:`MARL` configuration ``name``
    into ``run`` (the SB3 configurations' command is :func:`training.suite.cli.train_command`)."""
    if not is_marl(name):
        raise KeyError(f"suite_marl: {name!r} is not a BenchMARL configuration ({tuple(MARL)})")
    args = [*MARL[name], "--seed", str(seed), "--out", str(run)]
    return [sys.executable, "-m", "training.learning.marl", "train", *args]


def train_info(run: Path) -> dict[str, Any]:
    """The training budget and time of a finished run: ``timesteps`` (follower-steps),
    ``wall_clock_s`` and ``follower_steps_per_s``."""
    if (run / "summary.json").exists():
        summary = json.loads((run / "summary.json").read_text())
        steps, wall = summary["timesteps"], float(summary["wall_clock_chain_s"])
    else:
        doc = json.loads((run / "policy.json").read_text())
        steps = int(doc["frames_collected"]) * int(doc["num_followers"])
        wall = float(doc["wall_time_s"])
    return {
        "timesteps": steps,
        "wall_clock_s": wall,
        "follower_steps_per_s": steps / max(wall, 1e-9),
    }


__all__ = ["MARL", "finished", "is_marl", "policy_of", "train_command", "train_info"]
