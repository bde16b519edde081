"""The ``formation`` command line.

Subcommands::

    formation warmup     compile the numba kernels now (otherwise the first run does)
    formation demo [--scenario NAME] [--out DIR] [--episodes K] [--seed S] [--readme DIR]
        The main job: the paper's PPC on the default scenario; prints the metrics table,
        writes results.json, figures and an animated GIF into --out (default ./demo_out);
        --readme DIR: only the README's two images of episode 0 instead (README_FIGURES).
    formation eval --policy NAME_OR_PATH [--policy ...] --scenario NAME_OR_FILE
                   --episodes K --seed S [--json FILE] [--figures DIR]
        Evaluate reference controllers (any registered controller name: ppc, classical,
        ..., and those of other installed packages; or zero) or saved models (.zip) on the
        same seeds S .. S+K-1.
    formation controllers
        List the registered controllers (formation_env.registry: this project's and those
        other installed packages register through the entry-point group
        formation_env.controllers), each with a one-line description and where it comes
        from; --defaults adds its default config.
    formation scenarios
        List the scenarios (formation_env.scenario_registry): the built-in presets, those
        registered with formation_env.register_scenario and those other installed packages
        declare in the entry-point group formation_env.scenarios, each with a one-line
        description and where it comes from.
    formation tasks
        List the benchmark tasks (a preset, the settings it is judged with, headline metrics);
        `formation eval --task NAME` evaluates on one.
    formation train ...      (delegates to training.learning.train; --backend rllib:
    training.learning.rllib_backend)
    formation sweep ...      (delegates to training.sweeps.sweep; needs the ray extra)
    formation calibrate ...  (delegates to training.studies.calibration: the constant offset or the
                             integral loop on the reference, tuned on training seeds)
    formation bench ...      (delegates to training.bench)
    formation study ...      (delegates to training.studies.study)
    formation plan ...       (delegates to training.suite.planner: the privileged ceiling)

User errors are one line on stderr and exit code 2, found before any work; SIGINT (Ctrl-C)
and SIGTERM end ``eval`` and ``demo`` (and ``train``, training/learning/train.py) with one line and
exit code 130 / 143 (training/common/interrupts.py).
"""

from __future__ import annotations

import argparse
import importlib
import re
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from training.evaluation.eval_table import format_headline, format_table

DELEGATED = {
    "train": (
        "training.learning.train",
        "train PPO / residual PPO policies (see `formation train --help`)",
    ),
    "bench": ("training.bench", "throughput benchmarks (see `formation bench --help`)"),
    "study": (
        "training.studies.study",
        "the 100-episode evidence study of docs/results.md (see `formation study --help`)",
    ),
    "sweep": (
        "training.sweeps.sweep",
        "evaluation sweeps as Ray tasks, local or on a cluster "
        "(needs the ray extra; see `formation sweep --help`)",
    ),
    "calibrate": (
        "training.studies.calibration",
        "the constant reference offset or the integral "
        "loop on the reference that serves a task best, "
        "on training seeds (a policy file)",
    ),
    "sensitivity": (
        "training.studies.sensitivity",
        "the sensitivity map of the PPC over tuning and geometry (docs/sensitivity.md)",
    ),
    "plan": (
        "training.suite.planner",
        "the PRIVILEGED planner (it sees the whole simulator): the "
        "ceiling of a task in the reference interface, not a "
        "controller",
    ),
}


# --------------------------------------------------------------------------- helpers
def _parse_set(items: Sequence[str] | None) -> dict[str, Any]:
    """``KEY=VALUE`` strings -> dotted overrides; VALUE is parsed as YAML (numbers including
    ``1e-3``, lists, booleans, null); see :func:`training.common.errors.parse_set`."""
    from training.common.errors import parse_set

    return parse_set(items)


