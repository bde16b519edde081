"""The reference-controller study: the evidence behind docs/results.md.

Command::

    formation study --episodes 100 --out docs/results_data [--quick]
    (the same as ``python -m training.studies.study ...``)

What it runs (every call of :func:`training.evaluation.evaluate.evaluate` is one batch of all its
episodes; episode k of every cell uses seed ``--seed + k``, so every controller meets the
same initial conditions, faults, disturbances and parameter draws):

1. **Main grid**: every preset of ``--presets`` (default: all ten, the stress presets
   included) x every controller of ``--controllers`` (default: ``ppc``,
   ``ppc-nonadaptive``, ``classical``, ``potential-field`` and the options beyond the
   paper ``ppc-own``, ``ppc-safe``, ``ppc-own-safe``, ``classical-safe``), ``--episodes``
   episodes each (``--large-episodes`` for ``large``), with faults, disturbance and
   +-20 % parameter uncertainty as each preset defines them (all on, except the faults
   of ``no-faults``). Termination on collision is switched OFF
   (``termination.on_collision = False``): every episode runs its full length, so that
   robot-robot and robot-obstacle collisions and connectivity are all counted over the
   whole episode instead of stopping at the first event.
2. **Paired comparison** on the same seeds: for each option beyond the paper, the
   episodes in which it removed or introduced a collision / a disconnection / a funnel
   violation relative to ``ppc``.
3. **Rate sensitivity** (``--sensitivity-presets``, default ``default`` and
   ``faults-heavy``; controllers ``ppc``, ``ppc-nonadaptive``, ``classical``): physics
   step 2.5 / 5 / 10 ms with the controller at 10 ms, and the controller period
   5 / 10 / 20 / 25 / 50 ms with physics at 5 ms (20 ms runs with ``sim.env_dt = 0.1``
   because the env step must be a multiple of the controller period; with the zero
   residual action the env step has no effect on the closed loop - checked: identical
   metrics at 50 and 100 ms).
4. **Analyses that show why** where a claim fails: error growth with chain depth on
   ``large`` (per-follower max |z| of the PPC), the obstacle geometry of
   ``obstacles-simultaneous``, and a recorded trace of it.

What each cell, comparison and analysis measures is :mod:`training.studies.study_measures`.

Outputs in ``--out``: ``study.json`` (every number, the settings, the git commit, the
package version and each preset's full config), ``study_episodes.json`` (the per-episode
rows), ``tables.md`` (markdown tables to paste into docs/results.md, written by
:mod:`training.studies.study_tables`); figures in ``--figures`` (default ``docs/figures``, drawn by
:mod:`training.studies.study_figures`).

``--quick``: 4 episodes, two presets, three controllers, a reduced sensitivity sweep - a
smoke run of the whole pipeline (its numbers are not evidence).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.config import to_dict
from formation_env.presets import get_preset, list_presets
from training.common.formatting import fmt_cell as _f
from training.common.jsonio import jsonable, write_json
from training.common.provenance import git_commit
from training.evaluation.evaluate import evaluate
from training.evaluation.policies import PolicySpec, check_controller_name
from training.studies.study_measures import (  # re-exported: the study's measurements
    DEPTH_PRESET,
    RHO_INF,
    STUDY_OVERRIDES,
    cell_summary,
    chain_depths,
    depth_analysis,
    episode_rows,
    obstacle_gap_analysis,
    paired,
)

DEFAULT_CONTROLLERS = (
    "ppc",
    "ppc-nonadaptive",
    "classical",
    "potential-field",
    "ppc-own",
    "ppc-safe",
    "ppc-own-safe",
    "classical-safe",
)
BEYOND_PAPER = ("ppc-own", "ppc-safe", "ppc-own-safe")
"""Options compared with ``ppc`` on the same seeds (paired table)."""
SENSITIVITY_CONTROLLERS = ("ppc", "ppc-nonadaptive", "classical")
SENSITIVITY_PRESETS = ("default", "faults-heavy")
RATE_SETTINGS = (
    # (label, physics_dt, controller_dt, env_dt)
    ("physics 2.5 ms, controller 10 ms", 0.0025, 0.010, 0.05),
    ("physics 5 ms, controller 10 ms (default)", 0.005, 0.010, 0.05),
    ("physics 10 ms, controller 10 ms", 0.010, 0.010, 0.05),
    ("physics 5 ms, controller 5 ms", 0.005, 0.005, 0.05),
    ("physics 5 ms, controller 20 ms", 0.005, 0.020, 0.10),
    ("physics 5 ms, controller 25 ms", 0.005, 0.025, 0.05),
    ("physics 5 ms, controller 50 ms", 0.005, 0.050, 0.05),
)


# --------------------------------------------------------------------------- helpers
def spec(name: str, controller_overrides: Mapping[str, Any] | None = None) -> PolicySpec:
    """A reference-controller policy by ``baselines.make_controller`` name.

    Built as a :class:`PolicySpec` because ``training.evaluation.evaluate.make_policy`` accepts only
    its own list of names (not ``ppc-safe`` etc.); the simulator resolves any
    ``make_controller`` name itself.
    """
    if name == "zero":
        return PolicySpec(label="zero", action_mode="torque")
    return PolicySpec(
        label=name,
        action_mode="residual",
        controller=name,
        controller_overrides=dict(controller_overrides or {}),
    )


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.studies.study",
        description="The reference-controller study of docs/results.md: every controller on "
        "every preset, the options beyond the paper on the same seeds, the rate "
        "sensitivity and the analyses behind its findings.",
    )
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (default 100)")
    p.add_argument(
        "--large-episodes",
        type=int,
        default=None,
        help="episodes for the 16-follower 'large' preset (default: --episodes)",
    )
    p.add_argument(
        "--sensitivity-episodes",
        type=int,
        default=None,
        help="episodes per rate-sensitivity cell (default: --episodes)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=1000,
        help="episode k uses seed SEED + k (default 1000, away from the 0-15 used while tuning)",
    )
    p.add_argument("--out", default="docs/results_data", help="folder for study.json, tables.md")
    p.add_argument("--figures", default="docs/figures", help="folder for the figures")
    p.add_argument("--presets", nargs="+", default=None, help="presets (default: all)")
    p.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        help=f"registered controller names (`formation controllers`; default: "
        f"{' '.join(DEFAULT_CONTROLLERS)})",
    )
    p.add_argument(
        "--sensitivity-presets",
        nargs="*",
        default=None,
        help=f"presets of the rate sweep (default: {' '.join(SENSITIVITY_PRESETS)}; none to skip)",
    )
    p.add_argument("--sensitivity-controllers", nargs="+", default=None)
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="LABEL=NAME:JSON",
        help="an extra controller column: LABEL is make_controller NAME with the "
        'overrides JSON, e.g. \'ppc-safe-torque=ppc-safe:{"safety": '
        '{"mode": "torque"}}\' (repeatable; appended to --controllers)',
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="override every episode's length [s] (smoke tests only)",
    )
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-analyses", action="store_true", help="skip the depth/gap/trace analyses")
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke run: 4 episodes, presets default + obstacles-simultaneous, "
        "controllers ppc ppc-safe classical, short rate sweep",
    )
    return p


def _log(msg: str) -> None:
    print(msg, flush=True)


@dataclasses.dataclass
class Plan:
    """What one study runs (from the command line; see :func:`build_parser`)."""

    episodes: int
    presets: list[str]
    controllers: list[str]
    variants: dict[str, tuple[str, dict[str, Any]]]
    large_episodes: int
    sensitivity_presets: list[str]
    sensitivity_settings: list[tuple[str, float, float, float]]
    sensitivity_episodes: int
    sensitivity_controllers: list[str]
    overrides: dict[str, Any]
    seed: int
    duration: float | None

    def spec(self, label: str) -> PolicySpec:
        """The policy of a controller column (a variant: its controller and overrides)."""
        if label in self.variants:
            name, ov = self.variants[label]
            s = spec(name, ov)
            s.label = label
            return s
        return spec(label)


def make_plan(args: argparse.Namespace) -> Plan:
    """The study's cells and settings from the parsed command line (presets checked)."""
    if args.quick:
        episodes = min(args.episodes, 4)
        presets = args.presets or ["default", "obstacles-simultaneous"]
        controllers = args.controllers or ["ppc", "ppc-safe", "classical"]
        sens_presets = ["default"] if args.sensitivity_presets is None else args.sensitivity_presets
        sens_settings = [RATE_SETTINGS[1], RATE_SETTINGS[4]]
    else:
        episodes = args.episodes
        presets = args.presets or list(list_presets())
        controllers = args.controllers or list(DEFAULT_CONTROLLERS)
        sens_presets = (
            list(SENSITIVITY_PRESETS)
            if args.sensitivity_presets is None
            else args.sensitivity_presets
        )
        sens_settings = list(RATE_SETTINGS)
    for p in presets:
        get_preset(p)  # validate early
    checked = [("--controllers", c) for c in controllers]
    checked += [("--sensitivity-controllers", c) for c in args.sensitivity_controllers or []]
    variants: dict[str, tuple[str, dict[str, Any]]] = {}
    for item in args.variant:
        label, _, rest = item.partition("=")
        name, _, js = rest.partition(":")
        if not label or not name:
            raise SystemExit(f"--variant expects LABEL=NAME:JSON; got {item!r}")
        variants[label] = (name, json.loads(js) if js else {})
        checked.append(("--variant", name))
    for option, name in checked:  # registered names, plug-ins included (formation_env.registry)
        try:
            check_controller_name(name, option)
        except ValueError as exc:
            raise SystemExit(str(exc)) from None
    controllers = [*controllers, *[v for v in variants if v not in controllers]]
    base_ov: dict[str, Any] = dict(STUDY_OVERRIDES)
    if args.duration is not None:
        base_ov["sim.duration"] = float(args.duration)
    return Plan(
        episodes=episodes,
        presets=presets,
        controllers=controllers,
        variants=variants,
        large_episodes=args.large_episodes or episodes,
        sensitivity_presets=sens_presets,
        sensitivity_settings=sens_settings,
        sensitivity_episodes=args.sensitivity_episodes or episodes,
        sensitivity_controllers=args.sensitivity_controllers or list(SENSITIVITY_CONTROLLERS),
        overrides=base_ov,
        seed=args.seed,
        duration=args.duration,
    )


