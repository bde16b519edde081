"""The seeded baselines of the task suite: train every run of a plan, then evaluate them.

    python -m training.suite run [--out runs/suite] [--jobs 2] [--only SUBSTRING] [--timesteps N]
    python -m training.suite evaluate [--out runs/suite] [--json FILE] [--episodes K]
                                      [--ladder FILE] [--models DIR] [--only SUBSTRING]
    python -m training.suite ship [--out runs/suite] [--models training/models] [--keep-absent]
    python -m training.suite record-shipped [--models training/models]
    python -m training.suite ceiling [--out runs/suite] [--tasks T ...] [--split test]
    python -m training.suite depth --policy P [--policy P ...] [--depths 2 4 6 8] [--json FILE]
    python -m training.suite generalise --policy P [--policy P ...] [--episodes 16] [--json FILE]
    python -m training.suite table --json FILE [--depth FILE] [--generalisation FILE]

``run`` trains each (config, training seed) of :data:`PLAN` with ``formation train
--config C --seed S --out OUT/<name>-s<S>``, at most ``--jobs`` at a time, each in its own
process (its log in ``train.log`` beside the run; the BenchMARL configurations of
:data:`training.suite.suite_marl.MARL` with ``python -m training.learning.marl train``). A finished
run
(``summary.json``, or a MARL run's ``policy.json``) is skipped, so an interrupted suite
resumes where it stopped (an interrupted SB3 run restarts from its newest checkpoint).

``evaluate`` evaluates, on each task's held-out seeds, the baseline ladder
(:mod:`training.suite.ladder`, configured in ``training/configs/suite/ladder.yaml``: the PPC and
its registered variants, the PPC with the constant reference offset of the joint search
and with the integral loop on the reference, both calibrated on training seeds into
``training/models/ladder_<kind>_<task>.json`` when missing), the older coordinate-search
offset ``training/models/offset_<task>.json`` where it exists (the warm start of
``warm_obstacle_behind``), the privileged planner seeded with the offset rung on the
ladder's ``planner.tasks`` (the ceiling; ``--no-planner`` leaves it out), and the final
model of every finished run, on the plan's tasks and the ladder's, and writes one JSON
document: per task the results (``formation eval``'s schema) and per configuration the mean
and spread over training seeds of the task's headline metrics, the paired difference per
held-out episode to the PPC, to the calibrated offset and to the integral loop, and each
run's wall time.

``ship`` exports the best run per task, selected on validation seeds, into
``training/models/`` and records what every shipped model gives on its task's first
selection episodes (``shipped_checks.json``, replayed by
``tests/train/test_shipped_models.py``; ``record-shipped`` rewrites it alone);
``depth`` evaluates policies on chains of growing depth and on ``large``; ``generalise``
evaluates policies on the other tasks and on variations of their own
(:mod:`training.studies.generalisation`); ``table`` prints the markdown tables of
docs/results.md from the JSON documents (:mod:`training.suite.suite_report`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.suite import suite_marl
from training.suite.plan import CONFIGS, MODELS, PLAN, SEEDS, selected
from training.suite.suite_marl import finished, is_marl, policy_of, train_info

ABLATION = "abl_"
"""Configurations named so are ablations of another: evaluated and tabled, never shipped."""


def run_dir(out: Path, name: str, seed: int) -> Path:
    return out / f"{name}-s{seed}"


def train_command(name: str, seed: int, run: Path) -> list[str]:
    """The command that trains seed ``seed`` of the plan's configuration ``name`` into
    ``run``: ``training.learning.train`` on its YAML, or ``training.learning.marl`` for a BenchMARL
    one."""
    if is_marl(name):
        return suite_marl.train_command(name, seed, run)
    cfg = str(CONFIGS / f"{name}.yaml")
    args = ["--config", cfg, "--seed", str(seed), "--out", str(run), "--no-progress"]
    return [sys.executable, "-m", "training.learning.train", *args]


def _jobs(out: Path, only: Sequence[str] | None) -> list[tuple[str, int]]:
    return [
        (name, s)
        for s in SEEDS
        for name, _ in PLAN  # every config's first seed first
        if selected(f"{name}-s{s}", only) and not finished(run_dir(out, name, s))
    ]


def run(out: Path, jobs: int, only: Sequence[str] | None, timesteps: int | None) -> int:
    """Train every missing run of the plan, ``jobs`` processes at a time."""
    todo = _jobs(out, only)
    print(f"suite: {len(todo)} runs to train into {out} ({jobs} at a time)", flush=True)
    active: list[tuple[subprocess.Popen, str, float]] = []
    failed = []
    while todo or active:
        while todo and len(active) < jobs:
            name, seed = todo.pop(0)
            d = run_dir(out, name, seed)
            d.mkdir(parents=True, exist_ok=True)
            cmd = train_command(name, seed, d)
            if not is_marl(name) and any(d.glob("checkpoints/*.zip")):
                cmd.append("--resume")
            if timesteps is not None and not is_marl(name):
                cmd += ["--timesteps", str(timesteps)]
            log = open(d / "train.log", "a")
            active.append(
                (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), d.name, time.time())
            )
            print(f"suite: started {d.name}", flush=True)
        time.sleep(5)
        for proc, label, t0 in list(active):
            if proc.poll() is not None:
                active.remove((proc, label, t0))
                status = "done" if proc.returncode == 0 else f"FAILED ({proc.returncode})"
                if proc.returncode != 0:
                    failed.append(label)
                print(f"suite: {label} {status} after {time.time() - t0:.0f} s", flush=True)
    if failed:
        print(f"suite: failed runs: {failed}", flush=True)
    return 1 if failed else 0


RATE_KEYS = ("action.reference_distance_rate", "action.reference_bearing_rate")
"""The reference runs' interface settings the constant-offset baseline is calibrated with
(the same rate limits as the learned policy it is compared with)."""
NOT_INTERFACE = ("action.reference_start", "action.reference_command")
"""Action settings of a reference run the integral loop does not take over (it starts at
zero offset; it always runs the increment command)."""


def _reference_overrides(task: str) -> dict[str, Any]:
    import yaml

    for name, t in PLAN:
        if t == task and name.startswith("ref_"):
            data = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
            return dict(data["env"]["scenario_overrides"])
    return {}


def calibration_overrides(task: str) -> dict[str, Any]:
    """The rate limits of the plan's reference-shaping config for ``task`` (the constant
    offset's interface)."""
    over = _reference_overrides(task)
    return {k: over[k] for k in RATE_KEYS if k in over}


