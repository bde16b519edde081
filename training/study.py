"""The reference-controller study: the evidence behind docs/results.md.

Command::

    formation study --episodes 100 --out docs/results_data [--quick]
    (the same as ``python -m training.study ...``)

What it runs (every call of :func:`training.evaluate.evaluate` is one batch of all its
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

Outputs in ``--out``: ``study.json`` (every number, the settings, the git commit, the
package version and each preset's full config), ``study_episodes.json`` (the per-episode
rows), ``tables.md`` (markdown tables to paste into docs/results.md, written by
:mod:`training.study_tables`); figures in ``--figures`` (default ``docs/figures``, drawn by
:mod:`training.study_figures`).

``--quick``: 4 episodes, two presets, three controllers, a reduced sensitivity sweep - a
smoke run of the whole pipeline (its numbers are not evidence).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from formation_env.config import to_dict
from formation_env.presets import get_preset, list_presets
from training.evaluate import evaluate
from training.formatting import fmt_cell as _f
from training.jsonio import finite_or_none, jsonable, write_json
from training.policies import PolicySpec, check_controller_name
from training.provenance import git_commit
from training.statistics import Z_CHANNELS

DEFAULT_CONTROLLERS = ("ppc", "ppc-nonadaptive", "classical", "potential-field",
                       "ppc-own", "ppc-safe", "ppc-own-safe", "classical-safe")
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
STUDY_OVERRIDES = {"termination.on_collision": False}
RHO_INF = {"distance": 0.1, "bearing": 0.1}
"""The PPC's steady-state funnel widths (``PPCConfig.distance_end`` [m], ``bearing_end``
[rad]) against which the steady-state errors are read."""
DEPTH_PRESET = "large"


# --------------------------------------------------------------------------- helpers
def _diagnostics(controller: Any) -> dict[str, np.ndarray]:
    """The inner controller's diagnostics (the PPC and the safety filter provide them)."""
    return controller.diagnostics()


def spec(name: str, controller_overrides: Mapping[str, Any] | None = None) -> PolicySpec:
    """A reference-controller policy by ``baselines.make_controller`` name.

    Built as a :class:`PolicySpec` because ``training.evaluate.make_policy`` accepts only
    its own list of names (not ``ppc-safe`` etc.); the simulator resolves any
    ``make_controller`` name itself.
    """
    if name == "zero":
        return PolicySpec(label="zero", action_mode="torque")
    return PolicySpec(label=name, action_mode="residual", controller=name,
                      controller_overrides=dict(controller_overrides or {}))


def cell_summary(result: Mapping[str, Any]) -> dict[str, Any]:
    """The study's numbers of one (preset, controller) evaluation."""
    rows = result["per_episode"]
    n = len(rows)
    d = [r["distance_error_rms"] for r in rows if r["window_substeps"] > 0]
    p = [r["bearing_error_rms"] for r in rows if r["window_substeps"] > 0]
    d = [x for x in d if x is not None and math.isfinite(x)]
    p = [x for x in p if x is not None and math.isfinite(x)]
    out: dict[str, Any] = {
        "episodes": n,
        "connectivity_rate": result["connectivity_rate"],
        "connectivity_rate_ci95": result["connectivity_rate_ci95"],
        "disconnected_episodes": int(sum(not r["connected"] for r in rows)),
        "robot_collision_episodes": result["robot_collision_episodes"],
        "obstacle_collision_episodes": result["obstacle_collision_episodes"],
        "collision_episodes": result["collision_episodes"],
        "collision_rate_ci95": result["collision_rate_ci95"],
        "min_obstacle_clearance": result["min_obstacle_clearance"],
        "funnel_violation_rate": result["funnel_violation_rate"],
        "funnel_violation_rate_ci95": result.get("funnel_violation_rate_ci95"),
        "max_abs_z": result["max_abs_z"],
        "distance_error_rms": result["distance_error_rms"],
        "distance_error_rms_ci95": result["distance_error_rms_ci95"],
        "bearing_error_rms": result["bearing_error_rms"],
        "bearing_error_rms_ci95": result["bearing_error_rms_ci95"],
        "distance_error_rms_median": float(np.median(d)) if d else None,
        "bearing_error_rms_median": float(np.median(p)) if p else None,
        "share_distance_rms_within_rho_inf": (float(np.mean(np.asarray(d) <= RHO_INF["distance"]))
                                              if d else None),
        "share_bearing_rms_within_rho_inf": (float(np.mean(np.asarray(p) <= RHO_INF["bearing"]))
                                             if p else None),
        "torque_rms": result["torque_rms"],
        "torque_rms_ci95": result["torque_rms_ci95"],
        "torque_variation": result["torque_variation"],
        "torque_variation_ci95": result["torque_variation_ci95"],
        "torque_variation_median": finite_or_none(np.median([r["torque_variation"] for r in rows])),
        "peak_torque": result["peak_torque"],
        "diverged_episodes": result["diverged_episodes"],
        "window_episodes": result["window_episodes"],
    }
    mz = [r["max_abs_z"] for r in rows if r.get("max_abs_z") is not None]
    if mz:
        arr = np.asarray(mz, dtype=float)
        out["max_abs_z_median"] = {c: float(v) for c, v in zip(Z_CHANNELS, np.median(arr, axis=0))}
        out["max_abs_z_p95"] = {c: float(v) for c, v in zip(Z_CHANNELS,
                                                             np.percentile(arr, 95, axis=0))}
    else:
        out["max_abs_z_median"] = out["max_abs_z_p95"] = None
    return out