def run_grid(
    plan: Plan, t_start: float
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[tuple[str, str], Any]]:
    """The main grid: (rows, per-episode cells, per-episode rows by (preset, controller))."""
    main_rows: list[dict[str, Any]] = []
    episodes_out: list[dict[str, Any]] = []
    per_ep: dict[tuple[str, str], list[dict[str, Any]]] = {}
    total = len(plan.presets) * len(plan.controllers)
    i = 0
    for p in plan.presets:
        n = plan.large_episodes if p == "large" else plan.episodes
        for c in plan.controllers:
            i += 1
            t0 = time.time()
            res = evaluate(plan.spec(c), p, n, plan.seed, overrides=plan.overrides)
            wall = time.time() - t0
            row = {
                "preset": p,
                "controller": c,
                "seed": plan.seed,
                "overrides": plan.overrides,
                "controller_spec": list(plan.variants.get(c, (c, {}))),
                "wall_time_s": wall,
                **cell_summary(res),
            }
            main_rows.append(row)
            eps = episode_rows(res)
            per_ep[(p, c)] = eps
            episodes_out.append({"preset": p, "controller": c, "episodes": eps})
            _log(
                f"[{i}/{total}] {p:24s} {c:16s} {n:4d} episodes {wall:6.1f} s | connected "
                f"{n - row['disconnected_episodes']}/{n}, robot {row['robot_collision_episodes']}, "
                f"obstacle {row['obstacle_collision_episodes']}, funnel "
                f"{row['funnel_violation_rate']}, e_d {_f(row['distance_error_rms'])}, "
                f"TV {_f(row['torque_variation'], 1)} | total {time.time() - t_start:.0f} s"
            )
    return main_rows, episodes_out, per_ep


