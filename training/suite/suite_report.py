"""What the suite's runs are reported and shipped as: model selection, the deep-tree
report and the markdown tables of docs/results.md.

- :func:`select_and_ship`: per task, the finished run (of any configuration judged on it)
  with the best :func:`training.studies.calibration.objective` (success first, torque variation
  held to :data:`TORQUE_BUDGET` x the PPC's) on **validation** seeds
  (:data:`VALIDATION_SEED` .., never a task's held-out seeds nor a training seed) is
  exported to ``training/models/ppo_<config>.zip`` with its sidecar; ``selection.json``
  beside them records what was compared and why that run won.
- :func:`depth_report`: policies on chains of growing depth (the ``chain-4`` task's
  settings with the formation ``presets.chain(n)``) and on the ``large`` task.
- :func:`suite_markdown`, :func:`depth_markdown`: the tables, from the JSON documents of
  ``python -m training.suite evaluate`` and ``... depth``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

VALIDATION_SEED = 900_000
"""First seed of the model-selection episodes (below ``tasks.TRAIN_SEED``, far above every
task's held-out seeds)."""
VALIDATION_EPISODES = 16
TORQUE_BUDGET = 1.1
"""The learned policies' torque-variation budget: at most 1.1x the PPC's (as the ladder's)."""


def select_and_ship(
    out: Path,
    models: Path,
    plan: Sequence[tuple[str, str]],
    seeds: Sequence[int],
    episodes: int = VALIDATION_EPISODES,
    tasks: Sequence[str] | None = None,
    keep_absent: bool = False,
) -> dict[str, Any]:
    """Select the best finished run per task of ``plan`` ((config, task) pairs) on
    validation seeds and export it into ``models``; returns the selection record (also
    written to ``models/selection.json``).

    ``tasks``: select only these (the other tasks' entries of an existing
    ``selection.json`` and their models stay). A task keeps one shipped model: when its new
    winner comes from another configuration, the previous model file and its sidecar are
    removed.

    ``keep_absent``: a run of the plan whose model is not in ``out`` but that the existing
    ``selection.json`` scored keeps its recorded candidate entry (marked ``"recorded"``), so
    a suite trained in parts (or a run directory lost) is compared with every run scored
    before; if such a run wins, it must be the task's shipped one (its model is already in
    ``models``), else this raises."""
    from formation_env.tasks import get_task
    from training.evaluation.evaluate import evaluate
    from training.learning.train import export_model
    from training.studies.calibration import objective

    record: dict[str, Any] = {
        "validation_seeds": [VALIDATION_SEED, VALIDATION_SEED + episodes - 1],
        "rule": "smallest training.studies.calibration.objective (success rate "
        "first, then collision episodes, connectivity, funnel "
        f"violations, torque variation above {TORQUE_BUDGET}x "
        "the PPC's, slot error, distance error), the ladder's",
        "tasks": {},
    }
    previous: dict[str, Any] = {}
    if (models / "selection.json").is_file():
        previous = json.loads((models / "selection.json").read_text()).get("tasks", {})
    if tasks is not None:
        unknown = sorted(set(tasks) - {t for _, t in plan})
        if unknown:
            raise ValueError(f"ship --tasks: {unknown} have no configuration in the plan")
        record["tasks"] = {t: e for t, e in previous.items() if t not in tasks}
    for task_name in dict.fromkeys(t for _, t in plan):
        if tasks is not None and task_name not in tasks:
            continue
        cfg = get_task(task_name).config()
        ppc = evaluate("ppc", cfg, episodes, VALIDATION_SEED)
        limit = TORQUE_BUDGET * float(ppc["torque_variation"])
        candidates = []
        recorded = {c["run"]: c for c in previous.get(task_name, {}).get("candidates", ())}
        for name, t in plan:
            for s in seeds if t == task_name else ():
                model = out / f"{name}-s{s}" / "final_model.zip"
                if keep_absent and not model.is_file() and f"{name}-s{s}" in recorded:
                    candidates.append({**recorded[f"{name}-s{s}"], "recorded": True})
                elif model.is_file():
                    r = evaluate(str(model), cfg, episodes, VALIDATION_SEED)
                    candidates.append(
                        {
                            "run": f"{name}-s{s}",
                            "config": name,
                            "score": list(objective(r, limit)),
                            **_brief(r),
                        }
                    )
        if not candidates:
            continue
        best = min(candidates, key=lambda c: tuple(c["score"]))
        old = previous.get(task_name, {}).get("shipped")
        if best.get("recorded"):
            if best["run"] != previous[task_name]["run"]:
                raise ValueError(
                    f"ship: {task_name}: {best['run']} wins on its recorded score but its "
                    f"model is neither in {out} nor shipped; train it again or ship without "
                    "--keep-absent"
                )
            record["tasks"][task_name] = {**previous[task_name], "candidates": candidates}
            print(f"suite: {task_name}: keeps {best['run']} ({old})", flush=True)
            continue
        if old and old != f"ppo_{best['config']}.zip":  # one shipped model per task
            for stale in (models / old, (models / old).with_suffix(".json")):
                stale.unlink(missing_ok=True)
        dst = export_model(
            out / best["run"] / "final_model.zip", models / f"ppo_{best['config']}.zip"
        )
        record["tasks"][task_name] = {
            "shipped": dst.name,
            "run": best["run"],
            "size_bytes": dst.stat().st_size,
            "candidates": candidates,
        }
        print(f"suite: {task_name}: shipped {best['run']} as {dst}", flush=True)
    (models / "selection.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


SHIPPED_CHECKS = "shipped_checks.json"
"""Beside the shipped models: per model, its task and the per-episode rows of its first
:data:`CHECK_EPISODES` selection episodes, which ``tests/train/test_shipped_models.py``
replays."""
CHECK_EPISODES = 4
CHECK_KEYS = (
    "seed",
    "success",
    "robot_collision",
    "obstacle_collision",
    "connected",
    "slot_error_rms",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
)


def record_shipped(models: Path, episodes: int = CHECK_EPISODES) -> dict[str, Any]:
    """Evaluate every shipped learned model (``models/ppo_*.zip``) on its training task
    (its sidecar's scenario) over the selection seeds (:data:`VALIDATION_SEED` ..) and
    write what each episode gave to ``models/`` :data:`SHIPPED_CHECKS`: the record the
    test suite checks every shipped model against."""
    from training.common.jsonio import write_json
    from training.common.provenance import git_commit
    from training.evaluation.evaluate import evaluate
    from training.studies.generalisation import home_task

    doc: dict[str, Any] = {
        "git_commit": git_commit(),
        "episodes": episodes,
        "seed": VALIDATION_SEED,
        "models": {},
    }
    for model in sorted(models.glob("ppo_*.zip")):
        task = home_task(str(model))
        from formation_env.tasks import get_task

        r = evaluate(str(model), get_task(task).config(), episodes, VALIDATION_SEED)
        doc["models"][model.name] = {
            "task": task,
            "per_episode": [{k: row[k] for k in CHECK_KEYS} for row in r["per_episode"]],
        }
    write_json(doc, models / SHIPPED_CHECKS)
    return doc


_BRIEF = (
    "success_rate",
    "slot_error_rms",
    "slot_error_max",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
    "connectivity_rate",
    "collision_episodes",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "funnel_violation_rate",
)


def _brief(result: Mapping[str, Any]) -> dict[str, Any]:
    return {k: result.get(k) for k in _BRIEF}


def depth_report(
    policies: Sequence[str],
    depths: Sequence[int],
    episodes: int,
    large: bool = True,
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Every policy on a chain of each depth (the ``chain-4`` task's settings and held-out
    seeds, formation ``presets.chain(depth)``) and, with ``large``, on the ``large`` task;
    ``overrides`` (dotted) apply to every case."""
    from formation_env.presets import chain
    from formation_env.tasks import get_task
    from training.common.provenance import git_commit
    from training.evaluation.evaluate import evaluate
    from training.studies.study_measures import chain_depths

    task = get_task("chain-4")
    extra = dict(overrides or {})
    cases = [
        (f"chain-{n}", task.config(**extra).replace(formation=chain(int(n))), task.seed)
        for n in depths
    ]
    if large:
        big = get_task("large")
        cases.append(("large", big.config(**extra), big.seed))
    doc: dict[str, Any] = {
        "git_commit": git_commit(),
        "episodes": episodes,
        "policies": list(policies),
        "cases": {},
    }
    for label, cfg, seed in cases:
        t0 = time.perf_counter()
        doc["cases"][label] = {
            "followers": cfg.num_followers,
            "depth": int(chain_depths(cfg.formation.parents).max()),
            "results": {p: _brief(evaluate(p, cfg, episodes, seed)) for p in policies},
        }
        print(f"suite: depth {label} in {time.perf_counter() - t0:.0f} s", flush=True)
    return doc


# ---------------------------------------------------------------------- markdown
CORE_COLUMNS = (
    "success_rate",
    "slot_error_rms",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "bearing_error_rms",
    "distance_error_rms",
    "torque_variation",
)
"""What every table reports (after a task's headline metrics, if these are not among them):
success, slot error, robot and obstacle collisions apart, bearing and distance RMS, torque
variation."""
_NAMES = {
    "success_rate": "success",
    "slot_error_rms": "slot RMS [m]",
    "slot_error_max": "slot max [m]",
    "distance_error_rms": "distance RMS [m]",
    "bearing_error_rms": "bearing RMS [rad]",
    "torque_variation": "torque variation [N m/s]",
    "connectivity_rate": "connected",
    "collision_episodes": "collision eps",
    "robot_collision_episodes": "robot-collision eps",
    "obstacle_collision_episodes": "obstacle-hit eps",
    "funnel_violation_rate": "funnel-violation eps",
}
_COUNTS = ("collision_episodes", "robot_collision_episodes", "obstacle_collision_episodes")
_RATES = ("success_rate", "connectivity_rate", "funnel_violation_rate")


def _cell(key: str, value: Any, episodes: int) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if key in _COUNTS:
        return f"{int(value)}/{episodes}"
    if key in _RATES:
        return f"{round(float(value) * episodes)}/{episodes}"
    return f"{float(value):.4g}"


LABELS = {
    "ppc": "PPC",
    "ppc+offset": "PPC + constant offset (joint search)",
    "ppc+pi-loop": "PPC + integral loop on the reference",
    "ppc+offset-coordinate": "PPC + constant offset (earlier coordinate search)",
    "privileged-planner": "privileged planner, seeded with the offset (ceiling)",
}
"""Readable names of the ladder's rungs in the tables."""


def _label(name: str) -> str:
    return LABELS.get(name, name)


def suite_markdown(doc: Mapping[str, Any]) -> str:
    """Per task: the PPC, the calibrated-offset PPC and every configuration (its seeds one
    by one, then paired differences to the PPC and wall time); the columns are the task's
    headline metrics, then those of :data:`CORE_COLUMNS` the headline lacks."""
    lines: list[str] = []
    for task_name, entry in doc["tasks"].items():
        k, head = entry["episodes"], list(entry["headline"])
        head += [c for c in CORE_COLUMNS if c not in head]
        lines += [
            f"**`{task_name}`** ({k} held-out episodes, seeds {entry['seed']}.."
            f"{entry['seed'] + k - 1})",
            "",
            "| policy | " + " | ".join(_NAMES.get(m, m) for m in head) + " |",
            "|---" * (len(head) + 1) + "|",
        ]
        for name, r in entry["results"].items():
            lines.append(
                f"| {_label(name)} | " + " | ".join(_cell(m, r.get(m), k) for m in head) + " |"
            )
        lines.append("")
        if any(c.get("over_seeds") for c in entry["configs"].values()):
            cols = [
                m
                for m in head
                if any(m in c.get("over_seeds", {}) for c in entry["configs"].values())
            ]
            lines += [
                "| configuration | seeds | " + " | ".join(_NAMES.get(m, m) for m in cols) + " |",
                "|---" * (len(cols) + 2) + "|",
            ]
            for name, c in entry["configs"].items():
                o = c.get("over_seeds", {})
                lines.append(
                    f"| {name} | {len(c['seeds'])} | "
                    + " | ".join(_seed_text(o.get(m)) for m in cols)
                    + " |"
                )
            lines += [
                "",
                "(over training seeds: the mean of the per-seed results [95 % "
                "t-interval of the seed means]; IQM in braces)",
                "",
            ]
        if entry["configs"]:
            lines += [
                "| configuration | seeds | paired distance RMS - PPC [m], mean (min, max) "
                "over seeds | paired torque variation - PPC [N m/s] | train wall time "
                "[min] | SB3 timesteps = follower steps [M] |",
                "|---|---|---|---|---|---|",
            ]
            for name, c in entry["configs"].items():
                pd, pt = (
                    c["paired_vs_ppc"]["distance_error_rms"],
                    c["paired_vs_ppc"]["torque_variation"],
                )
                wall = ", ".join(f"{w / 60:.0f}" for w in c["wall_clock_s"])
                steps = ", ".join(f"{t / 1e6:.1f}" for t in c["timesteps"])
                lines.append(
                    f"| {name} | {len(c['seeds'])} | {_spread_text(pd)} | "
                    f"{_spread_text(pt)} | {wall} | {steps} |"
                )
            lines.append("")
            if any("pooled_vs_ppc" in c for c in entry["configs"].values()):
                lines += [
                    "| configuration | pairs | success - PPC | slot RMS - PPC [m] | "
                    "slot RMS - offset rung [m] | slot RMS - loop rung [m] | slot RMS - "
                    "ceiling [m] | distance RMS - PPC [m] | torque variation - PPC "
                    "[N m/s] |",
                    "|---|---|---|---|---|---|---|---|---|",
                ]
                for name, c in entry["configs"].items():
                    if "pooled_vs_ppc" not in c:
                        continue
                    vp = c["pooled_vs_ppc"]
                    cells = [
                        _pooled_text(vp.get("success", {})),
                        _pooled_text(vp.get("slot_error_rms", {})),
                        *(
                            _pooled_text(c.get(f"pooled_vs_{rung}", {}).get("slot_error_rms", {}))
                            for rung in ("offset", "pi_loop", "planner")
                        ),
                        _pooled_text(vp["distance_error_rms"]),
                        _pooled_text(vp["torque_variation"]),
                    ]
                    lines.append(
                        f"| {name} | {vp['distance_error_rms']['n']} | " + " | ".join(cells) + " |"
                    )
                lines += [
                    "",
                    "(paired per-episode differences pooled over training seeds x "
                    "held-out episodes: mean [95 % bootstrap interval]; success as 0/1)",
                    "",
                ]
    return "\n".join(lines)


def _seed_text(s: Mapping[str, Any] | None) -> str:
    if not s:
        return "-"
    lo, hi = s["mean_ci95"]
    if s["seeds"] < 2:
        return f"{s['mean']:.4g}"
    return f"{s['mean']:.4g} [{lo:.4g}, {hi:.4g}] {{{s['iqm']:.4g}}}"


def _pooled_text(s: Mapping[str, Any]) -> str:
    if not s.get("n"):
        return "-"
    lo, hi = s["ci95"]
    return f"{s['mean']:+.4g} [{lo:+.4g}, {hi:+.4g}]"


def _spread_text(s: Mapping[str, Any]) -> str:
    if not s.get("n"):
        return "-"
    return f"{s['mean']:+.4g} ({s['min']:+.4g}, {s['max']:+.4g})"


def depth_markdown(doc: Mapping[str, Any]) -> str:
    """One row per case and policy: success, slot-error RMS, robot and obstacle collisions,
    connectivity, funnel violations, bearing and distance RMS, torque variation."""
    k = doc["episodes"]
    cols = (
        "success_rate",
        "slot_error_rms",
        "robot_collision_episodes",
        "obstacle_collision_episodes",
        "connectivity_rate",
        "funnel_violation_rate",
        "bearing_error_rms",
        "distance_error_rms",
        "torque_variation",
    )
    lines = [
        "| case | depth | policy | " + " | ".join(_NAMES[c] for c in cols) + " |",
        "|---" * (len(cols) + 3) + "|",
    ]
    for label, case in doc["cases"].items():
        for p, r in case["results"].items():
            lines.append(
                f"| {label} | {case['depth']} | {_label(Path(p).stem if '/' in p else p)}"
                " | " + " | ".join(_cell(c, r.get(c), k) for c in cols) + " |"
            )
    return "\n".join(lines)


__all__ = [
    "CORE_COLUMNS",
    "VALIDATION_EPISODES",
    "VALIDATION_SEED",
    "depth_markdown",
    "depth_report",
    "select_and_ship",
    "suite_markdown",
]
