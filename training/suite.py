"""The seeded baselines of the task suite: train every run of a plan, then evaluate them.

    python -m training.suite run [--out runs/suite] [--jobs 2] [--only SUBSTRING] [--timesteps N]
    python -m training.suite evaluate [--out runs/suite] [--json FILE] [--episodes K]
    python -m training.suite ship [--out runs/suite] [--models training/models]
    python -m training.suite depth --policy P [--policy P ...] [--depths 2 4 6 8] [--json FILE]
    python -m training.suite table --json FILE [--depth FILE]

``run`` trains each (config, training seed) of :data:`PLAN` with ``formation train
--config C --seed S --out OUT/<name>-s<S>``, at most ``--jobs`` at a time, each in its own
process (its log in ``train.log`` beside the run). A run whose ``summary.json`` exists is
skipped, so an interrupted suite resumes where it stopped (an interrupted run restarts
from its newest checkpoint).

``evaluate`` evaluates, on each task's held-out seeds, the PPC (zero action), the PPC
with the constant offset calibrated on training seeds (``training/models/offset_<task>.json``,
written by ``formation calibrate`` when missing) and the final model of every finished
run, and writes one JSON document: per task the results (``formation eval``'s schema) and
per configuration the mean and spread over training seeds of the task's headline metrics,
the paired difference to the PPC per held-out episode, and each run's wall time.

``ship`` exports the best run per task, selected on validation seeds, into
``training/models/``; ``depth`` evaluates policies on chains of growing depth and on
``large``; ``table`` prints the markdown tables of docs/results.md from the JSON documents
(:mod:`training.suite_report`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

CONFIGS = Path(__file__).resolve().parent / "configs" / "suite"
MODELS = Path(__file__).resolve().parent / "models"
SEEDS = (0, 1, 2)
PLAN: tuple[tuple[str, str], ...] = (
    ("ref_faults_heavy", "faults-heavy"),
    ("ref_obstacles_simultaneous", "obstacles-simultaneous"),
    ("ref_obstacle_behind", "obstacle-behind"),
    ("res_faults_heavy", "faults-heavy"),
    ("res_obstacles_simultaneous", "obstacles-simultaneous"),
    ("res_obstacle_behind", "obstacle-behind"),
    ("pure_faults_heavy", "faults-heavy"),
    ("warm_obstacle_behind", "obstacle-behind"),
)
"""(config name under training/configs/suite, the task it is judged on)."""


def run_dir(out: Path, name: str, seed: int) -> Path:
    return out / f"{name}-s{seed}"


def _jobs(out: Path, only: str | None) -> list[tuple[str, int]]:
    return [(name, s) for s in SEEDS for name, _ in PLAN  # every config's first seed first
            if (only is None or only in f"{name}-s{s}")
            and not (run_dir(out, name, s) / "summary.json").exists()]


def run(out: Path, jobs: int, only: str | None, timesteps: int | None) -> int:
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
            cmd = [sys.executable, "-m", "training.train", "--config",
                   str(CONFIGS / f"{name}.yaml"), "--seed", str(seed), "--out", str(d),
                   "--no-progress"]
            if any(d.glob("checkpoints/*.zip")):
                cmd.append("--resume")
            if timesteps is not None:
                cmd += ["--timesteps", str(timesteps)]
            log = open(d / "train.log", "a")
            active.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT),
                           d.name, time.time()))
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


def calibration_overrides(task: str) -> dict[str, Any]:
    """The rate limits of the plan's reference-shaping config for ``task``."""
    import yaml

    for name, t in PLAN:
        if t == task and name.startswith("ref_"):
            data = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
            over = data["env"]["scenario_overrides"]
            return {k: over[k] for k in RATE_KEYS if k in over}
    return {}


def _offset_policy(task: str, controller: str = "ppc") -> Path:
    from training.jsonio import dump_json
    from training.offset_policy import calibrate

    path = MODELS / f"offset_{task.replace('-', '_')}.json"
    if not path.exists():
        doc = calibrate(task, controller, overrides=calibration_overrides(task))
        dump_json(doc, path, indent=1)
        print(f"suite: calibrated {path}", flush=True)
    return path


def _paired(rows: Sequence[dict[str, Any]], base: Sequence[dict[str, Any]], key: str
            ) -> list[float]:
    by_seed = {r["seed"]: r[key] for r in base}
    return [float(r[key]) - float(by_seed[r["seed"]]) for r in rows
            if r[key] is not None and by_seed.get(r["seed"]) is not None]


def _spread(values: Sequence[float]) -> dict[str, float]:
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"mean": float("nan"), "min": float("nan"), "max": float("nan"), "n": 0}
    return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max()),
            "n": int(x.size)}


def _pooled(runs: Sequence[dict[str, Any]], base: dict[str, Any], key: str) -> dict[str, Any]:
    """Paired per-episode differences to ``base`` pooled over the runs (training seeds x
    held-out episodes): mean and 95 % percentile-bootstrap interval of the mean."""
    from training.statistics import bootstrap_interval

    diffs = [d for r in runs for d in _paired(r["per_episode"], base["per_episode"], key)]
    finite = [d for d in diffs if np.isfinite(d)]
    return {"mean": float(np.mean(finite)) if finite else float("nan"),
            "ci95": bootstrap_interval(finite), "n": len(finite)}


