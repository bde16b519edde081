"""The style the figures of :mod:`training.evaluation.figures` share (matplotlib rcParams applied
locally, the colour of each robot, Agg figures, saving in several formats) and helpers of
theirs that read a recorded episode (the followers shown, the title, fault intervals).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

_PALETTE = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "tab:red",
)
LEADER_COLOR = "black"
MAX_ROWS = 6
"""At most this many followers get their own row in the per-follower figures."""
# Titles are placed at y = 1.0 explicitly: where matplotlib puts them anyway when no tick
# labels are on top, without the pass that measures every axis's tick labels to decide.
RC: dict[str, Any] = {
    "font.size": 9,
    "axes.labelsize": 9,
    "axes.titlesize": 9,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.2,
}


def style():
    """Context manager applying the figure style (rcParams) locally."""
    import matplotlib

    return matplotlib.rc_context(RC)  # type: ignore[arg-type]


def follower_color(k: int) -> str:
    """Colour of follower k, the same in every figure."""
    return _PALETTE[k % len(_PALETTE)]


def agg_figure(width: float, height: float, dpi: float | None = 100):
    """A figure on an Agg canvas, ``width`` x ``height`` inches (``dpi`` None: matplotlib's
    default). Made at the dpi it is saved with, the text measured for its layout is
    measured once (matplotlib caches text extents per dpi)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def tight_layout(fig) -> None:
    """``fig.tight_layout()``, keeping the positions it finds but not its layout engine:
    with an engine set, ``savefig`` lays the figure out (a whole draw) once more."""
    fig.tight_layout()
    fig.set_layout_engine(None)


def set_margins(fig, left: float, right: float, top: float, bottom: float) -> None:
    """Fixed figure margins [in] (a single axes needs no layout pass)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, top=1.0 - top / h, bottom=bottom / h)


def save_figure(fig, path: Path, formats: Sequence[str], dpi: int) -> list[Path]:
    """``fig`` as ``path`` with each suffix of ``formats`` (folders made); the files."""
    out = []
    for fmt in formats:
        p = path.with_suffix("." + fmt)
        p.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=dpi)
        out.append(p)
    return out


def finish_rows(
    fig, axes, title: str, path: str | Path, formats: Sequence[str], dpi: int
) -> list[Path]:
    """The end of a figure with a row per follower: time labels under the last row, the
    title, the layout, the files."""
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    fig.suptitle(title)
    tight_layout(fig)
    return save_figure(fig, Path(path), formats, dpi)


def shown_followers(rec: Mapping[str, Any]) -> tuple[list[int], str]:
    f = int(np.asarray(rec["distance"]).shape[1])
    shown = list(range(min(f, MAX_ROWS)))
    note = "" if f <= MAX_ROWS else f" (followers 0-{MAX_ROWS - 1} of {f})"
    return shown, note


def episode_title(rec: Mapping[str, Any]) -> str:
    return f"{rec.get('policy', '')} on {rec.get('scenario', '')}, seed {rec.get('seed', '')}"


def leader_name(parent: int) -> str:
    return "leader" if parent == 0 else f"follower {parent - 1}"


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i, j) where mask (T,) is True."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def fault_mask(rec: Mapping[str, Any]) -> np.ndarray:
    """(T, F, 2) True where a wheel's actuator is faulty."""
    eff = np.asarray(rec["fault_effectiveness"])
    bias = np.asarray(rec["fault_bias"])
    return (eff < 1.0) | (bias != 0.0)


def shade_faults(ax, t: np.ndarray, mask: np.ndarray, color: str, label: str | None) -> None:
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    for i, j in true_runs(mask):
        ax.axvspan(t[i] - dt, t[j - 1], color=color, alpha=0.18, lw=0, label=label)
        label = None


def rear_axle(pose: np.ndarray, a: float) -> np.ndarray:
    return np.stack(
        [pose[..., 0] - a * np.cos(pose[..., 2]), pose[..., 1] - a * np.sin(pose[..., 2])], axis=-1
    )


__all__ = [
    "LEADER_COLOR",
    "MAX_ROWS",
    "RC",
    "agg_figure",
    "episode_title",
    "fault_mask",
    "finish_rows",
    "follower_color",
    "leader_name",
    "rear_axle",
    "save_figure",
    "set_margins",
    "shade_faults",
    "shown_followers",
    "style",
    "tight_layout",
    "true_runs",
]