def _check_inputs(args: argparse.Namespace, policies: Sequence[str]) -> None:
    """Everything a run of ``eval``/``demo`` reads or writes, checked before it starts:
    the scenario with its overrides, every policy, the output paths, and that no obstacle
    overlaps a follower at the start of an episode (training.common.errors)."""
    from formation_env.presets import resolve
    from training.common import errors

    cfg = resolve(args.scenario)
    overrides = _overrides(args)
    if overrides:
        cfg = cfg.replace(**overrides)
    if getattr(args, "batch_size", None) is not None and args.batch_size < 1:
        raise errors.UserError(f"--batch-size must be >= 1; got {args.batch_size}")
    label = args.scenario if isinstance(args.scenario, str) else cfg.name  # a task's config
    errors.check_policies(policies, label, f"formation {args.command}")
    if args.command == "eval":
        errors.check_output_file(args.json, "--json")
        if args.figures is not None:
            errors.check_output_dir(args.figures, "--figures")
    else:
        flag = "--out" if getattr(args, "readme", None) is None else "--readme"
        errors.check_output_dir(args.out, flag)
    errors.check_episodes_start_clear(cfg, range(args.seed, args.seed + args.episodes))


def _safe_name(label: str) -> str:
    name = Path(label).stem if label.endswith(".zip") else label
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "policy"


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    ov = _parse_set(getattr(args, "set", None))
    if getattr(args, "duration", None) is not None:
        ov["sim.duration"] = float(args.duration)
    return ov


# --------------------------------------------------------------------------- commands
def cmd_scenarios(args: argparse.Namespace) -> int:
    from formation_env import scenario_registry

    for row in scenario_registry.scenarios():
        print(f"{row.name:18s} {row.description}  [{row.source}]")
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    import json

    from formation_env import registry

    for row in registry.controllers():
        print(f"{row.name:18s} {row.description}  [{row.source}]")
        if args.defaults and row.default_config is not None:
            print(f"{'':18s} defaults: {json.dumps(row.default_config, sort_keys=True)}")
    return 0


def cmd_tasks(args: argparse.Namespace) -> int:
    from formation_env.tasks import TASKS

    for task in TASKS.values():
        settings = ", ".join(f"{k}={v}" for k, v in task.settings().items())
        print(
            f"{task.name:24s} {task.description}\n{'':24s} preset {task.preset}; {settings}; "
            f"seeds {task.seed}..{task.seed + task.episodes - 1}\n{'':24s} headline: "
            f"{', '.join(task.headline)}"
        )
    return 0


def _resolve_task(args: argparse.Namespace, default_episodes: int) -> None:
    """``--task NAME``: the task's scenario, episodes and seeds unless given (eval)."""
    task_name = getattr(args, "task", None)
    if task_name is None:
        if getattr(args, "scenario", None) is None:
            raise ValueError(
                "give --scenario NAME_OR_FILE or --task NAME (`formation tasks` lists the tasks)"
            )
        args.episodes = default_episodes if args.episodes is None else args.episodes
        args.seed = 0 if args.seed is None else args.seed
        return
    from formation_env.tasks import get_task

    if getattr(args, "scenario", None) is not None:
        raise ValueError("--task and --scenario exclude each other (a task names its scenario)")
    task = get_task(task_name)
    args.scenario = task.config()
    args.episodes = task.episodes if args.episodes is None else args.episodes
    args.seed = task.seed if args.seed is None else args.seed
    args.task_headline = task.headline


def _run_eval(
    policies: Sequence[str], args: argparse.Namespace, record: bool, command: str
) -> tuple[dict[str, Any], list[dict[str, Any]], float]:
    from training.evaluation.evaluate import evaluate_many

    t0 = time.perf_counter()
    doc, raw = evaluate_many(
        policies,
        args.scenario,
        args.episodes,
        args.seed,
        batch_size=args.batch_size,
        record=record,
        overrides=_overrides(args) or None,
        progress=not args.no_progress,
        command=command,
    )
    return doc, raw, time.perf_counter() - t0