def episode_rows(result: Mapping[str, Any]) -> list[dict[str, Any]]:
    keep = ("seed", "connected", "robot_collision", "obstacle_collision", "funnel_violation",
            "distance_error_rms", "bearing_error_rms", "min_obstacle_clearance", "torque_rms",
            "torque_variation", "peak_torque", "max_abs_z", "diverged")
    return [{k: r.get(k) for k in keep} for r in result["per_episode"]]


def paired(base: Sequence[Mapping[str, Any]], other: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-episode comparison on the same seeds: events removed / introduced by ``other``."""
    b = {r["seed"]: r for r in base}
    o = {r["seed"]: r for r in other}
    seeds = sorted(set(b) & set(o))
    out: dict[str, Any] = {"episodes": len(seeds)}
    for key, bad in (("robot_collision", lambda r: bool(r["robot_collision"])),
                     ("obstacle_collision", lambda r: bool(r["obstacle_collision"])),
                     ("disconnected", lambda r: not r["connected"]),
                     ("funnel_violation", lambda r: bool(r["funnel_violation"]))):
        removed = sum(bad(b[s]) and not bad(o[s]) for s in seeds)
        introduced = sum(bad(o[s]) and not bad(b[s]) for s in seeds)
        out[key] = {"base": sum(bad(b[s]) for s in seeds), "option": sum(bad(o[s]) for s in seeds),
                    "removed": removed, "introduced": introduced}
    db = [b[s]["min_obstacle_clearance"] for s in seeds]
    do = [o[s]["min_obstacle_clearance"] for s in seeds]
    fin = [(x, y) for x, y in zip(db, do) if x is not None and y is not None
           and math.isfinite(x) and math.isfinite(y)]
    out["median_clearance_change"] = float(np.median([y - x for x, y in fin])) if fin else None
    return out


# --------------------------------------------------------------------------- analyses
def chain_depths(parents: Sequence[int]) -> np.ndarray:
    """Depth in the tree of every follower (1 = child of the root leader)."""
    depth = np.zeros(len(parents), dtype=int)
    for k, p in enumerate(parents):  # parents precede children in every preset
        depth[k] = 1 if p == 0 else depth[p - 1] + 1
    return depth


def depth_analysis(controller: str, episodes: int, seed: int,
                   overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Per-follower max |z| and first-violation time of the PPC on ``large``, by depth."""
    from formation_env.core import FormationSim

    cfg = get_preset(DEPTH_PRESET, **{**STUDY_OVERRIDES, **dict(overrides or {})})
    sim = FormationSim(cfg, batch_size=episodes, controller=controller)
    sim.reset(np.arange(episodes) + seed)
    f = cfg.num_followers
    zero = np.zeros((episodes, f, 2))
    first = np.full((episodes, f), np.inf)
    first_channel = np.full((episodes, f), -1)
    prev = np.zeros((episodes, f), bool)
    for k in range(cfg.sim.max_steps):
        out = sim.step(zero)
        new = out.funnel_violation & ~prev
        if new.any():
            z = np.abs(_diagnostics(sim.controller)["max_abs_z"])  # (B, F, 5)
            ch = np.argmax(z >= 1.0, axis=-1)
            first = np.where(new, (k + 1) * cfg.sim.env_dt, first)
            first_channel = np.where(new, ch, first_channel)
        prev = out.funnel_violation.copy()
    mz = _diagnostics(sim.controller)["max_abs_z"]  # (B, F, 5)
    depth = chain_depths(cfg.formation.parents)
    rows = []
    for dep in range(1, depth.max() + 1):
        sel = depth == dep
        m = mz[:, sel].max(axis=-1)  # (B, n) max over channels
        fv = np.isfinite(first[:, sel])
        chans = first_channel[:, sel][fv]
        rows.append({
            "depth": dep,
            "followers": np.flatnonzero(sel).tolist(),
            "max_abs_z_median": float(np.median(m)),
            "max_abs_z_p10": float(np.percentile(m, 10)),
            "max_abs_z_p90": float(np.percentile(m, 90)),
            "violation_share": float(fv.mean()),
            "first_violation_time_median": float(np.median(first[:, sel][fv])) if fv.any() else None,
            "first_channel_counts": {Z_CHANNELS[c]: int(np.sum(chans == c)) for c in range(5)
                                     if np.any(chans == c)},
        })
    return {"controller": controller, "episodes": episodes, "seed": seed,
            "overrides": dict(overrides or {}), "by_depth": rows}


def obstacle_gap_analysis(preset: str, episodes: int, seed: int) -> dict[str, Any]:
    """Surface-to-surface gap between the two obstacles of ``preset`` per seed, against the
    3 R_m two followers need to pass between them side by side (each R_m from an obstacle
    surface, R_m from each other)."""
    from formation_env.scenario import sample_batch

    cfg = get_preset(preset)
    ep = sample_batch(cfg, np.arange(episodes) + seed)
    obs = np.asarray(ep.obstacles)  # (B, K, 3)
    if obs.shape[1] < 2:
        return {}
    centre = np.linalg.norm(obs[:, 0, :2] - obs[:, 1, :2], axis=-1)
    gap = centre - obs[:, 0, 2] - obs[:, 1, 2]
    rm = cfg.sensing.collision_radius
    return {"preset": preset, "episodes": episodes, "seed": seed, "collision_radius": rm,
            "needed": 3 * rm, "gap_min": float(gap.min()), "gap_median": float(np.median(gap)),
            "gap_max": float(gap.max()), "share_gap_below_needed": float(np.mean(gap < 3 * rm))}



# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.study",
        description="The reference-controller study of docs/results.md: every controller on "
                    "every preset, the options beyond the paper on the same seeds, the rate "
                    "sensitivity and the analyses behind its findings.")
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell (default 100)")
    p.add_argument("--large-episodes", type=int, default=None,
                   help="episodes for the 16-follower 'large' preset (default: --episodes)")
    p.add_argument("--sensitivity-episodes", type=int, default=None,
                   help="episodes per rate-sensitivity cell (default: --episodes)")
    p.add_argument("--seed", type=int, default=1000,
                   help="episode k uses seed SEED + k (default 1000, away from the 0-15 used "
                        "while tuning)")
    p.add_argument("--out", default="docs/results_data", help="folder for study.json, tables.md")
    p.add_argument("--figures", default="docs/figures", help="folder for the figures")
    p.add_argument("--presets", nargs="+", default=None, help="presets (default: all)")
    p.add_argument("--controllers", nargs="+", default=None,
                   help=f"registered controller names (`formation controllers`; default: "
                        f"{' '.join(DEFAULT_CONTROLLERS)})")
    p.add_argument("--sensitivity-presets", nargs="*", default=None,
                   help=f"presets of the rate sweep (default: {' '.join(SENSITIVITY_PRESETS)}; "
                        "none to skip)")
    p.add_argument("--sensitivity-controllers", nargs="+", default=None)
    p.add_argument("--variant", action="append", default=[], metavar="LABEL=NAME:JSON",
                   help="an extra controller column: LABEL is make_controller NAME with the "
                        "overrides JSON, e.g. 'ppc-safe-torque=ppc-safe:{\"safety\": "
                        "{\"mode\": \"torque\"}}' (repeatable; appended to --controllers)")
    p.add_argument("--duration", type=float, default=None,
                   help="override every episode's length [s] (smoke tests only)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-analyses", action="store_true", help="skip the depth/gap/trace analyses")
    p.add_argument("--quick", action="store_true",
                   help="smoke run: 4 episodes, presets default + obstacles-simultaneous, "
                        "controllers ppc ppc-safe classical, short rate sweep")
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
        sens_presets = list(SENSITIVITY_PRESETS) if args.sensitivity_presets is None \
            else args.sensitivity_presets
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
    return Plan(episodes=episodes, presets=presets, controllers=controllers, variants=variants,
                large_episodes=args.large_episodes or episodes,
                sensitivity_presets=sens_presets, sensitivity_settings=sens_settings,
                sensitivity_episodes=args.sensitivity_episodes or episodes,
                sensitivity_controllers=args.sensitivity_controllers
                or list(SENSITIVITY_CONTROLLERS),
                overrides=base_ov, seed=args.seed, duration=args.duration)


