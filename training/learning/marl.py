"""MAPPO / IPPO / MASAC through BenchMARL on a formation task, and the trained actor exported as a
policy of ``formation eval`` (:mod:`training.evaluation.marl_policy`).

::

    python -m training.learning.marl train --task faults-heavy --algorithm mappo --seed 0 \\
        --frames 1200000 --out runs/mappo_s0
    formation eval --task faults-heavy --policy runs/mappo_s0/policy.json

``train`` needs the ``benchmarl`` extra (BenchMARL 1.5.2, torchrl 0.11); the evaluation
needs torch only. It builds a BenchMARL ``Experiment`` from the shipped task class
(:mod:`formation_env.integrations.benchmarl`: the task's default config, i.e. torque
residuals in [-1, 1] on the PPC, ``residual`` mode), BenchMARL's default MAPPO / IPPO /
MASAC config, its default MLP (``MlpConfig``: [256, 256], Tanh) for the actor and the critic,
parameters shared over the followers, on the CPU with ``torch.set_num_threads(1)``. The
experiment settings are BenchMARL's defaults (``ExperimentConfig.get_from_yaml()``)
except :func:`experiment_config`'s: the frame budget ``--frames`` (``max_n_frames``), the
loggers (``csv``: the default adds wandb), the output folder ``--out``, a checkpoint at
the end, the batch flags when given (the ``on_policy_*`` fields, or ``off_policy_*`` for
MASAC, whose replay buffer is also capped at the run's frames). Every setting that
differs from BenchMARL's default is listed in ``policy.json`` (``benchmarl.non_default``).

``--out DIR`` receives BenchMARL's experiment folder (``DIR/<algorithm>_<task>_mlp__...``:
its csv logs, the json of its evaluations, ``config.pkl`` and the final checkpoint) and,
at the end, ``DIR/policy.pt`` and ``DIR/policy.json`` (:mod:`training.evaluation.marl_policy`; the
JSON also records the algorithm, seed, frames, wall time, frames/s, the versions and the
git commit with a dirty flag). The export is checked before the command ends: the
exported policy's action equals BenchMARL's deterministic action on the observations of a
short rollout (``export_check`` in the JSON).

``--set KEY=VALUE`` (repeatable) changes the task's scenario: ``--set
action.mode=reference`` trains in the reference interface (the commanded offsets of the
formation reference, tracked by the PPC) instead of the torque residual, and
``reward.*`` fields change what is learned. The interface fields (``action.*``,
``observation.*``) are recorded in ``policy.json`` and imposed again at evaluation; the
reward fields are not.

Errors in the arguments (an unknown task, ``--frames`` < 1 or below one batch, batch
sizes that do not divide, an ``--out`` that is a file or already holds a policy) are one
line naming the flag, exit code 2, before anything is built.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from training.evaluation.marl_policy import POLICY_FILE
from training.learning.marl_export import configs, export

ALGORITHMS = ("mappo", "ippo", "masac")
OFF_POLICY = ("masac",)
"""The off-policy algorithms of :data:`ALGORITHMS` (a replay buffer; the batch flags set
BenchMARL's ``off_policy_*`` fields)."""
BENCHMARL_DEFAULTS = {
    "on_policy_collected_frames_per_batch": 6000,
    "on_policy_n_envs_per_worker": 10,
    "on_policy_minibatch_size": 400,
    "on_policy_n_minibatch_iters": 45,
    "off_policy_collected_frames_per_batch": 6000,
    "off_policy_n_envs_per_worker": 10,
    "off_policy_train_batch_size": 128,
    "off_policy_n_optimizer_steps": 1000,
    "evaluation_interval": 120_000,
    "evaluation_episodes": 10,
}
"""BenchMARL 1.5.2's ``base_experiment.yaml`` values of the batch flags (the flags'
defaults; ``tests/train/test_marl.py`` checks them against the installed BenchMARL)."""
FLAGS = {
    "frames_per_batch": (
        "on_policy_collected_frames_per_batch",
        "off_policy_collected_frames_per_batch",
    ),
    "envs": ("on_policy_n_envs_per_worker", "off_policy_n_envs_per_worker"),
    "minibatch_size": ("on_policy_minibatch_size", "off_policy_train_batch_size"),
    "minibatch_iters": ("on_policy_n_minibatch_iters", "off_policy_n_optimizer_steps"),
    "eval_interval": ("evaluation_interval", "evaluation_interval"),
    "eval_episodes": ("evaluation_episodes", "evaluation_episodes"),
}
"""Batch flags (argparse names) -> the ``ExperimentConfig`` field each sets, for on-policy
and for off-policy algorithms."""
FLAG_HELP = {
    "frames_per_batch": "frames collected per iteration",
    "envs": "batched environments of the collection",
    "minibatch_size": "frames per PPO minibatch (off-policy: per sampled training batch)",
    "minibatch_iters": "passes over the batch per iteration (off-policy: optimizer steps)",
    "eval_interval": "frames between BenchMARL's evaluations, a multiple of "
    "--frames-per-batch; 0: none",
    "eval_episodes": "episodes of each of BenchMARL's evaluations",
}


def batch_fields(algorithm: str) -> dict[str, str]:
    """Batch flag -> the ``ExperimentConfig`` field it sets for ``algorithm``."""
    return {flag: pair[algorithm in OFF_POLICY] for flag, pair in FLAGS.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m training.learning.marl",
        description="MAPPO / IPPO / MASAC with BenchMARL on a formation task; exports the actor "
        "for `formation eval --policy DIR/policy.json`",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    tr = sub.add_parser("train", help="train and export (needs the benchmarl extra)")
    tr.add_argument("--task", required=True, help="a task of `formation tasks`")
    tr.add_argument("--algorithm", required=True, choices=ALGORITHMS)
    tr.add_argument("--seed", type=int, required=True, help="experiment seed >= 0")
    tr.add_argument(
        "--frames", type=int, required=True, help="frame budget (env steps x environments)"
    )
    tr.add_argument("--out", required=True, help="output folder (created)")
    tr.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a dotted scenario override over the task's (repeatable; e.g. "
        "action.mode=reference for the reference interface, reward.w_slot=1.0); the "
        "interface fields (action.*, observation.*) are imposed again at evaluation",
    )
    for flag, (on, off) in FLAGS.items():  # the batch flags, BenchMARL's values as defaults
        same = BENCHMARL_DEFAULTS[on] == BENCHMARL_DEFAULTS[off]
        default = f"{BENCHMARL_DEFAULTS[on]}" + (
            "" if same else f"; off-policy {BENCHMARL_DEFAULTS[off]}"
        )
        tr.add_argument(
            "--" + flag.replace("_", "-"),
            type=int,
            default=None,
            help=f"{FLAG_HELP[flag]} (BenchMARL's default {default})",
        )
    return parser


def with_defaults(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with every batch flag left out set to BenchMARL's default for the
    algorithm's family (on- or off-policy)."""
    for flag, field in batch_fields(args.algorithm).items():
        if getattr(args, flag) is None:
            setattr(args, flag, BENCHMARL_DEFAULTS[field])
    return args


def check_args(args: argparse.Namespace) -> None:
    """The arguments of ``train``, before anything is built: UserError naming the flag."""
    from formation_env.tasks import TASKS
    from training.common.errors import UserError, check_output_dir

    if args.task not in TASKS:
        raise UserError(f"--task: unknown task {args.task!r}; one of {', '.join(TASKS)}")
    try:
        task_overrides(args)
    except UserError:
        raise
    except ValueError as e:
        raise UserError(f"--set: {e}") from None
    if args.seed < 0:
        raise UserError(f"--seed must be an integer >= 0; got {args.seed}")
    for flag in ("frames", "frames_per_batch", "envs", "minibatch_size", "minibatch_iters"):
        if getattr(args, flag) < 1:
            name = "--" + flag.replace("_", "-")
            raise UserError(f"{name} must be an integer >= 1; got {getattr(args, flag)}")
    fpb = args.frames_per_batch
    if args.frames < fpb:
        raise UserError(f"--frames {args.frames} is less than one batch (--frames-per-batch {fpb})")
    if fpb % args.envs:
        raise UserError(
            f"--frames-per-batch {fpb} must be a multiple of --envs {args.envs} (every "
            "environment steps the same number of times)"
        )
    if args.minibatch_size > fpb and args.algorithm not in OFF_POLICY:
        raise UserError(f"--minibatch-size {args.minibatch_size} exceeds --frames-per-batch {fpb}")
    if args.eval_interval < 0 or (args.eval_interval and args.eval_interval % fpb):
        raise UserError(
            f"--eval-interval must be 0 or a multiple of --frames-per-batch {fpb}; got "
            f"{args.eval_interval}"
        )
    if args.eval_episodes < 1:
        raise UserError(f"--eval-episodes must be an integer >= 1; got {args.eval_episodes}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out: {out} is a file, not a folder")
    if (out / POLICY_FILE).exists():
        raise UserError(
            f"--out: {out} already holds {POLICY_FILE} (a finished run); choose another folder"
        )
    check_output_dir(str(out), "--out")


def task_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario overrides of the run's BenchMARL task: the task's (its judging
    settings) with ``--set`` over them; ValueError naming the field when the scenario does
    not build (``training.common.errors.UserError`` for a malformed ``--set``). Needs no
    BenchMARL."""
    from formation_env.adapters.common import scenario_config
    from formation_env.tasks import get_task
    from training.common.errors import parse_set

    task = get_task(args.task)
    overrides = {**task.settings(), **parse_set(args.set)}
    scenario_config(task.preset, overrides)  # the scenario builds
    return overrides


def experiment_config(args: argparse.Namespace) -> Any:
    """BenchMARL's default ``ExperimentConfig`` with the run's settings: the frame budget,
    the batch flags, CPU, csv logs only, ``--out`` as the save folder and a checkpoint at
    the end."""
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames, cfg.max_n_iters = int(args.frames), None
    for flag, field in batch_fields(args.algorithm).items():
        value = int(getattr(args, flag))
        if flag == "eval_interval" and value == 0:
            cfg.evaluation = False  # the interval stays BenchMARL's (not read)
            continue
        setattr(cfg, field, value)
    if args.algorithm in OFF_POLICY:  # a buffer no larger than the run's frames keeps every
        # frame as BenchMARL's 1M does when frames <= 1M, without allocating the rest
        cfg.off_policy_memory_size = min(int(cfg.off_policy_memory_size), int(args.frames))
    cfg.loggers = ["csv"]  # the default adds wandb (an online service, not installed)
    cfg.save_folder = str(Path(args.out).resolve())
    cfg.checkpoint_at_end = True  # BenchMARL's own checkpoint too (Experiment reload)
    return cfg


def build_experiment(args: argparse.Namespace) -> Any:
    """The BenchMARL ``Experiment`` of the checked arguments (not run yet)."""
    from benchmarl.experiment import Experiment

    from formation_env.integrations.benchmarl import get_task

    algo, model, critic = configs(args.algorithm)
    return Experiment(
        task=get_task(args.task, {"overrides": task_overrides(args)}),
        algorithm_config=algo,
        model_config=model,
        critic_model_config=critic,
        seed=int(args.seed),
        config=experiment_config(args),
    )


def train(args: argparse.Namespace) -> Path:
    """Run the checked ``train`` arguments: the experiment, then :func:`export`."""
    import torch

    torch.set_num_threads(1)
    experiment = build_experiment(args)
    fpb = args.frames_per_batch
    iters = -(-args.frames // fpb)
    print(
        f"{args.algorithm} on {args.task}, seed {args.seed}: {iters} iterations of {fpb} "
        f"frames ({iters * fpb} frames, {args.envs} environments); output {args.out}",
        flush=True,
    )
    t0 = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - t0
    path = export(experiment, args, wall)
    print(
        f"trained {experiment.total_frames} frames in {wall:.0f} s "
        f"({experiment.total_frames / wall:.0f} frames/s); policy: {path}",
        flush=True,
    )
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (module docstring); 0, or 2 after a one-line error."""
    from training.common.errors import UserError, report

    args = with_defaults(build_parser().parse_args(list(sys.argv[1:] if argv is None else argv)))
    prog = f"python -m training.learning.marl {args.command}"
    try:
        check_args(args)
        try:
            import benchmarl  # noqa: F401
        except ImportError:
            raise UserError(
                "needs BenchMARL: pip install 'formation-env[benchmarl]' (a venv of its own: "
                "it pins torchrl < 0.12)"
            ) from None
    except UserError as exc:
        return report(prog, exc)
    train(args)
    return 0


__all__ = [
    "ALGORITHMS",
    "BENCHMARL_DEFAULTS",
    "OFF_POLICY",
    "batch_fields",
    "build_experiment",
    "build_parser",
    "check_args",
    "experiment_config",
    "main",
    "task_overrides",
    "train",
    "with_defaults",
]

if __name__ == "__main__":
    sys.exit(main())