def cmd_eval(args: argparse.Namespace, command: str) -> int:
    from training.common.jsonio import write_json
    from training.evaluation.results import save_record

    _resolve_task(args, default_episodes=16)
    _check_counts(args)
    _check_seed_range(args)
    _check_inputs(args, args.policy)
    doc, raw, seconds = _run_eval(
        args.policy, args, record=args.figures is not None, command=command
    )
    if args.task is not None:
        doc["task"] = args.task
        for r in doc["results"]:
            r["scenario"] = r["task"] = args.task
    print(format_table(doc["results"]))
    if args.task is not None:
        print(format_headline(args.task, args.task_headline, doc["results"]))
    print(
        f"evaluated {len(args.policy)} polic{'y' if len(args.policy) == 1 else 'ies'} in "
        f"{seconds:.1f} s"
    )
    if args.json:
        print(f"results: {write_json(doc, args.json)}")
    if args.figures is not None:
        from training.evaluation.figures import write_figures

        t0 = time.perf_counter()
        for r in raw:
            folder = Path(args.figures) / _safe_name(str(r["policy"]))
            write_figures(r["record"], folder, gif=not args.no_gif)
            save_record(r["record"], folder / "episode0.npz")
            print(f"figures ({r['policy']}, episode seed {r['seed']}): {folder}")
        print(f"figures written in {time.perf_counter() - t0:.1f} s")
    return 0


README_FIGURES = ("readme_episode.gif", "readme_funnels.png")
"""The README's images, written by ``formation demo --scenario faults-heavy --readme
docs/figures``: the episode animation (kept small for a web page) and the tracking errors
inside their prescribed-performance funnels."""


def write_readme_figures(rec: Mapping[str, Any], out: Path, gif: bool = True) -> list[Path]:
    """:data:`README_FIGURES` of one recorded episode into ``out``: an animation of at most
    80 frames of 560 x 300 pixels (150 ms each) and the funnel figure at 110 dpi."""
    from training.evaluation.figures import animate, plot_errors

    written: list[Path] = []
    if gif:
        path = animate(rec, out / README_FIGURES[0], 80, frame_duration_ms=150, size=(560, 300))
        written += [] if path is None else [path]
    return written + plot_errors(rec, out / README_FIGURES[1], dpi=110)


def cmd_demo(args: argparse.Namespace, command: str) -> int:
    from training.evaluation.figures import start_worker

    if args.readme is not None:  # the README's images instead of --out's files
        args.out = args.readme
    out = Path(args.out)
    args.batch_size = None
    _check_seed_range(args)
    _check_inputs(args, [args.policy])
    if args.readme is not None:
        return _demo(args, command, out, None)
    worker = start_worker()  # its imports overlap the simulation; it draws the GIF later
    try:
        return _demo(args, command, out, worker)
    except BaseException:  # e.g. SIGINT: do not wait for the figures it is drawing
        if worker is not None:
            _stop_worker(worker)
            worker = None
        raise
    finally:
        if worker is not None:
            worker.shutdown()


def _stop_worker(worker: Any) -> None:
    """Shut the figure worker (a ProcessPoolExecutor) down without waiting for its work:
    pending jobs are cancelled, its process is terminated."""
    processes = list((getattr(worker, "_processes", None) or {}).values())
    worker.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()


def _demo(args: argparse.Namespace, command: str, out: Path, worker: Any) -> int:
    from training.common.jsonio import write_json
    from training.evaluation.figures import write_figures
    from training.evaluation.results import save_record

    print(
        f"formation demo: the adaptive PPC (paper eqs. (8)-(23)) on scenario "
        f"{args.scenario!r}, {args.episodes} episodes (seeds {args.seed}.."
        f"{args.seed + args.episodes - 1}), one batch",
        flush=True,
    )
    _report_warm_up("ppc" if args.policy == "ppc" else None)
    doc, raw, seconds = _run_eval([args.policy], args, record=True, command=command)
    print(format_table(doc["results"]))
    print(f"simulated in {seconds:.1f} s")
    t0 = time.perf_counter()
    if args.readme is not None:
        files = write_readme_figures(raw[0]["record"], out, gif=not args.no_gif)
        print(f"README images in {time.perf_counter() - t0:.1f} s:")
        for f in files:
            print(f"  {f} ({f.stat().st_size / 1024:.0f} KB)")
        return 0
    written = write_figures(raw[0]["record"], out, gif=not args.no_gif, worker=worker)
    save_record(raw[0]["record"], out / "episode0.npz")
    path = write_json(doc, out / "results.json")
    print(f"figures in {time.perf_counter() - t0:.1f} s:")
    for name, files in written.items():
        for f in files:
            print(f"  {name:13s} {f}")
    print(f"  {'record':13s} {out / 'episode0.npz'}")
    print(f"  {'results':13s} {path}")
    return 0


