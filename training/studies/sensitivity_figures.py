"""Figures of a sensitivity run (:mod:`training.studies.sensitivity`): PNG files, matplotlib Agg.

- ``sensitivity_axes.png``: one panel per knob, the share of episodes in which objectives
  (1)-(3) hold against the knob's value, one line per scene, the default marked;
- ``sensitivity_map_<k>.png``: each 2-D map as a heatmap of that share, annotated with the
  episode counts, the default cell outlined; beside it the cell's margin (smallest obstacle
  clearance where there is an obstacle, else the largest |z|);
- ``sensitivity_tuning.png``: candidates x region cells, the share that holds;
- ``sensitivity_transient.png``: the commanded torques of the first episode, PPC against
  the remedy, over the first 10 s at the controller rate;
- ``sensitivity_depth.png``: share of connected episodes and of episodes that hold per
  chain depth and controller, and the ``depth_relax`` sweep.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def _share(res: Mapping[str, Any]) -> float:
    return res["episodes_ok"] / max(res["episodes"], 1)


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    return path


def figure_axes(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    names = list(dict.fromkeys(r["axis"] for r in rows))
    cols = 4
    nrow = (len(names) + cols - 1) // cols
    fig = _figure(3.4 * cols, 2.6 * nrow)
    for i, name in enumerate(names):
        ax = fig.add_subplot(nrow, cols, i + 1)
        sel = [r for r in rows if r["axis"] == name]
        scenes = list(
            dict.fromkeys("chain" if r["scene"].startswith("chain-") else r["scene"] for r in sel)
        )
        for scene in scenes:
            pts = [r for r in sel if (r["scene"] == scene or scene == "chain")]
            ax.plot(
                [r["value"] for r in pts],
                [100 * _share(r["result"]) for r in pts],
                "o-",
                ms=3,
                label=scene,
            )
        ax.axvline(sel[0]["default"], color="0.6", ls=":", lw=1)
        ax.set_ylim(-5, 105)
        unit = f" [{sel[0]['unit']}]" if sel[0]["unit"] else ""
        ax.set_xlabel(f"{name}{unit}", fontsize=8)
        ax.set_ylabel("episodes that hold [%]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="lower left")
    return _save(fig, path)


def _heat(
    ax: Any,
    values: np.ndarray,
    text: Sequence[Sequence[str]],
    xs: Sequence[Any],
    ys: Sequence[Any],
    cmap: str,
    vmin: float,
    vmax: float,
    default: tuple[int, int] | None,
) -> Any:
    from matplotlib.patches import Rectangle

    im = ax.imshow(values, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    for i, row in enumerate(text):
        for j, t in enumerate(row):
            ax.text(j, i, t, ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs], fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys], fontsize=7)
    if default is not None:
        ax.add_patch(
            Rectangle((default[1] - 0.5, default[0] - 0.5), 1, 1, fill=False, lw=2, ec="k")
        )
    return im


def _index(values: Sequence[Any], v: Any) -> int | None:
    return next((i for i, x in enumerate(values) if x == v), None)


def figure_map(m: Mapping[str, Any], path: Path) -> Path:
    cells = m["cells"]
    share = np.array([[100 * _share(c) for c in row] for row in cells])
    counts = [[str(c["episodes_ok"]) for c in row] for row in cells]
    obstacle = any(c["min_clearance"] is not None for row in cells for c in row)
    if obstacle:
        margin = np.array([[c["min_clearance"] for c in row] for row in cells], dtype=float)
        mlabel, mcmap, lim = "min obstacle clearance [m]", "RdBu", (-1.0, 1.0)
    else:
        margin = np.array(
            [
                [max(c["max_abs_z"].values()) if c["max_abs_z"] else np.nan for c in row]
                for row in cells
            ],
            dtype=float,
        )
        mlabel, mcmap, lim = "largest |z| (>= 1: funnel left)", "magma_r", (0.0, 1.5)
    mtext = [[f"{v:.2f}" for v in row] for row in margin]
    iy, ix = _index(m["y_values"], m["y_default"]), _index(m["x_values"], m["x_default"])
    default = (iy, ix) if iy is not None and ix is not None else None
    fig = _figure(10.5, 0.45 * len(cells) + 2.2)
    xu = f" [{m['x_unit']}]" if m["x_unit"] else ""
    yu = f" [{m['y_unit']}]" if m["y_unit"] else ""
    for k, (vals, text, cmap, lo, hi, label) in enumerate(
        (
            (share, counts, "RdYlGn", 0.0, 100.0, "episodes that hold [%] (counts)"),
            (margin, mtext, mcmap, lim[0], lim[1], mlabel),
        )
    ):
        ax = fig.add_subplot(1, 2, k + 1)
        im = _heat(ax, vals, text, m["x_values"], m["y_values"], cmap, lo, hi, default)
        fig.colorbar(im, ax=ax, shrink=0.85).ax.tick_params(labelsize=7)
        ax.set_xlabel(f"{m['x']}{xu}", fontsize=8)
        ax.set_ylabel(f"{m['y']}{yu}", fontsize=8)
        ax.set_title(label, fontsize=8)
    fig.suptitle(
        f"{m['map']} (scene {m['scene']}, {cells[0][0]['episodes']} episodes per "
        "cell; box: default)",
        fontsize=9,
    )
    return _save(fig, path)


def figure_tuning(t: Mapping[str, Any], path: Path) -> Path:
    cands = t["candidates"]
    share = np.array(
        [[100 * _share(c["cells"][i]["result"]) for c in cands] for i in range(len(t["region"]))]
    )
    text = [
        [str(c["cells"][i]["result"]["episodes_ok"]) for c in cands]
        for i in range(len(t["region"]))
    ]
    fig = _figure(1.0 * len(cands) + 4.0, 0.3 * len(t["region"]) + 2.0)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(share, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
    for i, row in enumerate(text):
        for j, s in enumerate(row):
            ax.text(j, i, s, ha="center", va="center", fontsize=7)
    ax.set_xticks(
        range(len(cands)),
        [f"{c['name']}\n({c['cells_held']} held)" for c in cands],
        fontsize=6,
        rotation=30,
        ha="right",
    )
    ax.set_yticks(range(len(t["region"])), t["region"], fontsize=7)
    fig.colorbar(im, ax=ax, shrink=0.8, label="episodes that hold [%]")
    ax.set_title("candidate tunings over the region (counts: episodes that hold)", fontsize=9)
    return _save(fig, path)


def figure_transient(tr: Mapping[str, Any], traces: Mapping[str, np.ndarray], path: Path) -> Path:
    names = list(traces)
    dt = float(tr["period_of_trace"])
    fig = _figure(10.0, 2.2 * len(names))
    ax0 = None
    for k, name in enumerate(names):
        tau = np.asarray(traces[name])  # (T, F, 2)
        n = min(len(tau), int(round(10.0 / dt)))
        t = (np.arange(n) + 1) * dt
        ax = fig.add_subplot(len(names), 1, k + 1, sharex=ax0, sharey=ax0)
        ax0 = ax0 or ax
        for f in range(tau.shape[1]):
            for w, style in ((0, "-"), (1, "--")):
                ax.plot(t, tau[:n, f, w], style, lw=0.8, color=f"C{f}")
        ax.set_ylabel("torque [N m]", fontsize=8)
        ax.set_title(
            f"{name}: commanded torque of the first episode (seed 1000), every "
            f"follower, right (-) and left (--) wheel",
            fontsize=8,
        )
        ax.tick_params(labelsize=7)
    if ax0 is not None:
        fig.axes[-1].set_xlabel("time [s]", fontsize=8)
    return _save(fig, path)


def figure_depth(dp: Mapping[str, Any], path: Path) -> Path:
    names = list(dict.fromkeys(r["name"] for r in dp["rows"]))
    fig = _figure(12.0, 3.4)
    for k, (key, label) in enumerate(
        (
            ("connected", "episodes with every edge connected [%]"),
            ("episodes_ok", "episodes that hold [%]"),
        )
    ):
        ax = fig.add_subplot(1, 3, k + 1)
        for name in names:
            pts = sorted((r["depth"], r["result"]) for r in dp["rows"] if r["name"] == name)
            ax.plot(
                [d for d, _ in pts],
                [100 * r[key] / r["episodes"] for _, r in pts],
                "o-",
                ms=3,
                label=name,
            )
        ax.set_xlabel("chain of n followers (tree depth n)", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.set_ylim(-5, 105)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6)
    ax = fig.add_subplot(1, 3, 3)
    share = np.array([[100 * _share(c) for c in row] for row in dp["relax"]])
    text = [[str(c["episodes_ok"]) for c in row] for row in dp["relax"]]
    im = _heat(ax, share, text, dp["depths"], dp["relax_values"], "RdYlGn", 0, 100, None)
    fig.colorbar(im, ax=ax, shrink=0.85).ax.tick_params(labelsize=7)
    ax.set_xlabel("chain of n followers", fontsize=8)
    ax.set_ylabel("depth_relax of ppc-deep", fontsize=8)
    ax.set_title("episodes that hold [%] (counts)", fontsize=8)
    return _save(fig, path)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def write_figures(
    doc: Mapping[str, Any], traces: Mapping[str, np.ndarray], out: Path
) -> list[Path]:
    """Every figure the document has data for; the written paths."""
    paths = []
    if doc.get("axes"):
        paths.append(figure_axes(doc["axes"], out / "sensitivity_axes.png"))
    for m in doc.get("maps", []):
        paths.append(figure_map(m, out / f"sensitivity_map_{_slug(m['map'])}.png"))
    if doc.get("tuning"):
        paths.append(figure_tuning(doc["tuning"], out / "sensitivity_tuning.png"))
    if doc.get("transient") and traces:
        paths.append(figure_transient(doc["transient"], traces, out / "sensitivity_transient.png"))
    if doc.get("depth"):
        paths.append(figure_depth(doc["depth"], out / "sensitivity_depth.png"))
    return paths


__all__ = ["write_figures"]
