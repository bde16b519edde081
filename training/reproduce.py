"""Every table and figure of docs/results.md from committed code, in one command.

    python -m training.reproduce [--dest runs/reproduce] [--runs runs/suite] [--jobs 2]
                                 [--steps NAME ...] [--list] [--dry-run] [--install]

Runs the commands of :data:`STEPS` in order, each in its own process, from a clean
checkout (refused otherwise: results come from committed code only). Every output goes
under ``--dest`` in the layout of the repository (``DEST/docs/results_data/...``,
``DEST/docs/figures/...``), so the tree stays clean while the steps run, and no step reads
another step's half-written output from the tree. ``--install`` copies ``DEST/docs`` over
``docs/`` after the last step succeeds; then ``git diff`` shows what changed.

The learned policies: ``train`` trains every missing run of the configurations
docs/results.md reports (the training seeds of :data:`training.suite.cli.SEEDS`) into
``--runs``; finished runs are kept, so a second call only evaluates. The models the
generalisation table uses are the shipped ones (``training/models/selection.json``,
selected on validation seeds by ``python -m training.suite ship``, which is not a step:
it changes committed files). ``train-marl`` trains the BenchMARL configurations
(:data:`TRAINED_MARL`) and needs the ``benchmarl`` extra in the same environment
(``pip install -e ".[train,benchmarl]"``: BenchMARL pins torchrl 0.11); without it those
runs fail with a one-line error naming the extra, and ``--steps`` can leave the step out.

Wall time on a 2-core machine, roughly: study 10-30 min, sensitivity 25 min, train 3-4 h
(50 runs of 3-13 min, two at a time), train-marl 40 min (5 runs of 5-10 min), ceiling
1 h, evaluations 10-30 min.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

RESULTS = "docs/results_data"
LADDER = f"{RESULTS}/ladder"
TRAINED = ("base_", "lag_", "lagc_", "abl_")  # lagc_ covers lagc_lim_
"""The SB3 suite configurations docs/results.md reports (name prefixes of
training.suite.cli.PLAN)."""
FAULTS_HEAVY_FIRST = ("base_faults_heavy", "abl_fh_", "mappo_", "ippo_", "masac_")
"""The configurations of ``test_faults_heavy.json`` (evaluated in one run with the ceiling);
``lagc_faults_heavy``, trained later, has a document of its own (evaluated without the
planner, whose results for the task are in the first)."""
OBSTACLES_FIRST = (
    "base_obstacle",
    "lag_obstacle_behind",
    "lag_hi_",
    "lagc_obstacle",
    "lagc_lim_",
    "lagc_cur_",
    "lagc_loop_obstacle",
)
"""The configurations of ``test_obstacles.json`` (with the ceiling); the later
``lagc_loop_explore_obstacle_behind`` has a document of its own, as ``lagc_faults_heavy``."""
TRAINED_MARL = ("mappo_", "ippo_", "masac_")
"""Its BenchMARL configurations (training.suite.suite_marl; the ``benchmarl`` extra)."""


def shipped_models() -> tuple[str, ...]:
    """The shipped learned models, one per task, as ``training/models/selection.json``
    (written by ``python -m training.suite ship``) lists them."""
    import json

    selection = Path(__file__).resolve().parent / "models" / "selection.json"
    tasks = json.loads(selection.read_text())["tasks"]
    return tuple(f"training/models/{entry['shipped']}" for entry in tasks.values())


SHIPPED = shipped_models()
"""The models of the generalisation step."""


class Step(NamedTuple):
    """One command: ``module`` run with ``args`` (``{dest}``, ``{runs}``, ``{jobs}`` filled
    in); ``stdout`` (a path under dest, or None) receives its standard output."""

    name: str
    section: str  # the section of docs/results.md it feeds
    module: str
    args: tuple[str, ...]
    stdout: str | None = None


def _evaluate(
    name: str,
    note: str,
    tasks: tuple[str, ...],
    document: str,
    only: tuple[str, ...] = (),
    planner: bool = True,
) -> Step:
    """The step ``evaluate-NAME``: ``suite evaluate`` on the test split of ``tasks`` into
    ``LADDER/document``, for the configurations ``only`` names (all when empty), with the
    privileged planner unless ``planner`` is False."""
    args = ("evaluate", "--out", "{runs}", "--split", "test", "--tasks", *tasks)
    args += ("--only", *only) if only else ()
    args += () if planner else ("--no-planner",)
    return Step(
        f"evaluate-{name}",
        "The learning study on the test split" + note,
        "training.suite.cli",
        (*args, "--json", f"{{dest}}/{LADDER}/{document}"),
    )


EVALUATE: tuple[Step, ...] = (
    _evaluate("faults-heavy", "", ("faults-heavy",), "test_faults_heavy.json", FAULTS_HEAVY_FIRST),
    _evaluate(
        "faults-heavy-lagc",
        " (the cost critic on faults-heavy)",
        ("faults-heavy",),
        "test_faults_heavy_lagc.json",
        ("lagc_faults_heavy",),
        planner=False,
    ),
    _evaluate(
        "obstacles",
        "",
        ("obstacle-behind", "obstacles-simultaneous"),
        "test_obstacles.json",
        OBSTACLES_FIRST,
    ),
    _evaluate(
        "obstacle-behind-explore",
        " (a larger step on the loop rung)",
        ("obstacle-behind",),
        "test_obstacle_behind_explore.json",
        ("lagc_loop_explore_",),
        planner=False,
    ),
    _evaluate("other", "", ("default", "chain-4", "large"), "test_other.json"),
)
"""The test-split evaluations, each writing one document (its last argument) that the
``tables`` step reads in this order."""

STEPS: tuple[Step, ...] = (
    Step(
        "study",
        "Reference-controller study",
        "training.studies.study",
        ("--episodes", "100", "--out", f"{{dest}}/{RESULTS}", "--figures", "{dest}/docs/figures"),
    ),
    Step(
        "study-variants",
        "Reference-controller study (safety-filter variants)",
        "training.studies.study",
        (
            "--episodes",
            "100",
            "--presets",
            "obstacle-inboard",
            "obstacle-behind",
            "obstacles-simultaneous",
            "--controllers",
            "ppc",
            "--variant",
            'ppc-safe-torque=ppc-safe:{"safety": {"mode": "torque"}}',
            "--variant",
            'ppc-safe-obstacle-first=ppc-safe:{"safety": {"obstacle_first": true}}',
            "--sensitivity-presets",
            "--no-analyses",
            "--out",
            f"{{dest}}/{RESULTS}/variants",
            "--figures",
            "{dest}/docs/figures/variants",
        ),
    ),
    Step(
        "sensitivity",
        "Where the guarantees hold: the sensitivity map",
        "training.studies.sensitivity",
        ("--out", f"{{dest}}/{RESULTS}/sensitivity", "--figures", "{dest}/docs/figures"),
    ),
    Step(
        "train",
        "The learning study on the test split",
        "training.suite.cli",
        ("run", "--out", "{runs}", "--jobs", "{jobs}", "--only", *TRAINED),
    ),
    Step(
        "train-marl",
        "The learning study on the test split",
        "training.suite.cli",
        ("run", "--out", "{runs}", "--jobs", "{jobs}", "--only", *TRAINED_MARL),
    ),
    Step(
        "ceiling",
        "The learning study on the test split",
        "training.suite.cli",
        ("ceiling", "--out", "{runs}", "--split", "test"),
    ),
    *EVALUATE,
    Step(
        "generalise",
        "The learning study on the test split (generalisation)",
        "training.suite.cli",
        ("generalise", "--split", "test", "--episodes", "16")
        + tuple(a for m in SHIPPED for a in ("--policy", m))
        + ("--json", f"{{dest}}/{LADDER}/generalisation_test.json"),
    ),
    Step(
        "tables",
        "The learning study on the test split (every table)",
        "training.suite.cli",
        (
            "table",
            *(a for step in EVALUATE for a in ("--json", step.args[-1])),  # their documents
            "--generalisation",
            f"{{dest}}/{LADDER}/generalisation_test.json",
            "--title",
            "The learning study on the test split: every table",
            "--note",
            "Output of `python -m training.suite table` over the documents of this folder "
            '(docs/results.md, "The learning study on the test split", has the commands).',
        ),
        stdout=f"{LADDER}/tables_test.md",
    ),
)


def command(step: Step, dest: Path, runs: Path, jobs: int) -> list[str]:
    """The argv of ``step`` (``python -m MODULE ARGS``) with the placeholders filled in."""
    fill = {"{dest}": str(dest), "{runs}": str(runs), "{jobs}": str(jobs)}

    def filled(arg: str) -> str:
        for key, value in fill.items():
            arg = arg.replace(key, value)
        return arg

    return [sys.executable, "-m", step.module, *(filled(a) for a in step.args)]


def _shell(argv: Sequence[str]) -> str:
    return shlex.join(["python", *argv[1:]])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.reproduce", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--dest", default="runs/reproduce", help="where every output is written")
    p.add_argument("--runs", default="runs/suite", help="the training runs (kept between calls)")
    p.add_argument("--jobs", type=int, default=2, help="training runs at a time (>= 1)")
    p.add_argument(
        "--steps",
        nargs="+",
        default=None,
        metavar="NAME",
        help=f"only these steps, in the order of the list: {', '.join(s.name for s in STEPS)}",
    )
    p.add_argument("--list", action="store_true", help="print the steps and their commands")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument(
        "--install", action="store_true", help="copy DEST/docs over docs/ after the last step"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error(f"--jobs must be an integer >= 1; got {args.jobs}")
    names = [s.name for s in STEPS]
    unknown = [n for n in args.steps or () if n not in names]
    if unknown:
        p.error(f"--steps: unknown step(s) {unknown}; allowed: {names}")
    steps = [s for s in STEPS if args.steps is None or s.name in args.steps]
    dest, runs = Path(args.dest), Path(args.runs)
    if args.list or args.dry_run:
        for s in steps:
            out = f" > {dest / s.stdout}" if s.stdout else ""
            print(f"# {s.name} ({s.section})\n{_shell(command(s, dest, runs, args.jobs))}{out}")
        return 0
    from training.common.provenance import DirtyTreeError, git_head, require_clean_tree

    try:
        require_clean_tree("the reproduction of docs/results.md")
    except DirtyTreeError as e:
        p.error(str(e))
    head = git_head()
    print(f"reproduce: {len(steps)} steps from commit {head}, outputs under {dest}", flush=True)
    for s in steps:
        argv_s = command(s, dest, runs, args.jobs)
        t0 = time.time()
        print(f"reproduce: [{s.name}] {_shell(argv_s)}", flush=True)
        if s.stdout is not None:
            target = dest / s.stdout
            target.parent.mkdir(parents=True, exist_ok=True)
            with open(target, "w") as fh:
                rc = subprocess.call(argv_s, stdout=fh)
        else:
            rc = subprocess.call(argv_s)
        if rc != 0:
            print(f"reproduce: step {s.name} failed (exit {rc}); later steps not run", flush=True)
            return rc
        print(f"reproduce: [{s.name}] done in {time.time() - t0:.0f} s", flush=True)
        if git_head() != head:
            p.error("the checkout's commit changed while the steps ran; results would mix two")
    if args.install:
        docs = Path(__file__).resolve().parent.parent / "docs"  # the checkout's, not the cwd's
        if not docs.is_dir():
            p.error(f"--install: no docs/ folder beside the package ({docs}): not a checkout")
        shutil.copytree(dest / "docs", docs, dirs_exist_ok=True)
        print(f"reproduce: copied {dest / 'docs'} over {docs}; see `git diff --stat`", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