def paired_rows(plan: Plan, per_ep: Mapping[tuple[str, str], Any]) -> list[dict[str, Any]]:
    """Every option beyond the paper (and every variant) against ``ppc`` on the same seeds."""
    rows = []
    if "ppc" in plan.controllers:
        for p in plan.presets:
            for c in plan.controllers:
                if (c in BEYOND_PAPER or c in plan.variants) and (p, c) in per_ep:
                    rows.append(
                        {"preset": p, "option": c, **paired(per_ep[(p, "ppc")], per_ep[(p, c)])}
                    )
    return rows


def run_sensitivity(plan: Plan, t_start: float) -> list[dict[str, Any]]:
    """The rate sweep: every setting x preset x controller of the plan."""
    rows: list[dict[str, Any]] = []
    for p in plan.sensitivity_presets:
        for label, ph, ctl, env in plan.sensitivity_settings:
            ov = {
                **plan.overrides,
                "sim.physics_dt": ph,
                "sim.controller_dt": ctl,
                "sim.env_dt": env,
            }
            for c in plan.sensitivity_controllers:
                t0 = time.time()
                res = evaluate(spec(c), p, plan.sensitivity_episodes, plan.seed, overrides=ov)
                wall = time.time() - t0
                row = {
                    "preset": p,
                    "controller": c,
                    "setting": label,
                    "physics_dt": ph,
                    "controller_dt": ctl,
                    "env_dt": env,
                    "seed": plan.seed,
                    "overrides": ov,
                    "wall_time_s": wall,
                    **cell_summary(res),
                }
                rows.append(row)
                _log(
                    f"[rates] {p:14s} {c:16s} {label:42s} {wall:6.1f} s | funnel "
                    f"{row['funnel_violation_rate']}, diverged {row['diverged_episodes']}, "
                    f"TV {_f(row['torque_variation'], 1)} | total {time.time() - t_start:.0f} s"
                )
    return rows