def _report_warm_up(controller: str | None) -> float:
    """Compile or load the kernels (formation_env.warmup) and say how long it took."""
    from formation_env.compiled import jit
    from formation_env.warmup import warm_up

    if not jit.AVAILABLE:
        print("numba not available: the numpy path (about 20x slower per env step)")
        return 0.0
    seconds = warm_up(controller)
    note = (
        " (compiled: the first run after an install; later runs load them from the cache)"
        if seconds > 3.0
        else " (loaded from the cache)"
    )
    print(f"kernels ready in {seconds:.1f} s{note}", flush=True)
    return seconds


def cmd_warmup(args: argparse.Namespace) -> int:
    """Compile (or load) the kernels of the physics alone and of the PPC env step."""
    total = _report_warm_up(None) + _report_warm_up("ppc")
    print(f"warm-up done in {total:.1f} s")
    return 0


def _delegate(name: str, argv: list[str]) -> int:
    module, _ = DELEGATED[name]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            print(
                f"formation {name}: {module} is not available in this installation "
                f"(module {module!r} not found)",
                file=sys.stderr,
            )
            return 2
        if exc.name and exc.name.split(".")[0] in ("stable_baselines3", "torch", "tensorboard"):
            print(
                f"formation {name}: needs the training extra ({exc.name} is missing): "
                "pip install 'formation-env[train]'",
                file=sys.stderr,
            )
            return 2
        if exc.name and exc.name.split(".")[0] == "ray":
            print(
                f"formation {name}: needs the ray extra ({exc.name} is missing): "
                "pip install 'formation-env[ray]'",
                file=sys.stderr,
            )
            return 2
        raise
    try:
        return int(mod.main(argv) or 0)
    except KeyboardInterrupt as exc:  # Ctrl-C: one line, no traceback (exit code 130)
        from training.common import interrupts

        print(
            f"formation {name}: interrupted by {interrupts.signal_name(exc)}",
            file=sys.stderr,
            flush=True,
        )
        return interrupts.exit_code(exc)


