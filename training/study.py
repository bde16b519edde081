"""The reference-controller study (issue 4, items 7 and 8): the evidence behind docs/results.md.

Command::

    python -m training.study --episodes 100 --out docs/results_data [--quick]
    (also ``formation study ...`` once the CLI wires it to ``training.study:main``)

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
rows), ``tables.md`` (markdown tables to paste into docs/results.md); figures in
``--figures`` (default ``docs/figures``).

``--quick``: 4 episodes, two presets, three controllers, a reduced sensitivity sweep - a
smoke run of the whole pipeline (its numbers are not evidence).
"""

from __future__ import annotations

import argparse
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
from training.evaluate import PolicySpec, evaluate, git_commit, jsonable, write_json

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
Z_CHANNELS = ("distance", "bearing", "heading", "linear_velocity", "angular_velocity")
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


def _finite(x: Any) -> float | None:
    if x is None:
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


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
        "torque_variation_median": _finite(np.median([r["torque_variation"] for r in rows])),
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


# --------------------------------------------------------------------------- figures
def _figure(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (7.0, 4.0)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def figure_events(main: Sequence[Mapping[str, Any]], presets: Sequence[str],
                  controllers: Sequence[str], path: Path) -> Path:
    """Share of episodes with a robot-robot collision, an obstacle collision, a
    disconnection, per preset and controller (grouped bars)."""
    import matplotlib

    with matplotlib.rc_context({"font.size": 8}):
        fig, axes = _figure(3, 1, (10.0, 8.0))
        cell = {(r["preset"], r["controller"]): r for r in main}
        width = 0.8 / max(len(controllers), 1)
        x = np.arange(len(presets))
        for ax, (key, title) in zip(axes[:, 0], (
                ("robot_collision_episodes", "episodes with a robot-robot collision"),
                ("obstacle_collision_episodes", "episodes with an obstacle collision"),
                ("disconnected_episodes", "episodes with an edge out of range"))):
            for i, c in enumerate(controllers):
                vals = [100.0 * cell[(p, c)][key] / cell[(p, c)]["episodes"]
                        if (p, c) in cell else np.nan for p in presets]
                ax.bar(x + (i - (len(controllers) - 1) / 2) * width, vals, width, label=c)
            ax.set_ylabel("% of episodes")
            ax.set_title(title)
            ax.set_xticks(x)
            ax.set_xticklabels(presets, rotation=20, ha="right")
            ax.set_ylim(0, 105)
        axes[0, 0].legend(ncol=4, loc="upper left")
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return path


def figure_depth(analysis: Mapping[str, Any], path: Path) -> Path:
    rows = analysis["by_depth"]
    dep = [r["depth"] for r in rows]
    med = [r["max_abs_z_median"] for r in rows]
    lo = [r["max_abs_z_p10"] for r in rows]
    hi = [r["max_abs_z_p90"] for r in rows]
    fig, axes = _figure(1, 1, (6.0, 3.6))
    ax = axes[0, 0]
    ax.fill_between(dep, lo, hi, alpha=0.3, label="10-90 % of episodes")
    ax.plot(dep, med, "o-", label="median")
    ax.axhline(1.0, color="red", ls="--", lw=1, label="|z| = 1 (funnel boundary)")
    ax.set_yscale("log")
    ax.set_xlabel("depth of the follower in the tree (1 = child of the root leader)")
    ax.set_ylabel("max over the episode and z1..z5 of |z|")
    ax.set_title(f"{analysis['controller']} on {DEPTH_PRESET} "
                 f"({analysis['episodes']} episodes, seeds {analysis['seed']}..)")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def figure_trace(records: Mapping[str, Mapping[str, Any]], path: Path) -> Path:
    """Paths and the follower-0/follower-1 distance of one recorded episode per controller."""
    from matplotlib.patches import Circle

    names = list(records)
    fig, axes = _figure(2, len(names), (5.0 * len(names), 7.5))
    for j, name in enumerate(names):
        rec = records[name]
        poses = np.asarray(rec["poses"])
        t = np.asarray(rec["time"])
        rm = float(rec["collision_radius"])
        ax = axes[0, j]
        for k in range(poses.shape[1]):
            label = "leader" if k == 0 else f"follower {k - 1}"
            ax.plot(poses[:, k, 0], poses[:, k, 1], lw=1, label=label,
                    color="black" if k == 0 else None)
        for ob in np.asarray(rec["obstacles"]):
            ax.add_patch(Circle(ob[:2], ob[2], color="gray", alpha=0.6))
            ax.add_patch(Circle(ob[:2], ob[2] + rm, fill=False, ls="--", color="gray"))
        d01 = np.linalg.norm(poses[:, 1, :2] - poses[:, 2, :2], axis=-1)
        k = int(np.argmin(d01))
        ax.plot(poses[k, 1:3, 0], poses[k, 1:3, 1], "rx", ms=8, label=f"closest, t = {t[k]:.1f} s")
        ax.set_aspect("equal")
        ax.set_title(f"{name}: paths (dashed: obstacle + R_m)")
        ax.legend(fontsize=7)
        ax2 = axes[1, j]
        ax2.plot(t, d01, label="|p(follower 0) - p(follower 1)| [m]")
        ax2.axhline(rm, color="red", ls="--", lw=1, label="R_m")
        ax2.plot(t, np.asarray(rec["bearing"])[:, 0], label="psi follower 0 [rad]")
        ax2.plot(t, np.asarray(rec["bearing"])[:, 1], label="psi follower 1 [rad]")
        clr = np.asarray(rec["obstacle_clearance"]).min(axis=1)
        ax2.plot(t, np.clip(clr, -2, 6), label="min obstacle clearance [m]")
        ax2.axhline(0.0, color="black", lw=0.8)
        ax2.set_xlabel("t [s]")
        ax2.set_ylim(-2.2, 6.0)
        ax2.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def figure_sensitivity(sens: Sequence[Mapping[str, Any]], path: Path) -> Path:
    presets = sorted({r["preset"] for r in sens}, key=lambda p: [r["preset"] for r in sens].index(p))
    labels = [s[0] for s in RATE_SETTINGS if any(r["setting"] == s[0] for r in sens)]
    ctrls = sorted({r["controller"] for r in sens}, key=lambda c: [r["controller"] for r in sens].index(c))
    fig, axes = _figure(2, len(presets), (5.5 * len(presets), 6.5))
    cell = {(r["preset"], r["controller"], r["setting"]): r for r in sens}
    x = np.arange(len(labels))
    width = 0.8 / max(len(ctrls), 1)
    for j, p in enumerate(presets):
        for i, c in enumerate(ctrls):
            tv = [(cell.get((p, c, s)) or {}).get("torque_variation") for s in labels]
            fv = [(cell.get((p, c, s)) or {}).get("funnel_violation_rate") for s in labels]
            axes[0, j].bar(x + (i - (len(ctrls) - 1) / 2) * width,
                           [np.nan if v is None else v for v in tv], width, label=c)
            axes[1, j].bar(x + (i - (len(ctrls) - 1) / 2) * width,
                           [np.nan if v is None else 100 * v for v in fv], width, label=c)
        axes[0, j].set_yscale("log")
        axes[0, j].set_title(f"{p}: torque total variation [N m/s] (mean)")
        axes[1, j].set_title(f"{p}: episodes with a funnel violation [%]")
        for ax in axes[:, j]:
            ax.set_xticks(x)
            ax.set_xticklabels([s.replace("physics ", "ph ").replace("controller ", "ctl ")
                                for s in labels], rotation=25, ha="right", fontsize=7)
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


# --------------------------------------------------------------------------- tables
def _f(x: Any, digits: int = 3) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = _finite(x)
    if x is None:
        return "-"
    if abs(x) >= 1000:
        return f"{x:.3g}" if abs(x) < 1e6 else f"{x:.1e}"
    if abs(x) >= 100:
        return f"{x:.0f}"
    return f"{x:.{digits}f}"


def _z(mz: Mapping[str, float] | None) -> str:
    if not mz:
        return "-"
    return ", ".join(_f(mz[c], 2) for c in Z_CHANNELS)


def tables_markdown(doc: Mapping[str, Any]) -> str:
    main = doc["main"]
    presets = doc["settings"]["presets"]
    ctrls = doc["settings"]["controllers"]
    cell = {(r["preset"], r["controller"]): r for r in main}
    lines: list[str] = []
    cmd = doc["command"]
    lines += [f"Produced by `{cmd}` (git {doc['git_commit']}, formation_env {doc['version']}); "
              f"episode k of every cell uses seed {doc['settings']['seed']} + k; termination on "
              "collision off (every episode runs its full length).", ""]

    def matrix(title: str, fn) -> None:
        lines.append(f"**{title}**")
        lines.append("")
        lines.append("| preset | " + " | ".join(f"`{c}`" for c in ctrls) + " |")
        lines.append("|---|" + "---|" * len(ctrls))
        for p in presets:
            vals = [fn(cell[(p, c)]) if (p, c) in cell else "-" for c in ctrls]
            lines.append(f"| {p} | " + " | ".join(vals) + " |")
        lines.append("")

    def frac(key: str):
        return lambda r: f"{r[key]}/{r['episodes']}"

    matrix("Connectivity kept on every edge at every physics sub-step (episodes)",
           lambda r: f"{r['episodes'] - r['disconnected_episodes']}/{r['episodes']}")
    matrix("Episodes with a robot-robot collision (any pair, centre distance < R_m)",
           frac("robot_collision_episodes"))
    matrix("Episodes with an obstacle collision (clearance < 0)", frac("obstacle_collision_episodes"))
    matrix("Minimum obstacle clearance over all episodes [m]",
           lambda r: _f(r["min_obstacle_clearance"], 2))
    matrix("Episodes with a funnel violation (any |z| >= 1; PPC family only)",
           lambda r: "-" if r["funnel_violation_rate"] is None
           else f"{round(r['funnel_violation_rate'] * r['episodes'])}/{r['episodes']}")
    matrix("Steady-state distance error RMS [m], mean over episodes (share of episodes <= rho(inf) = 0.1 m)",
           lambda r: f"{_f(r['distance_error_rms'])} ({_f(r['share_distance_rms_within_rho_inf'], 2)})")
    matrix("Steady-state bearing error RMS [rad] against the nominal bearing, mean (share <= rho(inf) = 0.1 rad)",
           lambda r: f"{_f(r['bearing_error_rms'])} ({_f(r['share_bearing_rms_within_rho_inf'], 2)})")
    matrix("Applied torque RMS [N m], mean over episodes", lambda r: _f(r["torque_rms"], 1))
    matrix("Applied torque total variation [N m/s], mean (median)",
           lambda r: f"{_f(r['torque_variation'], 1)} ({_f(r['torque_variation_median'], 1)})")
    matrix("Peak |applied torque| [N m]", lambda r: _f(r["peak_torque"], 0))

    lines.append("**Max |z| per channel (z1 distance, z2 bearing, z3 heading, z4 linear velocity, "
                 "z5 angular velocity): maximum over all episodes / 95th percentile over episodes**")
    lines.append("")
    lines.append("| preset | controller | max | p95 |")
    lines.append("|---|---|---|---|")
    for p in presets:
        for c in ctrls:
            r = cell.get((p, c))
            if r is None or not r["max_abs_z"]:
                continue
            lines.append(f"| {p} | `{c}` | {_z(r['max_abs_z'])} | {_z(r['max_abs_z_p95'])} |")
    lines.append("")

    if doc.get("paired"):
        lines.append("**Options beyond the paper vs `ppc`, same seeds: episodes with the event "
                     "under ppc -> under the option (removed / introduced)**")
        lines.append("")
        lines.append("| preset | option | robot-robot | obstacle | disconnected | funnel violation | "
                     "median change of min clearance [m] |")
        lines.append("|---|---|---|---|---|---|---|")
        for row in doc["paired"]:
            def ev(k: str) -> str:
                e = row[k]
                return f"{e['base']} -> {e['option']} (-{e['removed']} / +{e['introduced']})"
            lines.append(f"| {row['preset']} | `{row['option']}` | {ev('robot_collision')} | "
                         f"{ev('obstacle_collision')} | {ev('disconnected')} | {ev('funnel_violation')} | "
                         f"{_f(row['median_clearance_change'], 3)} |")
        lines.append("")

    if doc.get("sensitivity"):
        lines.append("**Rate sensitivity (physics step, controller period)**")
        lines.append("")
        lines.append("| preset | controller | setting | connected | robot / obstacle collisions | "
                     "funnel viol. | max \\|z\\| (z1..z5) | e_d RMS [m] | e_psi RMS [rad] | "
                     "tau RMS [N m] | TV [N m/s] | peak [N m] | diverged |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in doc["sensitivity"]:
            fv = "-" if r["funnel_violation_rate"] is None else \
                f"{round(r['funnel_violation_rate'] * r['episodes'])}/{r['episodes']}"
            lines.append(
                f"| {r['preset']} | `{r['controller']}` | {r['setting']} | "
                f"{r['episodes'] - r['disconnected_episodes']}/{r['episodes']} | "
                f"{r['robot_collision_episodes']} / {r['obstacle_collision_episodes']} | {fv} | "
                f"{_z(r['max_abs_z'])} | {_f(r['distance_error_rms'])} | {_f(r['bearing_error_rms'])} | "
                f"{_f(r['torque_rms'], 1)} | {_f(r['torque_variation'], 1)} | {_f(r['peak_torque'], 0)} | "
                f"{r['diverged_episodes']} |")
        lines.append("")

    an = doc.get("analyses", {})
    if an.get("depth"):
        a = an["depth"]
        lines.append(f"**`{a['controller']}` on `{DEPTH_PRESET}` by tree depth "
                     f"({a['episodes']} episodes, seeds {a['seed']}..)**")
        lines.append("")
        lines.append("| depth | followers | median max \\|z\\| (10-90 %) | episodes with a violation | "
                     "median first-violation time [s] | first channel (counts) |")
        lines.append("|---|---|---|---|---|---|")
        for r in a["by_depth"]:
            lines.append(f"| {r['depth']} | {r['followers']} | {_f(r['max_abs_z_median'], 2)} "
                         f"({_f(r['max_abs_z_p10'], 2)}-{_f(r['max_abs_z_p90'], 2)}) | "
                         f"{_f(r['violation_share'], 2)} | {_f(r['first_violation_time_median'], 1)} | "
                         f"{r['first_channel_counts']} |")
        lines.append("")
    for key in ("depth_variants",):
        for a in an.get(key, []):
            lines.append(f"- `{a['controller']}` on `{DEPTH_PRESET}` with {a['overrides']}: median max |z| "
                         "by depth " + ", ".join(f"{r['depth']}: {_f(r['max_abs_z_median'], 2)}"
                                                 for r in a["by_depth"]))
        if an.get(key):
            lines.append("")
    if an.get("gap"):
        g = an["gap"]
        lines.append(f"**`{g['preset']}` obstacle geometry ({g['episodes']} seeds):** surface-to-surface "
                     f"gap between the two obstacles {_f(g['gap_min'], 2)}-{_f(g['gap_max'], 2)} m "
                     f"(median {_f(g['gap_median'], 2)}); two followers passing between them side by "
                     f"side need 3 R_m = {_f(g['needed'], 2)} m; gap below that in "
                     f"{_f(100 * g['share_gap_below_needed'], 0)} % of the seeds.")
        lines.append("")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m training.study",
        description="The reference-controller study of docs/results.md (issue 4 items 7, 8).")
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
                   help=f"controllers (default: {' '.join(DEFAULT_CONTROLLERS)})")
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


