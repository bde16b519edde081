"""The figures of the reference-controller study (``formation study``, training/studies/study.py).

Each takes rows of the study's results document and writes one PNG (110 dpi):

- :func:`figure_events`: share of episodes with a robot-robot collision, an obstacle
  collision and a disconnection, per preset and controller;
- :func:`figure_depth`: max |z| of the PPC against the depth of a follower in the tree;
- :func:`figure_trace`: paths and the follower-0/follower-1 distance of one recorded
  episode per controller;
- :func:`figure_sensitivity`: torque variation and funnel violations against the physics
  step and the controller period.

Built on the Agg canvas of :mod:`training.evaluation.figures` (no pyplot state).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.evaluation.figures import agg_figure, save_figure

DPI = 110


def _grid(nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (7.0, 4.0)):
    """A figure of ``size`` inches (matplotlib's default dpi) with an nrows x ncols grid of
    axes (always 2-D)."""
    fig = agg_figure(size[0], size[1], dpi=None)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def _save(fig: Any, path: Path) -> Path:
    return save_figure(fig, path, ("png",), DPI)[0]


def figure_events(
    main: Sequence[Mapping[str, Any]],
    presets: Sequence[str],
    controllers: Sequence[str],
    path: Path,
) -> Path:
    """Share of episodes with a robot-robot collision, an obstacle collision, a
    disconnection, per preset and controller (grouped bars)."""
    import matplotlib

    with matplotlib.rc_context({"font.size": 8}):
        fig, axes = _grid(3, 1, (10.0, 8.0))
        cell = {(r["preset"], r["controller"]): r for r in main}
        width = 0.8 / max(len(controllers), 1)
        x = np.arange(len(presets))
        for ax, (key, title) in zip(
            axes[:, 0],
            (
                ("robot_collision_episodes", "episodes with a robot-robot collision"),
                ("obstacle_collision_episodes", "episodes with an obstacle collision"),
                ("disconnected_episodes", "episodes with an edge out of range"),
            ),
            strict=True,
        ):
            for i, c in enumerate(controllers):
                vals = [
                    100.0 * cell[(p, c)][key] / cell[(p, c)]["episodes"]
                    if (p, c) in cell
                    else np.nan
                    for p in presets
                ]
                ax.bar(x + (i - (len(controllers) - 1) / 2) * width, vals, width, label=c)
            ax.set_ylabel("% of episodes")
            ax.set_title(title)
            ax.set_xticks(x)
            ax.set_xticklabels(presets, rotation=20, ha="right")
            ax.set_ylim(0, 105)
        axes[0, 0].legend(ncol=4, loc="upper left")
        fig.tight_layout()
        return _save(fig, path)


def figure_depth(analysis: Mapping[str, Any], preset: str, path: Path) -> Path:
    """Median and 10-90 % band over episodes of the max |z| per tree depth, on ``preset``."""
    rows = analysis["by_depth"]
    dep = [r["depth"] for r in rows]
    med = [r["max_abs_z_median"] for r in rows]
    lo = [r["max_abs_z_p10"] for r in rows]
    hi = [r["max_abs_z_p90"] for r in rows]
    fig, axes = _grid(1, 1, (6.0, 3.6))
    ax = axes[0, 0]
    ax.fill_between(dep, lo, hi, alpha=0.3, label="10-90 % of episodes")
    ax.plot(dep, med, "o-", label="median")
    ax.axhline(1.0, color="red", ls="--", lw=1, label="|z| = 1 (funnel boundary)")
    ax.set_yscale("log")
    ax.set_xlabel("depth of the follower in the tree (1 = child of the root leader)")
    ax.set_ylabel("max over the episode and z1..z5 of |z|")
    ax.set_title(
        f"{analysis['controller']} on {preset} "
        f"({analysis['episodes']} episodes, seeds {analysis['seed']}..)"
    )
    ax.legend()
    fig.tight_layout()
    return _save(fig, path)


def figure_trace(records: Mapping[str, Mapping[str, Any]], path: Path) -> Path:
    """Paths and the follower-0/follower-1 distance of one recorded episode per controller."""
    from matplotlib.patches import Circle

    names = list(records)
    fig, axes = _grid(2, len(names), (5.0 * len(names), 7.5))
    for j, name in enumerate(names):
        rec = records[name]
        poses = np.asarray(rec["poses"])
        t = np.asarray(rec["time"])
        rm = float(rec["collision_radius"])
        ax = axes[0, j]
        for k in range(poses.shape[1]):
            label = "leader" if k == 0 else f"follower {k - 1}"
            ax.plot(
                poses[:, k, 0], poses[:, k, 1], lw=1, label=label, color="black" if k == 0 else None
            )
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
    return _save(fig, path)


def figure_sensitivity(
    sens: Sequence[Mapping[str, Any]], settings: Sequence[str], path: Path
) -> Path:
    """Torque total variation (log scale) and episodes with a funnel violation per rate
    setting (``settings``: their labels, in the order to show), preset and controller."""
    presets = sorted(
        {r["preset"] for r in sens}, key=lambda p: [r["preset"] for r in sens].index(p)
    )
    labels = [s for s in settings if any(r["setting"] == s for r in sens)]
    ctrls = sorted(
        {r["controller"] for r in sens}, key=lambda c: [r["controller"] for r in sens].index(c)
    )
    fig, axes = _grid(2, len(presets), (5.5 * len(presets), 6.5))
    cell = {(r["preset"], r["controller"], r["setting"]): r for r in sens}
    x = np.arange(len(labels))
    width = 0.8 / max(len(ctrls), 1)
    for j, p in enumerate(presets):
        for i, c in enumerate(ctrls):
            tv = [(cell.get((p, c, s)) or {}).get("torque_variation") for s in labels]
            fv = [(cell.get((p, c, s)) or {}).get("funnel_violation_rate") for s in labels]
            axes[0, j].bar(
                x + (i - (len(ctrls) - 1) / 2) * width,
                [np.nan if v is None else v for v in tv],
                width,
                label=c,
            )
            axes[1, j].bar(
                x + (i - (len(ctrls) - 1) / 2) * width,
                [np.nan if v is None else 100 * v for v in fv],
                width,
                label=c,
            )
        axes[0, j].set_yscale("log")
        axes[0, j].set_title(f"{p}: torque total variation [N m/s] (mean)")
        axes[1, j].set_title(f"{p}: episodes with a funnel violation [%]")
        for ax in axes[:, j]:
            ax.set_xticks(x)
            ax.set_xticklabels(
                [s.replace("physics ", "ph ").replace("controller ", "ctl ") for s in labels],
                rotation=25,
                ha="right",
                fontsize=7,
            )
        axes[0, j].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


__all__ = ["figure_depth", "figure_events", "figure_sensitivity", "figure_trace"]