def build_parser() -> argparse.ArgumentParser:
    from training.evaluation.policies import policy_names

    parser = argparse.ArgumentParser(
        prog="formation",
        description="Leader-follower formations of uncertain nonholonomic robots with faults: "
        "demo, evaluation, training and benchmarks.",
        epilog="Run `formation COMMAND --help` for the options of a command.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sub.add_parser(
        "scenarios",
        help="list the scenarios (built-in presets, registered and of other installed packages)",
    )
    ctl = sub.add_parser(
        "controllers",
        help="list the registered controllers (built-in and of other installed packages)",
    )
    ctl.add_argument(
        "--defaults", action="store_true", help="also print each controller's default config"
    )
    sub.add_parser("tasks", help="list the benchmark tasks (`formation eval --task NAME`)")
    sub.add_parser(
        "warmup",
        help="compile the numba kernels now (the first run after an "
        "install does it otherwise; later runs load the cache)",
    )

    def common(p: argparse.ArgumentParser, episodes: int | None, what: str = "") -> None:
        p.add_argument(
            "--episodes",
            type=int,
            default=episodes,
            help=f"number of episodes K (default {episodes or what})",
        )
        p.add_argument(
            "--seed",
            type=int,
            default=None if episodes is None else 0,
            help=f"episode k uses seed S + k (default {what or 0})",
        )
        p.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="dotted scenario override, e.g. --set sim.duration=10 "
            "(repeatable; VALUE parsed as YAML)",
        )
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
        p.add_argument("--duration", type=float, default=None, help=argparse.SUPPRESS)

    demo = sub.add_parser(
        "demo", help="run the PPC on the default scenario: metrics, figures, GIF, results JSON"
    )
    demo.add_argument(
        "--scenario", default="default", help="preset name or scenario file (default: default)"
    )
    demo.add_argument("--out", default="demo_out", help="output folder (default ./demo_out)")
    demo.add_argument(
        "--readme",
        default=None,
        metavar="DIR",
        help="instead of --out's files, write only the README's images of episode 0 into "
        f"DIR: {' and '.join(README_FIGURES)} (`formation demo --scenario faults-heavy "
        "--readme docs/figures` makes the README's)",
    )
    demo.add_argument("--policy", default="ppc", help=argparse.SUPPRESS)
    common(demo, episodes=8)

    ev = sub.add_parser("eval", help="evaluate policies on the same seeds; table + JSON")
    ev.add_argument(
        "--policy",
        action="append",
        required=True,
        metavar="NAME_OR_PATH",
        help=f"a policy name ({', '.join(policy_names())}: the registered "
        "controllers, `formation controllers` describes them, and zero), "
        "a saved model .zip, an "
        "RLlib checkpoint folder or a policy file .json of `formation "
        "calibrate` (repeatable)",
    )
    ev.add_argument(
        "--scenario",
        default=None,
        help="scenario name or scenario file (.yaml/.json); `formation scenarios` lists the names",
    )
    ev.add_argument(
        "--task",
        default=None,
        help="a benchmark task instead of --scenario: its "
        "scenario, judging settings, held-out seeds and headline metrics "
        "(`formation tasks` lists them)",
    )
    ev.add_argument("--json", default=None, metavar="FILE", help="write the results JSON")
    ev.add_argument(
        "--figures",
        default=None,
        metavar="DIR",
        help="write figures of episode 0 of every policy into DIR/<policy>/",
    )
    ev.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="environments stepped together (default: all episodes in one "
        "batch; results do not depend on it)",
    )
    common(ev, episodes=None, what="the task's, else 16 episodes from seed 0")

    for name, (_, help_text) in DELEGATED.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATED:
        return _delegate(argv[0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    command = shlex.join(["formation", *argv])
    from training.common import interrupts
    from training.common.errors import report

    prog = f"formation {args.command}"
    with interrupts.signals_interrupt():  # SIGINT, SIGTERM -> KeyboardInterrupt
        try:
            _check_counts(args)
            if args.command == "scenarios":
                return cmd_scenarios(args)
            if args.command == "controllers":
                return cmd_controllers(args)
            if args.command == "tasks":
                return cmd_tasks(args)
            if args.command == "warmup":
                return cmd_warmup(args)
            if args.command == "demo":
                return cmd_demo(args, command)
            if args.command == "eval":
                return cmd_eval(args, command)
        except (
            ValueError,
            OSError,
        ) as exc:  # user errors (training.common.errors): one line, exit 2
            return report(prog, exc)
        except KeyboardInterrupt as exc:  # one line, exit code 130 (SIGINT) / 143 (SIGTERM)
            print(
                f"{prog}: interrupted by {interrupts.signal_name(exc)}", file=sys.stderr, flush=True
            )
            return interrupts.exit_code(exc)
    parser.error(f"unknown command {args.command!r}")
    return 2


MAX_EPISODE_SEED = 2**63 - 1
"""Episode seeds are 64-bit integers: the last one, S + K - 1, must fit."""


def _check_counts(args: argparse.Namespace) -> None:
    """``--episodes`` >= 1 and ``--seed`` >= 0 as given (a task fills them in later,
    :func:`_check_seed_range` checks the result)."""
    from training.common.errors import UserError

    episodes, seed = getattr(args, "episodes", None), getattr(args, "seed", None)
    if episodes is not None and episodes < 1:
        raise UserError(f"--episodes must be an integer >= 1; got {episodes}")
    if seed is not None and seed < 0:
        raise UserError(f"--seed must be an integer >= 0; got {seed}")


def _check_seed_range(args: argparse.Namespace) -> None:
    """The episode seeds ``S .. S + K - 1`` fit in 64 bits."""
    from training.common.errors import UserError

    top = MAX_EPISODE_SEED - (args.episodes - 1)
    if not 0 <= args.seed <= top:
        raise UserError(
            f"--seed must be an integer in [0, {top}] (the episode seeds S .. "
            f"S + K - 1 are 64-bit integers; K = {args.episodes}); got {args.seed}"
        )


if __name__ == "__main__":
    sys.exit(main())