def _depth_analyses(plan: Plan) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The PPC by tree depth on ``large``, then with each suspect switched off, and the
    safety filter."""
    n_depth = min(plan.large_episodes, 100)
    ov = {} if plan.duration is None else {"sim.duration": float(plan.duration)}
    depth = depth_analysis("ppc", n_depth, plan.seed, ov)
    variants = [
        depth_analysis("ppc", min(n_depth, 20), plan.seed, {**ov, **extra})
        for extra in (
            {"faults.kind": "none", "disturbance.kind": "none", "model.uncertainty": 0.0},
            {
                "initial.distance_offset": 0.0,
                "initial.bearing_offset": 0.0,
                "initial.heading_offset": 0.0,
            },
            {"sim.physics_dt": 0.0025, "sim.controller_dt": 0.005},
        )
    ]
    variants.append(depth_analysis("ppc-safe", min(n_depth, 20), plan.seed, ov))
    return depth, variants


def _trace(record: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """Closest approach of followers 0 and 1 and the least obstacle clearance of a record."""
    d01 = np.linalg.norm(record["poses"][:, 1, :2] - record["poses"][:, 2, :2], axis=-1)
    return {
        "seed": seed,
        "min_follower01_distance": float(np.min(d01)),
        "time_of_min": float(record["time"][int(np.argmin(d01))]),
        "min_clearance": float(np.min(record["obstacle_clearance"])),
    }


def run_analyses(plan: Plan) -> tuple[dict[str, Any], dict[str, Any]]:
    """(analyses, recorded episodes) of the presets that show why a claim fails."""
    analyses: dict[str, Any] = {}
    records: dict[str, Any] = {}
    if "large" in plan.presets and "ppc" in plan.controllers:
        t0 = time.time()
        analyses["depth"], analyses["depth_variants"] = _depth_analyses(plan)
        _log(f"[analysis] depth on large {time.time() - t0:.1f} s")
    if "obstacles-simultaneous" in plan.presets:
        analyses["gap"] = obstacle_gap_analysis("obstacles-simultaneous", plan.episodes, plan.seed)
        names = [c for c in ("ppc", "ppc-safe") if c in plan.controllers]
        for c in names:
            res = evaluate(
                spec(c),
                "obstacles-simultaneous",
                1,
                plan.seed,
                overrides=plan.overrides,
                record=True,
            )
            records[c] = res["record"]
        analyses["trace"] = {c: _trace(records[c], plan.seed) for c in names}
    return analyses, records


def write_study_figures(
    folder: Path,
    plan: Plan,
    main_rows: Sequence[Mapping[str, Any]],
    analyses: Mapping[str, Any],
    records: Mapping[str, Any],
    sens_rows: Sequence[Mapping[str, Any]],
) -> list[str]:
    """The study's figures (training/studies/study_figures.py) into ``folder``; their paths."""
    from training.studies import study_figures as sf

    figures = [
        str(
            sf.figure_events(main_rows, plan.presets, plan.controllers, folder / "study_events.png")
        )
    ]
    if analyses.get("depth"):
        figures.append(
            str(sf.figure_depth(analyses["depth"], DEPTH_PRESET, folder / "study_large_depth.png"))
        )
    if records:
        figures.append(str(sf.figure_trace(records, folder / "study_simultaneous_trace.png")))
    if sens_rows:
        figures.append(
            str(
                sf.figure_sensitivity(
                    sens_rows, [s[0] for s in RATE_SETTINGS], folder / "study_rates.png"
                )
            )
        )
    return figures