def run_grid(plan: Plan, t_start: float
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
            row = {"preset": p, "controller": c, "seed": plan.seed, "overrides": plan.overrides,
                   "controller_spec": list(plan.variants.get(c, (c, {}))),
                   "wall_time_s": wall, **cell_summary(res)}
            main_rows.append(row)
            eps = episode_rows(res)
            per_ep[(p, c)] = eps
            episodes_out.append({"preset": p, "controller": c, "episodes": eps})
            _log(f"[{i}/{total}] {p:24s} {c:16s} {n:4d} episodes {wall:6.1f} s | connected "
                 f"{n - row['disconnected_episodes']}/{n}, robot {row['robot_collision_episodes']}, "
                 f"obstacle {row['obstacle_collision_episodes']}, funnel "
                 f"{row['funnel_violation_rate']}, e_d {_f(row['distance_error_rms'])}, "
                 f"TV {_f(row['torque_variation'], 1)} | total {time.time() - t_start:.0f} s")
    return main_rows, episodes_out, per_ep


def paired_rows(plan: Plan, per_ep: Mapping[tuple[str, str], Any]) -> list[dict[str, Any]]:
    """Every option beyond the paper (and every variant) against ``ppc`` on the same seeds."""
    rows = []
    if "ppc" in plan.controllers:
        for p in plan.presets:
            for c in plan.controllers:
                if (c in BEYOND_PAPER or c in plan.variants) and (p, c) in per_ep:
                    rows.append({"preset": p, "option": c,
                                 **paired(per_ep[(p, "ppc")], per_ep[(p, c)])})
    return rows


def run_sensitivity(plan: Plan, t_start: float) -> list[dict[str, Any]]:
    """The rate sweep: every setting x preset x controller of the plan."""
    rows: list[dict[str, Any]] = []
    for p in plan.sensitivity_presets:
        for label, ph, ctl, env in plan.sensitivity_settings:
            ov = {**plan.overrides, "sim.physics_dt": ph, "sim.controller_dt": ctl,
                  "sim.env_dt": env}
            for c in plan.sensitivity_controllers:
                t0 = time.time()
                res = evaluate(spec(c), p, plan.sensitivity_episodes, plan.seed, overrides=ov)
                wall = time.time() - t0
                row = {"preset": p, "controller": c, "setting": label, "physics_dt": ph,
                       "controller_dt": ctl, "env_dt": env, "seed": plan.seed, "overrides": ov,
                       "wall_time_s": wall, **cell_summary(res)}
                rows.append(row)
                _log(f"[rates] {p:14s} {c:16s} {label:42s} {wall:6.1f} s | funnel "
                     f"{row['funnel_violation_rate']}, diverged {row['diverged_episodes']}, "
                     f"TV {_f(row['torque_variation'], 1)} | total {time.time() - t_start:.0f} s")
    return rows


def _depth_analyses(plan: Plan) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The PPC by tree depth on ``large``, then with each suspect switched off, and the
    safety filter."""
    n_depth = min(plan.large_episodes, 100)
    ov = {} if plan.duration is None else {"sim.duration": float(plan.duration)}
    depth = depth_analysis("ppc", n_depth, plan.seed, ov)
    variants = [
        depth_analysis("ppc", min(n_depth, 20), plan.seed, {**ov, **extra})
        for extra in ({"faults.kind": "none", "disturbance.kind": "none",
                       "model.uncertainty": 0.0},
                      {"initial.distance_offset": 0.0, "initial.bearing_offset": 0.0,
                       "initial.heading_offset": 0.0},
                      {"sim.physics_dt": 0.0025, "sim.controller_dt": 0.005})]
    variants.append(depth_analysis("ppc-safe", min(n_depth, 20), plan.seed, ov))
    return depth, variants


def _trace(record: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """Closest approach of followers 0 and 1 and the least obstacle clearance of a record."""
    d01 = np.linalg.norm(record["poses"][:, 1, :2] - record["poses"][:, 2, :2], axis=-1)
    return {"seed": seed, "min_follower01_distance": float(np.min(d01)),
            "time_of_min": float(record["time"][int(np.argmin(d01))]),
            "min_clearance": float(np.min(record["obstacle_clearance"]))}


def run_analyses(plan: Plan) -> tuple[dict[str, Any], dict[str, Any]]:
    """(analyses, recorded episodes) of the presets that show why a claim fails."""
    analyses: dict[str, Any] = {}
    records: dict[str, Any] = {}
    if "large" in plan.presets and "ppc" in plan.controllers:
        t0 = time.time()
        analyses["depth"], analyses["depth_variants"] = _depth_analyses(plan)
        _log(f"[analysis] depth on large {time.time() - t0:.1f} s")
    if "obstacles-simultaneous" in plan.presets:
        analyses["gap"] = obstacle_gap_analysis("obstacles-simultaneous", plan.episodes,
                                                plan.seed)
        names = [c for c in ("ppc", "ppc-safe") if c in plan.controllers]
        for c in names:
            res = evaluate(spec(c), "obstacles-simultaneous", 1, plan.seed,
                           overrides=plan.overrides, record=True)
            records[c] = res["record"]
        analyses["trace"] = {c: _trace(records[c], plan.seed) for c in names}
    return analyses, records


def write_study_figures(folder: Path, plan: Plan, main_rows: Sequence[Mapping[str, Any]],
                        analyses: Mapping[str, Any], records: Mapping[str, Any],
                        sens_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The study's figures (training/study_figures.py) into ``folder``; their paths."""
    from training import study_figures as sf

    figures = [str(sf.figure_events(main_rows, plan.presets, plan.controllers,
                                    folder / "study_events.png"))]
    if analyses.get("depth"):
        figures.append(str(sf.figure_depth(analyses["depth"], DEPTH_PRESET,
                                           folder / "study_large_depth.png")))
    if records:
        figures.append(str(sf.figure_trace(records, folder / "study_simultaneous_trace.png")))
    if sens_rows:
        figures.append(str(sf.figure_sensitivity(sens_rows, [s[0] for s in RATE_SETTINGS],
                                                 folder / "study_rates.png")))
    return figures


def run_study(args: argparse.Namespace, command: str) -> dict[str, Any]:
    """Run the study of ``args``; its results document (``_episodes``: the per-episode
    cells, written to their own file)."""
    plan = make_plan(args)
    t_start = time.time()
    main_rows, episodes_out, per_ep = run_grid(plan, t_start)
    pairs = paired_rows(plan, per_ep)
    sens_rows = run_sensitivity(plan, t_start)
    analyses, records = ({}, {}) if args.no_analyses else run_analyses(plan)
    figures = [] if args.no_figures else write_study_figures(
        Path(args.figures), plan, main_rows, analyses, records, sens_rows)
    from formation_env import __version__

    doc = {
        "command": command,
        "version": __version__,
        "git_commit": git_commit(),
        "wall_time_s": time.time() - t_start,
        "settings": {"episodes": plan.episodes, "large_episodes": plan.large_episodes,
                     "sensitivity_episodes": plan.sensitivity_episodes, "seed": plan.seed,
                     "presets": plan.presets, "controllers": plan.controllers,
                     "variants": plan.variants, "sensitivity_presets": plan.sensitivity_presets,
                     "sensitivity_controllers": plan.sensitivity_controllers,
                     "rate_settings": [list(s) for s in plan.sensitivity_settings],
                     "overrides": plan.overrides, "rho_inf": RHO_INF, "quick": bool(args.quick)},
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
    from training.study_tables import tables_markdown

    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    argv_list = list(sys.argv[1:] if argv is None else argv)
    command = shlex.join(["python -m training.study", *argv_list]) if argv_list \
        else "python -m training.study"
    command = command.replace("'python -m training.study'", "python -m training.study")
    doc = run_study(args, command)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes = doc.pop("_episodes")
    write_json(doc, out / "study.json")
    # compact (one line): the per-episode rows of every cell are large
    (out / "study_episodes.json").write_text(json.dumps(
        jsonable({"command": command, "seed": args.seed, "cells": episodes}),
        separators=(",", ":"), allow_nan=False) + "\n")
    (out / "tables.md").write_text(tables_markdown(jsonable(doc), DEPTH_PRESET))
    _log(f"wrote {out / 'study.json'}, {out / 'study_episodes.json'}, {out / 'tables.md'}"
         + (f" and {len(doc['figures'])} figures" if doc["figures"] else "")
         + f" in {doc['wall_time_s']:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