def evaluate_suite(out: Path, episodes: int | None = None) -> dict[str, Any]:
    """Results of every task of the plan (module docstring)."""
    from formation_env.tasks import get_task
    from training.evaluate import evaluate
    from training.provenance import git_commit

    doc: dict[str, Any] = {"git_commit": git_commit(), "tasks": {}}
    for task_name in dict.fromkeys(t for _, t in PLAN):
        task = get_task(task_name)
        cfg = task.config()
        k = task.episodes if episodes is None else episodes
        t0 = time.perf_counter()
        ppc = evaluate("ppc", cfg, k, task.seed)
        offset = evaluate(str(_offset_policy(task_name)), cfg, k, task.seed)
        entry: dict[str, Any] = {"episodes": k, "seed": task.seed, "headline": task.headline,
                                 "results": {"ppc": ppc, "ppc+offset": offset}, "configs": {}}
        for name, t in PLAN:
            if t != task_name:
                continue
            runs = {}
            for s in SEEDS:
                d = run_dir(out, name, s)
                if not (d / "summary.json").exists():
                    continue
                r = evaluate(str(d / "final_model.zip"), cfg, k, task.seed)
                summary = json.loads((d / "summary.json").read_text())
                chain = float(summary["wall_clock_chain_s"])  # the model's training time
                r["train"] = {"timesteps": summary["timesteps"], "wall_clock_s": chain,
                              "follower_steps_per_s": summary["timesteps"] / max(chain, 1e-9)}
                runs[s] = r
                entry["results"][f"{name}-s{s}"] = r
            if runs:
                entry["configs"][name] = {
                    "seeds": sorted(runs),
                    "metrics": {m: _spread([r[m] for r in runs.values()]) for m in task.headline},
                    "paired_vs_ppc": {m: _spread([float(np.mean(_paired(
                        r["per_episode"], ppc["per_episode"], m)))
                        for r in runs.values() if _paired(r["per_episode"],
                                                          ppc["per_episode"], m)])
                        for m in ("distance_error_rms", "torque_variation")},
                    "pooled_vs_ppc": {m: _pooled(list(runs.values()), ppc, m)
                                      for m in ("distance_error_rms", "torque_variation")},
                    "pooled_vs_offset": {m: _pooled(list(runs.values()), offset, m)
                                         for m in ("distance_error_rms", "torque_variation")},
                    "wall_clock_s": [runs[s]["train"]["wall_clock_s"] for s in sorted(runs)],
                    "timesteps": [runs[s]["train"]["timesteps"] for s in sorted(runs)],
                }
        entry["wall_time_s"] = round(time.perf_counter() - t0, 1)
        doc["tasks"][task_name] = entry
        print(f"suite: evaluated {task_name} in {entry['wall_time_s']} s", flush=True)
    return doc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.suite",
                                description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="train the missing runs of the plan")
    r.add_argument("--out", default="runs/suite")
    r.add_argument("--jobs", type=int, default=2)
    r.add_argument("--only", default=None, help="only runs whose '<name>-s<seed>' contains this")
    r.add_argument("--timesteps", type=int, default=None)
    e = sub.add_parser("evaluate", help="evaluate the PPC, the offset baseline and every run")
    e.add_argument("--out", default="runs/suite")
    e.add_argument("--json", default=None, help="write the results document here")
    e.add_argument("--episodes", type=int, default=None, help="default: each task's")
    sh = sub.add_parser("ship", help="export the best run per task (validation seeds)")
    sh.add_argument("--out", default="runs/suite")
    sh.add_argument("--models", default=str(MODELS))
    d = sub.add_parser("depth", help="policies on chains of growing depth and on large")
    d.add_argument("--policy", action="append", required=True)
    d.add_argument("--depths", type=int, nargs="+", default=[2, 3, 4, 5, 6, 7, 8])
    d.add_argument("--episodes", type=int, default=32)
    d.add_argument("--json", default=None)
    t = sub.add_parser("table", help="markdown tables from the JSON documents")
    t.add_argument("--json", required=True, help="the document of `evaluate`")
    t.add_argument("--depth", default=None, help="the document of `depth`")
    args = p.parse_args(argv)
    from training import suite_report
    from training.jsonio import write_json

    if args.command == "run":
        if args.jobs < 1:
            p.error("--jobs must be >= 1")
        return run(Path(args.out), args.jobs, args.only, args.timesteps)
    if args.command == "ship":
        suite_report.select_and_ship(Path(args.out), Path(args.models), PLAN, SEEDS)
        return 0
    if args.command == "table":
        docs: dict[str, Any] = {}
        for flag, path in (("--json", args.json), ("--depth", args.depth)):
            try:
                docs[flag] = None if path is None else json.loads(Path(path).read_text())
            except (OSError, ValueError) as e:
                p.error(f"{flag} {path}: not a readable JSON document ({e})")
        print(suite_report.suite_markdown(docs["--json"]))
        if docs["--depth"] is not None:
            print(suite_report.depth_markdown(docs["--depth"]))
        return 0
    if args.command == "depth":
        if min(args.depths) < 1 or args.episodes < 1:
            p.error("--depths and --episodes must be >= 1")
        doc = suite_report.depth_report(args.policy, args.depths, args.episodes)
    else:
        doc = evaluate_suite(Path(args.out), args.episodes)
    if args.json:
        print(f"suite: {write_json(doc, args.json)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