def run_study(args: argparse.Namespace, command: str) -> dict[str, Any]:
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
    variants: dict[str, tuple[str, dict[str, Any]]] = {}
    for item in args.variant:
        label, _, rest = item.partition("=")
        name, _, js = rest.partition(":")
        if not label or not name:
            raise SystemExit(f"--variant expects LABEL=NAME:JSON; got {item!r}")
        variants[label] = (name, json.loads(js) if js else {})
    controllers = [*controllers, *[v for v in variants if v not in controllers]]

    def make_spec(label: str) -> PolicySpec:
        if label in variants:
            name, ov = variants[label]
            s = spec(name, ov)
            s.label = label
            return s
        return spec(label)

    large_eps = args.large_episodes or episodes
    sens_eps = args.sensitivity_episodes or episodes
    sens_ctrls = args.sensitivity_controllers or list(SENSITIVITY_CONTROLLERS)
    base_ov: dict[str, Any] = dict(STUDY_OVERRIDES)
    if args.duration is not None:
        base_ov["sim.duration"] = float(args.duration)
    seed = args.seed
    t_start = time.time()
    main_rows: list[dict[str, Any]] = []
    episodes_out: list[dict[str, Any]] = []
    per_ep: dict[tuple[str, str], list[dict[str, Any]]] = {}
    total = len(presets) * len(controllers)
    i = 0
    for p in presets:
        n = large_eps if p == "large" else episodes
        for c in controllers:
            i += 1
            t0 = time.time()
            res = evaluate(make_spec(c), p, n, seed, overrides=base_ov)
            wall = time.time() - t0
            row = {"preset": p, "controller": c, "seed": seed, "overrides": base_ov,
                   "controller_spec": list(variants.get(c, (c, {}))),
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
    paired_rows = []
    if "ppc" in controllers:
        for p in presets:
            for c in controllers:
                if (c in BEYOND_PAPER or c in variants) and (p, c) in per_ep:
                    paired_rows.append({"preset": p, "option": c,
                                        **paired(per_ep[(p, "ppc")], per_ep[(p, c)])})
    sens_rows: list[dict[str, Any]] = []
    for p in sens_presets:
        for label, ph, ctl, env in sens_settings:
            ov = {**base_ov, "sim.physics_dt": ph, "sim.controller_dt": ctl, "sim.env_dt": env}
            for c in sens_ctrls:
                t0 = time.time()
                res = evaluate(spec(c), p, sens_eps, seed, overrides=ov)
                wall = time.time() - t0
                row = {"preset": p, "controller": c, "setting": label, "physics_dt": ph,
                       "controller_dt": ctl, "env_dt": env, "seed": seed, "overrides": ov,
                       "wall_time_s": wall, **cell_summary(res)}
                sens_rows.append(row)
                _log(f"[rates] {p:14s} {c:16s} {label:42s} {wall:6.1f} s | funnel "
                     f"{row['funnel_violation_rate']}, diverged {row['diverged_episodes']}, "
                     f"TV {_f(row['torque_variation'], 1)} | total {time.time() - t_start:.0f} s")
    analyses: dict[str, Any] = {}
    records: dict[str, Any] = {}
    if not args.no_analyses:
        if "large" in presets and "ppc" in controllers:
            t0 = time.time()
            n_depth = min(large_eps, 100)
            ov = {} if args.duration is None else {"sim.duration": float(args.duration)}
            analyses["depth"] = depth_analysis("ppc", n_depth, seed, ov)
            analyses["depth_variants"] = [
                depth_analysis("ppc", min(n_depth, 20), seed, {**ov, **extra})
                for extra in ({"faults.kind": "none", "disturbance.kind": "none",
                               "model.uncertainty": 0.0},
                              {"initial.distance_offset": 0.0, "initial.bearing_offset": 0.0,
                               "initial.heading_offset": 0.0},
                              {"sim.physics_dt": 0.0025, "sim.controller_dt": 0.005})]
            analyses["depth_variants"].append(depth_analysis("ppc-safe", min(n_depth, 20), seed, ov))
            _log(f"[analysis] depth on large {time.time() - t0:.1f} s")
        if "obstacles-simultaneous" in presets:
            analyses["gap"] = obstacle_gap_analysis("obstacles-simultaneous", episodes, seed)
            names = [c for c in ("ppc", "ppc-safe") if c in controllers]
            for c in names:
                res = evaluate(spec(c), "obstacles-simultaneous", 1, seed, overrides=base_ov,
                               record=True)
                records[c] = res["record"]
            analyses["trace"] = {
                c: {"seed": seed,
                    "min_follower01_distance": float(np.min(np.linalg.norm(
                        records[c]["poses"][:, 1, :2] - records[c]["poses"][:, 2, :2], axis=-1))),
                    "time_of_min": float(records[c]["time"][int(np.argmin(np.linalg.norm(
                        records[c]["poses"][:, 1, :2] - records[c]["poses"][:, 2, :2], axis=-1)))]),
                    "min_clearance": float(np.min(records[c]["obstacle_clearance"]))}
                for c in names}
    figures: list[str] = []
    if not args.no_figures:
        fig_dir = Path(args.figures)
        figures.append(str(figure_events(main_rows, presets, controllers,
                                         fig_dir / "study_events.png")))
        if analyses.get("depth"):
            figures.append(str(figure_depth(analyses["depth"], fig_dir / "study_large_depth.png")))
        if records:
            figures.append(str(figure_trace(records, fig_dir / "study_simultaneous_trace.png")))
        if sens_rows:
            figures.append(str(figure_sensitivity(sens_rows, fig_dir / "study_rates.png")))
    from formation_env import __version__

    doc = {
        "command": command,
        "version": __version__,
        "git_commit": git_commit(),
        "wall_time_s": time.time() - t_start,
        "settings": {"episodes": episodes, "large_episodes": large_eps,
                     "sensitivity_episodes": sens_eps, "seed": seed, "presets": presets,
                     "controllers": controllers, "variants": variants,
                     "sensitivity_presets": sens_presets,
                     "sensitivity_controllers": sens_ctrls,
                     "rate_settings": [list(s) for s in sens_settings],
                     "overrides": base_ov, "rho_inf": RHO_INF, "quick": bool(args.quick)},
        "main": main_rows,
        "paired": paired_rows,
        "sensitivity": sens_rows,
        "analyses": analyses,
        "figures": figures,
        "configs": {p: to_dict(get_preset(p, **base_ov)) for p in presets},
    }
    doc["_episodes"] = episodes_out
    return doc


def main(argv: Sequence[str] | None = None) -> int:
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
    (out / "tables.md").write_text(tables_markdown(jsonable(doc)))
    _log(f"wrote {out / 'study.json'}, {out / 'study_episodes.json'}, {out / 'tables.md'}"
         + (f" and {len(doc['figures'])} figures" if doc["figures"] else "")
         + f" in {doc['wall_time_s']:.0f} s")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