def reference_interface(task: str) -> dict[str, Any]:
    """The ``action.*`` settings of the plan's reference-shaping config for ``task`` (rate
    limits and offset band), less :data:`NOT_INTERFACE`: the integral loop's interface."""
    return {
        k: v
        for k, v in _reference_overrides(task).items()
        if k.startswith("action.") and k not in NOT_INTERFACE
    }


def ladder_interfaces(task: str) -> dict[str, dict[str, Any]]:
    """Per calibrated rung of :mod:`training.suite.ladder`, the interface it is calibrated in."""
    return {"offset": calibration_overrides(task), "pi-loop": reference_interface(task)}


def _paired(
    rows: Sequence[dict[str, Any]], base: Sequence[dict[str, Any]], key: str
) -> list[float]:
    by_seed = {r["seed"]: r[key] for r in base}
    return [
        float(r[key]) - float(by_seed[r["seed"]])
        for r in rows
        if r[key] is not None and by_seed.get(r["seed"]) is not None
    ]


def _spread(values: Sequence[float]) -> dict[str, float]:
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"mean": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max()), "n": int(x.size)}


def _pooled(runs: Sequence[dict[str, Any]], base: dict[str, Any], key: str) -> dict[str, Any]:
    """Paired per-episode differences to ``base`` pooled over the runs (training seeds x
    held-out episodes): mean and 95 % percentile-bootstrap interval of the mean."""
    from training.evaluation.statistics import bootstrap_interval

    diffs = [d for r in runs for d in _paired(r["per_episode"], base["per_episode"], key)]
    finite = [d for d in diffs if np.isfinite(d)]
    return {
        "mean": float(np.mean(finite)) if finite else float("nan"),
        "ci95": bootstrap_interval(finite),
        "n": len(finite),
    }


POOLED_METRICS = ("distance_error_rms", "torque_variation", "slot_error_rms", "success")
"""The per-episode metrics compared with the PPC and the calibrated rungs, episode by
episode (``success`` as 0/1: a mean difference is a difference of success rates)."""


def _over_seeds(runs: Sequence[dict[str, Any]], metrics: Sequence[str]) -> dict[str, Any]:
    """Per headline metric, the statistics over training seeds (one score per seed: its
    mean over the held-out episodes; :func:`training.evaluation.seed_statistics.seed_summary`, the
    t-interval of the seed means), for the metrics every seed has."""
    from training.evaluation.seed_statistics import seed_summary

    out: dict[str, Any] = {}
    for m in metrics:
        vals = [r.get(m) for r in runs]
        finite = [float(v) for v in vals if isinstance(v, (int, float)) and np.isfinite(v)]
        if vals and len(finite) == len(vals):
            out[m] = seed_summary(finite)
    return out


