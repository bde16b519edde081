"""What the reference-controller study (:mod:`training.studies.study`) measures: the numbers of
one (preset, controller) cell (:func:`cell_summary`) and its per-episode rows, the paired
comparison of two controllers on the same seeds (:func:`paired`), and the analyses that
show why a claim fails: errors by chain depth (:func:`depth_analysis`) and the obstacle
geometry (:func:`obstacle_gap_analysis`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.presets import get_preset
from training.common.jsonio import finite_or_none
from training.evaluation.statistics import Z_CHANNELS

STUDY_OVERRIDES = {"termination.on_collision": False}
RHO_INF = {"distance": 0.1, "bearing": 0.1}
"""The PPC's steady-state funnel widths (``PPCConfig.distance_end`` [m], ``bearing_end``
[rad]) against which the steady-state errors are read."""
DEPTH_PRESET = "large"


def _diagnostics(controller: Any) -> dict[str, np.ndarray]:
    """The inner controller's diagnostics (the PPC and the safety filter provide them)."""
    return controller.diagnostics()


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
        "share_distance_rms_within_rho_inf": (
            float(np.mean(np.asarray(d) <= RHO_INF["distance"])) if d else None
        ),
        "share_bearing_rms_within_rho_inf": (
            float(np.mean(np.asarray(p) <= RHO_INF["bearing"])) if p else None
        ),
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
        out["max_abs_z_median"] = {
            c: float(v) for c, v in zip(Z_CHANNELS, np.median(arr, axis=0), strict=True)
        }
        out["max_abs_z_p95"] = {
            c: float(v) for c, v in zip(Z_CHANNELS, np.percentile(arr, 95, axis=0), strict=True)
        }
    else:
        out["max_abs_z_median"] = out["max_abs_z_p95"] = None
    return out


def episode_rows(result: Mapping[str, Any]) -> list[dict[str, Any]]:
    keep = (
        "seed",
        "connected",
        "robot_collision",
        "obstacle_collision",
        "funnel_violation",
        "distance_error_rms",
        "bearing_error_rms",
        "min_obstacle_clearance",
        "torque_rms",
        "torque_variation",
        "peak_torque",
        "max_abs_z",
        "diverged",
    )
    return [{k: r.get(k) for k in keep} for r in result["per_episode"]]


def paired(base: Sequence[Mapping[str, Any]], other: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-episode comparison on the same seeds: events removed / introduced by ``other``."""
    b = {r["seed"]: r for r in base}
    o = {r["seed"]: r for r in other}
    seeds = sorted(set(b) & set(o))
    out: dict[str, Any] = {"episodes": len(seeds)}
    for key, bad in (
        ("robot_collision", lambda r: bool(r["robot_collision"])),
        ("obstacle_collision", lambda r: bool(r["obstacle_collision"])),
        ("disconnected", lambda r: not r["connected"]),
        ("funnel_violation", lambda r: bool(r["funnel_violation"])),
    ):
        removed = sum(bad(b[s]) and not bad(o[s]) for s in seeds)
        introduced = sum(bad(o[s]) and not bad(b[s]) for s in seeds)
        out[key] = {
            "base": sum(bad(b[s]) for s in seeds),
            "option": sum(bad(o[s]) for s in seeds),
            "removed": removed,
            "introduced": introduced,
        }
    db = [b[s]["min_obstacle_clearance"] for s in seeds]
    do = [o[s]["min_obstacle_clearance"] for s in seeds]
    fin = [
        (x, y)
        for x, y in zip(db, do, strict=True)
        if x is not None and y is not None and math.isfinite(x) and math.isfinite(y)
    ]
    out["median_clearance_change"] = float(np.median([y - x for x, y in fin])) if fin else None
    return out


def chain_depths(parents: Sequence[int]) -> np.ndarray:
    """Depth in the tree of every follower (1 = child of the root leader)."""
    depth = np.zeros(len(parents), dtype=int)
    for k, p in enumerate(parents):  # parents precede children in every preset
        depth[k] = 1 if p == 0 else depth[p - 1] + 1
    return depth


def depth_analysis(
    controller: str, episodes: int, seed: int, overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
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
        rows.append(
            {
                "depth": dep,
                "followers": np.flatnonzero(sel).tolist(),
                "max_abs_z_median": float(np.median(m)),
                "max_abs_z_p10": float(np.percentile(m, 10)),
                "max_abs_z_p90": float(np.percentile(m, 90)),
                "violation_share": float(fv.mean()),
                "first_violation_time_median": float(np.median(first[:, sel][fv]))
                if fv.any()
                else None,
                "first_channel_counts": {
                    Z_CHANNELS[c]: int(np.sum(chans == c)) for c in range(5) if np.any(chans == c)
                },
            }
        )
    return {
        "controller": controller,
        "episodes": episodes,
        "seed": seed,
        "overrides": dict(overrides or {}),
        "by_depth": rows,
    }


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
    return {
        "preset": preset,
        "episodes": episodes,
        "seed": seed,
        "collision_radius": rm,
        "needed": 3 * rm,
        "gap_min": float(gap.min()),
        "gap_median": float(np.median(gap)),
        "gap_max": float(gap.max()),
        "share_gap_below_needed": float(np.mean(gap < 3 * rm)),
    }


__all__ = [
    "DEPTH_PRESET",
    "RHO_INF",
    "STUDY_OVERRIDES",
    "cell_summary",
    "chain_depths",
    "depth_analysis",
    "episode_rows",
    "obstacle_gap_analysis",
    "paired",
]