def run_study(args: argparse.Namespace, command: str) -> dict[str, Any]:
    """Run the study of ``args``; its results document (``_episodes``: the per-episode
    cells, written to their own file)."""
    plan = make_plan(args)
    commit = git_commit()  # the code that runs, read before the figures are written
    t_start = time.time()
    main_rows, episodes_out, per_ep = run_grid(plan, t_start)
    pairs = paired_rows(plan, per_ep)
    sens_rows = run_sensitivity(plan, t_start)
    analyses, records = ({}, {}) if args.no_analyses else run_analyses(plan)
    figures = (
        []
        if args.no_figures
        else write_study_figures(Path(args.figures), plan, main_rows, analyses, records, sens_rows)
    )
    from formation_env import __version__

    doc = {
        "command": command,
        "version": __version__,
        "git_commit": commit,
        "wall_time_s": time.time() - t_start,
        "settings": {
            "episodes": plan.episodes,
            "large_episodes": plan.large_episodes,
            "sensitivity_episodes": plan.sensitivity_episodes,
            "seed": plan.seed,
            "presets": plan.presets,
            "controllers": plan.controllers,
            "variants": plan.variants,
            "sensitivity_presets": plan.sensitivity_presets,
            "sensitivity_controllers": plan.sensitivity_controllers,
            "rate_settings": [list(s) for s in plan.sensitivity_settings],
            "overrides": plan.overrides,
            "rho_inf": RHO_INF,
            "quick": bool(args.quick),
        },
        "main": main_rows,
        "paired": pairs,
        "sensitivity": sens_rows,
        "analyses": analyses,
        "figures": figures,
        "configs": {p: to_dict(get_preset(p, **plan.overrides)) for p in plan.presets},
    }
    doc["_episodes"] = episodes_out
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    from training.studies.study_tables import tables_markdown

    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = (
        shlex.join(["python -m training.studies.study", *argv_list])
        if argv_list
        else "python -m training.studies.study"
    )
    command = command.replace(
        "'python -m training.studies.study'", "python -m training.studies.study"
    )
    doc = run_study(args, command)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes = doc.pop("_episodes")
    write_json(doc, out / "study.json")
    # compact (one line): the per-episode rows of every cell are large
    (out / "study_episodes.json").write_text(
        json.dumps(
            jsonable({"command": command, "seed": args.seed, "cells": episodes}),
            separators=(",", ":"),
            allow_nan=False,
        )
        + "\n"
    )
    (out / "tables.md").write_text(tables_markdown(jsonable(doc), DEPTH_PRESET))
    _log(
        f"wrote {out / 'study.json'}, {out / 'study_episodes.json'}, {out / 'tables.md'}"
        + (f" and {len(doc['figures'])} figures" if doc["figures"] else "")
        + f" in {doc['wall_time_s']:.0f} s"
    )
    return 0


__all__ = [
    "BEYOND_PAPER",
    "DEFAULT_CONTROLLERS",
    "DEPTH_PRESET",
    "RATE_SETTINGS",
    "RHO_INF",
    "SENSITIVITY_CONTROLLERS",
    "SENSITIVITY_PRESETS",
    "STUDY_OVERRIDES",
    "Plan",
    "build_parser",
    "cell_summary",
    "chain_depths",
    "depth_analysis",
    "episode_rows",
    "main",
    "make_plan",
    "obstacle_gap_analysis",
    "paired",
    "paired_rows",
    "run_analyses",
    "run_grid",
    "run_sensitivity",
    "run_study",
    "spec",
    "write_study_figures",
]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