def evaluate_suite(
    out: Path,
    episodes: int | None = None,
    ladder: Path | None = None,
    models: Path = MODELS,
    tasks: Sequence[str] | None = None,
    overrides: Mapping[str, Any] | None = None,
    split: str = "validation",
    commit: str | None = None,
    planner: bool = True,
    only: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Results of every task of the plan and of the ladder (module docstring); ``ladder``:
    the ladder config (default :data:`training.suite.ladder.CONFIG`), ``models``: where the
    calibrated rungs are read from (and written to when missing); ``tasks``: only these
    (default: the plan's, then the ladder's); ``overrides``: dotted scenario overrides of
    every evaluated task (quick checks; the calibrations do not see them); ``split``: the
    task seeds evaluated ("validation", the CLI's default, or "test", the published
    tables' :data:`formation_env.tasks.TEST_SEED` range); ``commit``: the checked commit
    of the code (``provenance.require_clean_tree``), else the plain git commit;
    ``planner``: run the ladder's privileged planner on its tasks (slow: ~40 s an episode);
    ``only``: evaluate the plan's configurations whose name contains one of these (the
    ladder always), recorded in the document as ``"only"``."""
    from formation_env.tasks import get_task
    from training.common.provenance import git_commit
    from training.evaluation.evaluate import evaluate
    from training.suite.ladder import CONFIG, LABELS, ladder_policies, load_ladder

    rungs = load_ladder(CONFIG if ladder is None else ladder)
    doc: dict[str, Any] = {
        "git_commit": commit or git_commit(),
        "split": split,
        "ladder": rungs,
        "tasks": {},
    }
    if only is not None:
        doc["only"] = list(only)
    names = [*(t for _, t in PLAN), *rungs["tasks"]] if tasks is None else list(tasks)
    for task_name in dict.fromkeys(names):
        task = get_task(task_name)
        cfg = task.config(**dict(overrides or {}))
        first, k = task.seeds(split)
        k = k if episodes is None else episodes
        t0 = time.perf_counter()
        policies = ladder_policies(task_name, ladder_interfaces(task_name), models, rungs)
        results = {name: evaluate(policy, cfg, k, first) for name, policy in policies.items()}
        coordinate = MODELS / f"offset_{task_name.replace('-', '_')}.json"
        if coordinate.is_file():
            results["ppc+offset-coordinate"] = evaluate(str(coordinate), cfg, k, first)
        if planner and task_name in rungs["planner"]["tasks"]:
            from training.suite.suite_ceiling import ceiling

            results["privileged-planner"] = ceiling(
                out, task_name, k, first, rungs, policies, overrides
            )
        ppc = results["ppc"]
        offset = results.get(LABELS["offset"])
        pi_loop = results.get(LABELS["pi-loop"])
        top = results.get("privileged-planner")
        entry: dict[str, Any] = {
            "episodes": k,
            "seed": first,
            "headline": task.headline,
            "results": results,
            "configs": {},
        }
        for name, t in PLAN:
            if t != task_name or not selected(name, only):
                continue
            runs = {}
            for s in SEEDS:
                d = run_dir(out, name, s)
                if not finished(d):
                    continue
                r = evaluate(str(policy_of(d)), cfg, k, first)
                r["train"] = train_info(d)  # the model's budget and training time
                runs[s] = r
                entry["results"][f"{name}-s{s}"] = r
            if runs:
                entry["configs"][name] = {
                    "seeds": sorted(runs),
                    "metrics": {m: _spread([r[m] for r in runs.values()]) for m in task.headline},
                    "over_seeds": _over_seeds(list(runs.values()), task.headline),
                    "paired_vs_ppc": {
                        m: _spread(
                            [
                                float(np.mean(_paired(r["per_episode"], ppc["per_episode"], m)))
                                for r in runs.values()
                                if _paired(r["per_episode"], ppc["per_episode"], m)
                            ]
                        )
                        for m in ("distance_error_rms", "torque_variation")
                    },
                    "pooled_vs_ppc": {
                        m: _pooled(list(runs.values()), ppc, m) for m in POOLED_METRICS
                    },
                    **{
                        f"pooled_vs_{rung}": {
                            m: _pooled(list(runs.values()), base, m) for m in POOLED_METRICS
                        }
                        for rung, base in (
                            ("offset", offset),
                            ("pi_loop", pi_loop),
                            ("planner", top),
                        )
                        if base is not None
                    },
                    "wall_clock_s": [runs[s]["train"]["wall_clock_s"] for s in sorted(runs)],
                    "timesteps": [runs[s]["train"]["timesteps"] for s in sorted(runs)],
                }
        entry["wall_time_s"] = round(time.perf_counter() - t0, 1)
        doc["tasks"][task_name] = entry
        print(f"suite: evaluated {task_name} in {entry['wall_time_s']} s", flush=True)
    return doc


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m training.suite`` (its sub-commands)."""
    p = argparse.ArgumentParser(
        prog="python -m training.suite", description=__doc__.split("\n\n")[0]
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="train the missing runs of the plan")
    r.add_argument("--out", default="runs/suite")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument(
        "--only",
        nargs="+",
        default=None,
        help="only runs whose '<name>-s<seed>' contains one of these",
    )
    r.add_argument("--timesteps", type=int, default=None)
    e = sub.add_parser("evaluate", help="evaluate the baseline ladder and every run")
    e.add_argument("--out", default="runs/suite")
    e.add_argument(
        "--ladder",
        default=None,
        help="the ladder config (default training/configs/suite/ladder.yaml)",
    )
    e.add_argument(
        "--models",
        default=str(MODELS),
        help="where the calibrated rungs are read from (written when missing)",
    )
    e.add_argument("--json", default=None, help="write the results document here")
    e.add_argument("--episodes", type=int, default=None, help="default: each task's")
    e.add_argument(
        "--tasks",
        nargs="+",
        default=None,
        help="only these tasks (default: the plan's and the ladder's)",
    )
    e.add_argument(
        "--no-planner",
        action="store_true",
        help="leave out the ladder's privileged planner (~40 s an episode)",
    )
    e.add_argument(
        "--only",
        nargs="+",
        default=None,
        help="only the plan's configurations whose name contains one of these (the ladder always)",
    )
    e.add_argument(
        "--split",
        choices=("validation", "test"),
        default="validation",
        help="the tasks' validation seeds (default) or the test split "
        "(for the published tables, used once)",
    )
    for q in (e,):
        q.add_argument(
            "--allow-dirty",
            action="store_true",
            help="write results from a tree with uncommitted changes (marked "
            "'-dirty'); refused otherwise",
        )
    sh = sub.add_parser("ship", help="export the best run per task (validation seeds)")
    sh.add_argument("--out", default="runs/suite")
    sh.add_argument("--models", default=str(MODELS))
    sh.add_argument("--tasks", nargs="+", default=None, help="only these tasks (the others stay)")
    sh.add_argument(
        "--keep-absent",
        action="store_true",
        help="runs not in --out keep the scores selection.json recorded for them",
    )
    rs = sub.add_parser(
        "record-shipped",
        help="re-record what the shipped models give on "
        "their tasks (training/models/shipped_checks.json)",
    )
    rs.add_argument("--models", default=str(MODELS))
    c = sub.add_parser(
        "ceiling",
        help="run the ladder's privileged planner alone (kept in OUT/ceiling/ for evaluate)",
    )
    c.add_argument("--out", default="runs/suite")
    c.add_argument("--tasks", nargs="+", default=None, help="default: the ladder's planner.tasks")
    c.add_argument("--split", choices=("validation", "test"), default="validation")
    c.add_argument("--models", default=str(MODELS))
    c.add_argument(
        "--allow-dirty", action="store_true", help="run from a tree with uncommitted changes"
    )
    d = sub.add_parser("depth", help="policies on chains of growing depth and on large")
    d.add_argument("--policy", action="append", required=True)
    d.add_argument("--depths", type=int, nargs="+", default=[2, 3, 4, 5, 6, 7, 8])
    d.add_argument("--episodes", type=int, default=32)
    d.add_argument("--json", default=None)
    d.add_argument(
        "--allow-dirty",
        action="store_true",
        help="write results from a tree with uncommitted changes",
    )
    g = sub.add_parser("generalise", help="policies on the other tasks and on variations")
    g.add_argument("--policy", action="append", required=True)
    g.add_argument("--episodes", type=int, default=16)
    g.add_argument("--split", choices=("validation", "test"), default="validation")
    g.add_argument("--json", default=None)
    g.add_argument(
        "--allow-dirty",
        action="store_true",
        help="write results from a tree with uncommitted changes",
    )
    t = sub.add_parser("table", help="markdown tables from the JSON documents")
    t.add_argument(
        "--json",
        action="append",
        default=None,
        help="a document of `evaluate` (repeatable: one per task run apart)",
    )
    t.add_argument("--depth", default=None, help="the document of `depth`")
    t.add_argument("--generalisation", default=None, help="the document of `generalise`")
    t.add_argument("--title", default=None, help="a '# TITLE' heading above the tables")
    t.add_argument("--note", default=None, help="a paragraph below the title")
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    from training.common.jsonio import write_json
    from training.suite import suite_report

    if args.command == "run":
        if args.jobs < 1:
            p.error("--jobs must be >= 1")
        return run(Path(args.out), args.jobs, args.only, args.timesteps)
    if args.command == "ship":
        candidates = [p for p in PLAN if not p[0].startswith(ABLATION) and not is_marl(p[0])]
        try:
            suite_report.select_and_ship(
                Path(args.out),
                Path(args.models),
                candidates,
                SEEDS,
                tasks=args.tasks,
                keep_absent=args.keep_absent,
            )
        except ValueError as e:
            p.error(str(e))
        suite_report.record_shipped(Path(args.models))  # what the test suite replays
        return 0
    if args.command == "record-shipped":
        suite_report.record_shipped(Path(args.models))
        return 0
    if args.command == "table":
        docs: dict[str, Any] = {}
        suites = []
        for flag, path in (
            *(("--json", x) for x in args.json or ()),
            ("--depth", args.depth),
            ("--generalisation", args.generalisation),
        ):
            try:
                docs[flag] = None if path is None else json.loads(Path(path).read_text())
            except (OSError, ValueError) as e:
                p.error(f"{flag} {path}: not a readable JSON document ({e})")
            if flag == "--json":
                suites.append(docs.pop(flag))
        if not suites and all(d is None for d in docs.values()):
            p.error("table needs --json, --depth or --generalisation")
        for heading in (f"# {args.title}" if args.title else None, args.note):
            if heading:
                print(heading + "\n")
        for doc in suites:
            print(suite_report.suite_markdown(doc))
        if docs["--depth"] is not None:
            print(suite_report.depth_markdown(docs["--depth"]))
        if docs["--generalisation"] is not None:
            from training.studies.generalisation import generalisation_markdown

            print(generalisation_markdown(docs["--generalisation"]))
        return 0
    from training.common.provenance import DirtyTreeError, require_clean_tree

    try:  # published results come from committed code only (checked before the work)
        commit = require_clean_tree("the suite's results", args.allow_dirty)
    except DirtyTreeError as e:
        p.error(str(e))
    if getattr(args, "json", None):
        try:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            p.error(f"--json {args.json}: cannot create its folder ({e})")
    if args.command == "generalise":
        from training.studies.generalisation import generalisation_report, home_task

        if args.episodes < 1:
            p.error("--episodes must be >= 1")
        for pol in args.policy:  # every policy checked before the first runs
            try:
                home_task(pol)
            except (OSError, ValueError) as e:
                p.error(str(e))
        doc = generalisation_report(args.policy, args.episodes, args.split, commit)
    elif args.command == "ceiling":
        from formation_env.tasks import get_task
        from training.suite.ladder import ladder_policies, load_ladder

        rungs = load_ladder()
        for name in args.tasks or rungs["planner"]["tasks"]:
            if name not in rungs["planner"]["tasks"]:
                p.error(
                    f"--tasks: {name!r} is not among the ladder's planner.tasks "
                    f"{rungs['planner']['tasks']}"
                )
        for name in args.tasks or rungs["planner"]["tasks"]:
            first, k = get_task(name).seeds(args.split)
            policies = ladder_policies(name, ladder_interfaces(name), Path(args.models), rungs)
            from training.suite.suite_ceiling import ceiling

            result = ceiling(Path(args.out), name, k, first, rungs, policies)
            print(
                f"suite: {name}: ceiling success {result['success_rate']:.3f}, slot RMS "
                f"{result['slot_error_rms']}",
                flush=True,
            )
        return 0
    elif args.command == "depth":
        if min(args.depths) < 1 or args.episodes < 1:
            p.error("--depths and --episodes must be >= 1")
        doc = suite_report.depth_report(args.policy, args.depths, args.episodes)
    else:
        if args.episodes is not None and args.episodes < 1:
            p.error("--episodes must be >= 1")
        from formation_env.tasks import TASKS

        bad = [t for t in args.tasks or () if t not in TASKS]
        if bad:
            p.error(f"--tasks: unknown task(s) {bad}; known: {sorted(TASKS)}")
        doc = evaluate_suite(
            Path(args.out),
            args.episodes,
            None if args.ladder is None else Path(args.ladder),
            Path(args.models),
            tasks=args.tasks,
            split=args.split,
            commit=commit,
            planner=not args.no_planner,
            only=args.only,
        )
    if args.json:
        print(f"suite: {write_json(doc, args.json)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
