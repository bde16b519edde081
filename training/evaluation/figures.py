"""Figures of one recorded episode (``evaluate(..., record=True)["record"]``), headless.

Every function takes the record dict (numpy arrays at the env-step rate, see
:func:`training.evaluation.evaluate.evaluate`) and writes files; none touches pyplot's global state
(figures are built on matplotlib's Agg canvas), so this runs on machines without a
display and in parallel workers.

- :func:`plot_trajectories`: paths of the leader and followers, obstacles (with the
  R_m-inflated boundary the centre of mass must stay outside), snapshots of the robots,
  tree edges (red dashed when the edge is out of range) and ranges D.
- :func:`plot_errors`: distance and bearing errors per follower inside the controller's
  prescribed-performance funnels (-rho^L, rho^U) and +-rho_2, when it reports them.
- :func:`plot_torques`: commanded vs applied wheel torque per follower and wheel, fault
  intervals shaded.
- :func:`plot_estimates`: the PPC's fault estimates rho_hat, zeta_hat against the true
  effectiveness and bias (truth shown for evaluation only; the controller never sees it).
- :func:`animate`: an animated GIF (Pillow); skipped with a message if Pillow is missing.
- :func:`write_figures`: all of the above into one folder, optionally with a worker
  process (:func:`start_worker`) drawing some of them meanwhile (the same files).

Colours: the root leader is black, follower k always has ``follower_color(k)``
(:mod:`training.common.figure_style`, with the style and the helpers the figures share).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.common.figure_style import (
    LEADER_COLOR,
    RC,
    agg_figure,
    episode_title,
    fault_mask,
    finish_rows,
    follower_color,
    leader_name,
    rear_axle,
    save_figure,
    set_margins,
    shade_faults,
    shown_followers,
    style,
)


# --------------------------------------------------------------------------- figures
def plot_trajectories(
    rec: Mapping[str, Any],
    path: str | Path,
    snapshots: int = 4,
    formats: Sequence[str] = ("png",),
    dpi: int = 150,
) -> list[Path]:
    """Paths, obstacles, robot snapshots with tree edges, and ranges (see module doc)."""
    from matplotlib.patches import Circle

    poses = np.asarray(rec["poses"])  # (T, N, 3)
    parents = np.asarray(rec["parents"], dtype=int)
    t = np.asarray(rec["time"])
    R, D, a = float(rec["collision_radius"]), float(rec["comm_range"]), float(rec["axle_offset"])
    obstacles = np.asarray(rec["obstacles"]).reshape(-1, 3)
    connected = np.asarray(rec["connected"], dtype=bool)
    n_f = poses.shape[1] - 1
    with style():
        span = np.ptp(poses[..., :2].reshape(-1, 2), axis=0) + 2 * D
        width = 7.0
        height = float(np.clip(width * span[1] / max(span[0], 1e-6), 3.0, 7.0)) + 0.6
        fig = agg_figure(width, height, dpi)
        ax = fig.add_subplot(1, 1, 1)
        for ob in obstacles:
            ax.add_patch(Circle((float(ob[0]), float(ob[1])), float(ob[2]), color="0.35", zorder=2))
            ax.add_patch(
                Circle(
                    (float(ob[0]), float(ob[1])),
                    float(ob[2]) + R,
                    fill=False,
                    ls=":",
                    color="0.35",
                    lw=1.0,
                    zorder=2,
                )
            )
        ax.plot(poses[:, 0, 0], poses[:, 0, 1], color=LEADER_COLOR, lw=1.4, label="leader")
        for k in range(n_f):
            ax.plot(
                poses[:, k + 1, 0],
                poses[:, k + 1, 1],
                color=follower_color(k),
                label=f"follower {k}",
            )
        idx = np.unique(np.linspace(0, len(t) - 1, max(snapshots, 2)).round().astype(int))
        for s_i, i in enumerate(idx):
            last = s_i == len(idx) - 1
            p = poses[i]
            for k, parent in enumerate(parents):
                xb, yb = rear_axle(p[parent], a)
                ok = bool(connected[i, k])
                ax.plot(
                    [xb, p[k + 1, 0]],
                    [yb, p[k + 1, 1]],
                    color="0.45" if ok else "red",
                    ls="-" if ok else "--",
                    lw=0.8,
                    zorder=3,
                )
            for r in range(p.shape[0]):
                c = LEADER_COLOR if r == 0 else follower_color(r - 1)
                x, y, th = p[r]
                ax.add_patch(
                    Circle((x, y), R / 2, color=c, alpha=0.25 if not last else 0.45, zorder=4)
                )
                ax.annotate(
                    "",
                    xy=(x + 0.9 * math.cos(th), y + 0.9 * math.sin(th)),
                    xytext=(x, y),
                    arrowprops=dict(arrowstyle="-|>", color=c, lw=1.0),
                    zorder=5,
                )
                if last:
                    ax.add_patch(
                        Circle(
                            (x, y), D, fill=False, color=c, lw=0.6, alpha=0.35, ls="--", zorder=1
                        )
                    )
            ax.annotate(
                f"t = {t[i]:.1f} s",
                xy=(p[0, 0], p[0, 1]),
                xytext=(0, 10),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                color="0.2",
            )
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        handles, labels = ax.get_legend_handles_labels()
        handles += [
            Line2D([], [], color="0.45", lw=0.8),
            Line2D([], [], color="red", ls="--", lw=0.8),
            Line2D([], [], color="0.5", ls="--", lw=0.6),
        ]
        handles += [Line2D([], [], marker="o", ls="", color="0.5", alpha=0.5, markersize=9)]
        labels += [
            "tree edge (connected)",
            "tree edge (out of range)",
            f"range D = {D:g} m",
            f"robot (radius R_m/2 = {R / 2:g} m, arrow: heading)",
        ]
        if len(obstacles):
            handles += [Patch(color="0.35"), Line2D([], [], color="0.35", ls=":")]
            labels += ["obstacle", f"obstacle + R_m = {R:g} m"]
        ax.legend(handles, labels, loc="best", ncol=2 if n_f > 4 else 1, framealpha=0.85)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"Trajectories: {episode_title(rec)}", y=1.0)
        set_margins(fig, left=0.75, right=0.15, top=0.35, bottom=0.5)
        return save_figure(fig, Path(path), formats, dpi)


def plot_errors(
    rec: Mapping[str, Any], path: str | Path, formats: Sequence[str] = ("png",), dpi: int = 150
) -> list[Path]:
    """Distance and bearing errors per follower, inside the funnels when available.

    Distance error e1 = d - d_des against (-rho^L, rho^U). Bearing: the controller's e2 =
    psi - psi_f (against its filtered, obstacle-modified reference) against +-rho_2, and
    the error against the nominal psi_des (thin, grey) for comparison.
    """

    from formation_env.geometry import wrap_angle

    t = np.asarray(rec["time"])
    shown, note = shown_followers(rec)
    funnels = bool(rec.get("has_funnels")) and "diag_width" in rec
    e_d = np.asarray(rec["distance_error"])
    e_p = np.asarray(rec["bearing_error"])
    with style():
        fig = agg_figure(8.0, 1.9 * len(shown) + 0.8, dpi)
        axes = fig.subplots(len(shown), 2, sharex=True, squeeze=False)
        for row, k in enumerate(shown):
            c = follower_color(k)
            ax_d, ax_p = axes[row]
            if funnels:
                lo = np.asarray(rec["diag_distance_lower"])[:, k]
                up = np.asarray(rec["diag_distance_upper"])[:, k]
                ax_d.fill_between(t, -lo, up, color=c, alpha=0.12, lw=0, label="funnel (-ρᴸ, ρᵁ)")
                ax_d.plot(t, up, color=c, lw=0.7, ls="--")
                ax_d.plot(t, -lo, color=c, lw=0.7, ls="--")
                w2 = np.asarray(rec["diag_width"])[:, k, 1]
                ax_p.fill_between(t, -w2, w2, color=c, alpha=0.12, lw=0, label="funnel ±ρ₂")
                ax_p.plot(t, w2, color=c, lw=0.7, ls="--")
                ax_p.plot(t, -w2, color=c, lw=0.7, ls="--")
                e2 = wrap_angle(
                    np.asarray(rec["bearing"])[:, k]
                    - np.asarray(rec["diag_bearing_filtered"])[:, k]
                )
                ax_p.plot(t, e2, color=c, label="e₂ = ψ − ψ_f")
                ax_p.plot(t, e_p[:, k], color="0.4", lw=0.7, label="ψ − ψ_d (nominal)")
                # zoom to the error, keep the funnel visible where it matters
                lim_d = max(1.3 * np.abs(e_d[:, k]).max(initial=0.0), 0.3)
                ax_d.set_ylim(-min(lim_d, lo.max() * 1.05), min(lim_d, up.max() * 1.05))
                lim_p = max(1.3 * np.abs(e2).max(initial=0.0), 0.3)
                ax_p.set_ylim(-min(lim_p, w2.max() * 1.05), min(lim_p, w2.max() * 1.05))
            else:
                ax_p.plot(t, e_p[:, k], color=c, label="ψ − ψ_d")
            ax_d.plot(t, e_d[:, k], color=c, label="e₁ = d − d_d")
            ax_d.axhline(0.0, color="0.6", lw=0.5)
            ax_p.axhline(0.0, color="0.6", lw=0.5)
            leader = leader_name(int(np.asarray(rec["parents"])[k]))
            ax_d.set_ylabel(f"follower {k}\ndistance error [m]")
            ax_p.set_ylabel("bearing error [rad]")
            ax_d.set_title(f"follower {k} ← {leader}: distance", loc="left", y=1.0)
            ax_p.set_title(f"follower {k} ← {leader}: bearing", loc="left", y=1.0)
            if row == 0:
                ax_d.legend(loc="upper right")
                ax_p.legend(loc="upper right")
        title = (
            "Tracking errors"
            + (" in prescribed-performance funnels" if funnels else "")
            + f": {episode_title(rec)}{note}"
        )
        return finish_rows(fig, axes, title, path, formats, dpi)


def plot_torques(
    rec: Mapping[str, Any], path: str | Path, formats: Sequence[str] = ("png",), dpi: int = 150
) -> list[Path]:
    """Commanded (before faults, dashed) vs applied (after faults, solid) wheel torques,
    per follower (rows) and wheel (columns), fault intervals of that wheel shaded."""

    t = np.asarray(rec["time"])
    shown, note = shown_followers(rec)
    cmd = np.asarray(rec["commanded_torque"])
    app = np.asarray(rec["applied_torque"])
    faults = fault_mask(rec)
    with style():
        fig = agg_figure(8.0, 1.8 * len(shown) + 0.8, dpi)
        axes = fig.subplots(len(shown), 2, sharex=True, sharey="row", squeeze=False)
        for row, k in enumerate(shown):
            c = follower_color(k)
            for w, wheel in enumerate(("right", "left")):
                ax = axes[row, w]
                shade_faults(ax, t, faults[:, k, w], "tab:red", "fault active")
                ax.plot(t, cmd[:, k, w], color=c, ls="--", lw=0.9, alpha=0.8, label="commanded τ")
                ax.plot(t, app[:, k, w], color=c, lw=1.1, label="applied τᶠ = ρτ + ζ")
                ax.set_title(f"follower {k}, {wheel} wheel", loc="left", y=1.0)
                if w == 0:
                    ax.set_ylabel("torque [N m]")
                if row == 0:
                    ax.legend(loc="upper right")
        return finish_rows(
            fig,
            axes,
            f"Wheel torques (sampled at the env step): {episode_title(rec)}{note}",
            path,
            formats,
            dpi,
        )


def plot_estimates(
    rec: Mapping[str, Any], path: str | Path, formats: Sequence[str] = ("png",), dpi: int = 150
) -> list[Path]:
    """rho_hat and zeta_hat of (17)-(20) against the true effectiveness and bias; returns
    [] when the controller reports no estimates."""

    if "diag_effectiveness_estimate" not in rec or "diag_bias_estimate" not in rec:
        return []
    t = np.asarray(rec["time"])
    shown, note = shown_followers(rec)
    rho_hat = np.asarray(rec["diag_effectiveness_estimate"])
    zeta_hat = np.asarray(rec["diag_bias_estimate"])
    eff = np.asarray(rec["fault_effectiveness"])
    bias = np.asarray(rec["fault_bias"])
    styles = {0: "-", 1: "-."}
    with style():
        fig = agg_figure(8.0, 1.8 * len(shown) + 0.8, dpi)
        axes = fig.subplots(len(shown), 2, sharex=True, squeeze=False)
        for row, k in enumerate(shown):
            c = follower_color(k)
            ax_r, ax_z = axes[row]
            for w, wheel in enumerate(("right", "left")):
                ls = styles[w]
                ax_r.plot(t, rho_hat[:, k, w], color=c, ls=ls, label=f"ρ̂ {wheel}")
                ax_r.plot(
                    t,
                    eff[:, k, w],
                    color="0.3" if w == 0 else "0.6",
                    ls=":",
                    lw=1.0,
                    label=f"true ρ {wheel}",
                )
                ax_z.plot(t, zeta_hat[:, k, w], color=c, ls=ls, label=f"ζ̂ {wheel}")
                ax_z.plot(
                    t,
                    bias[:, k, w],
                    color="0.3" if w == 0 else "0.6",
                    ls=":",
                    lw=1.0,
                    label=f"true ζ {wheel}",
                )
            ax_r.set_ylabel(f"follower {k}\neffectiveness [-]")
            ax_z.set_ylabel("bias [N m]")
            ax_r.set_title(f"follower {k}: effectiveness", loc="left", y=1.0)
            ax_z.set_title(f"follower {k}: bias", loc="left", y=1.0)
            if row == 0:  # outside the axes: the estimates use the whole range
                ax_r.legend(loc="lower left", bbox_to_anchor=(0.0, 1.12), ncol=4, fontsize=7)
                ax_z.legend(loc="lower left", bbox_to_anchor=(0.0, 1.12), ncol=4, fontsize=7)
        return finish_rows(
            fig,
            axes,
            f"Adaptive fault estimates vs truth: {episode_title(rec)}{note}",
            path,
            formats,
            dpi,
        )


def _frame_indices(steps: int, max_frames: int) -> list[int]:
    """Every s-th env step, at most ``max_frames`` of them, and always the last."""
    stride = max(1, int(math.ceil(steps / max_frames)))
    idx = list(range(0, steps, stride))
    if idx[-1] != steps - 1:
        idx.append(steps - 1)
    return idx


def _gif_canvas(rec: Mapping[str, Any], size: tuple[int, int]) -> Any:
    """The rasteriser frame of the GIF with its static part: the view around every pose,
    the grid and the obstacles (with their R_m-inflated boundary)."""
    from formation_env.raster import Frame

    poses = np.asarray(rec["poses"])
    R = float(rec["collision_radius"])
    xy = poses[..., :2].reshape(-1, 2)
    lo, hi = xy.min(axis=0) - 2.0, xy.max(axis=0) + 2.0
    fr = Frame(
        size,
        dpi=100,
        aspect=float((hi[1] - lo[1]) / (hi[0] - lo[0])),
        font_pt=RC["axes.labelsize"],
        tick_pt=RC["xtick.labelsize"],
    )
    fr.set_view((lo[0], hi[0]), (lo[1], hi[1]))
    fr.grid(0.8, "#b0b0b0", RC["grid.alpha"])
    for ob in np.asarray(rec["obstacles"]).reshape(-1, 3):
        fr.disc(ob[:2], ob[2], "0.35")
        fr.circle(ob[:2], ob[2], 1.0, "0.35")
        fr.circle(ob[:2], ob[2] + R, 1.0, "0.35", ls=":")
    return fr


def _draw_step(
    fr: Any,
    rec: Mapping[str, Any],
    i: int,
    colors: Sequence[str],
    faulty: np.ndarray,
    hit: np.ndarray | None,
) -> None:
    """The robots of env step ``i`` onto ``fr``: tree edges (red dashed when out of
    range), discs, ranges, red rings on ``faulty`` (T, F) followers, heading ticks, the
    time (red when ``hit`` (T, N), any collision, is set)."""
    poses = np.asarray(rec["poses"])
    R, D, a = float(rec["collision_radius"]), float(rec["comm_range"]), float(rec["axle_offset"])
    n = poses.shape[1]
    p = poses[i]
    ok = np.asarray(rec["connected"], dtype=bool)[i]
    base = rear_axle(p[np.asarray(rec["parents"], dtype=int)], a)
    fr.segments(base[ok], p[1:][ok, :2], 0.9, "0.45")
    for k in np.flatnonzero(~ok):
        fr.polyline(np.stack([base[k], p[k + 1, :2]]), 0.9, "red", ls="--")
    for r in range(n):
        fr.disc(p[r, :2], R / 2, colors[r], alpha=0.5)
        fr.circle(p[r, :2], R / 2, 1.0, colors[r], alpha=0.5)
    for r in range(n):
        fr.circle(p[r, :2], D, 0.4, colors[r], alpha=0.25)
    for k in np.flatnonzero(faulty[i]):
        fr.circle(p[k + 1, :2], R / 2 + 0.25, 1.8, "red")
    heads = p[:, :2] + 0.8 * np.stack([np.cos(p[:, 2]), np.sin(p[:, 2])], axis=-1)
    fr.segments(p[:, :2], heads, 1.3, "k")
    collided = hit is not None and bool(hit[i].any())
    fr.text(
        f"t = {np.asarray(rec['time'])[i]:5.2f} s",
        0.02 * fr.width,
        0.03 * fr.height,
        size_pt=8,
        color="red" if collided else "k",
        va="top",
        box=("white", 0.8),
        tail=f"  faulty followers (red ring): {int(faulty[i].sum())}"
        + ("   COLLISION" if collided else ""),
    )


def _gif_palette(image_module: Any, frame: Any) -> Any:
    """A 64-colour palette of ``frame`` with pure red kept: the first frame rarely has the
    red of fault rings, out-of-range edges and collisions, which a palette of it alone
    would map to dark brown."""
    swatch = image_module.new("RGB", (frame.width, 8), (255, 0, 0))
    both = image_module.new("RGB", (frame.width, frame.height + 8))
    both.paste(frame.convert("RGB"), (0, 0))
    both.paste(swatch, (0, frame.height))
    return both.quantize(colors=64, method=image_module.Quantize.MEDIANCUT)


def animate(
    rec: Mapping[str, Any],
    path: str | Path,
    max_frames: int = 150,
    frame_duration_ms: int = 100,
    size: tuple[int, int] = (640, 480),
) -> Path | None:
    """An animated GIF of the episode; returns None (and prints why) without Pillow.

    At most ``max_frames`` frames (every s-th env step), each shown
    ``frame_duration_ms``; robots as discs of radius R_m / 2 with heading ticks, trails,
    tree edges (red dashed when out of range), obstacles, faulty followers ringed red.
    Frames are drawn by the numpy rasteriser of ``formation_env.raster`` (the axes and
    obstacles once, the robots on a copy of them per frame) and share one 64-colour
    palette.
    """
    try:
        from PIL import Image
    except ImportError:
        print(
            "animate: Pillow is not installed, skipping the GIF (pip install 'formation-env[gif]')"
        )
        return None
    from formation_env.raster import GrowingPaths

    poses = np.asarray(rec["poses"])
    fr = _gif_canvas(rec, size)
    colors = [LEADER_COLOR] + [follower_color(k) for k in range(poses.shape[1] - 1)]
    # the static part (grid, obstacles), then the trails growing over it
    trails = GrowingPaths(fr, np.swapaxes(poses[..., :2], 0, 1), 0.9, colors, alpha=0.7)
    faulty = np.asarray(fault_mask(rec).any(axis=-1))
    hit: np.ndarray | None = None
    if "collision" in rec and "obstacle_collision" in rec:
        hit = np.asarray(rec["collision"], dtype=bool) | np.asarray(
            rec["obstacle_collision"], dtype=bool
        )
    title = episode_title(rec)
    images = []
    palette = None
    for i in _frame_indices(len(np.asarray(rec["time"])), max_frames):
        trails.reveal(i)
        _draw_step(fr, rec, i, colors, faulty, hit)
        frame = Image.fromarray(fr.image(title, "x [m]", "y [m]", title_pt=RC["axes.titlesize"]))
        if palette is None:  # one palette for the whole GIF: the first frame's colours
            palette = _gif_palette(Image, frame)  # plus the warning red drawn later
        images.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
    path = Path(path).with_suffix(".gif")
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=frame_duration_ms,
        loop=0,
        optimize=False,
    )
    return path


_DRAW: dict[str, Callable[..., list[Path]]] = {
    "trajectories": plot_trajectories,
    "errors": plot_errors,
    "torques": plot_torques,
    "estimates": plot_estimates,
}
WORKER_FIGURES = ("animation", "estimates")
"""The figures a worker process draws beside the calling one (:func:`start_worker`): the
GIF and one static figure, about as long as the other three with the calling process's
first matplotlib import and font loading."""


def _draw(name: str, rec: Mapping[str, Any], out: Path, formats: Sequence[str]) -> list[Path]:
    """One figure of :func:`write_figures` (``animation``: the GIF); its written files."""
    if name == "animation":
        g = animate(rec, out / "episode.gif")
        return [] if g is None else [g]
    return _DRAW[name](rec, out / name, formats=formats) or []


def _ready() -> bool:
    """Run in a fresh worker ahead of its figures: matplotlib imported, fonts loaded."""
    import io

    fig = agg_figure(1.0, 1.0)
    fig.text(0.5, 0.5, "0.1 s")
    fig.savefig(io.BytesIO(), format="png")
    return True


def start_worker() -> Any:
    """A process that draws :data:`WORKER_FIGURES` for :func:`write_figures` (a spawned
    interpreter, its imports started at once so that it is ready by the time the figures
    are; ``shutdown()`` it after use), or None on one CPU or where it cannot start. As
    with any spawned process, a script that calls this needs the
    ``if __name__ == "__main__":`` guard (the worker imports the main module)."""
    import concurrent.futures
    import multiprocessing
    import os

    if (os.cpu_count() or 1) < 2:
        return None
    try:
        worker = concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn")
        )
        worker.submit(_ready)
    except (OSError, RuntimeError):  # e.g. no process creation allowed here
        return None
    return worker


def write_figures(
    rec: Mapping[str, Any],
    out_dir: str | Path,
    gif: bool = True,
    formats: Sequence[str] = ("png",),
    worker: Any = None,
) -> dict[str, list[Path]]:
    """Every figure of one recorded episode into ``out_dir``; name -> written files.
    ``worker`` (:func:`start_worker`): draw :data:`WORKER_FIGURES` in it meanwhile (the
    same code: the same files)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = [*_DRAW, *(["animation"] if gif else [])]
    remote = {}
    if worker is not None:
        remote = {
            name: worker.submit(_draw, name, rec, out, tuple(formats))
            for name in names
            if name in WORKER_FIGURES
        }
    drawn = {name: _draw(name, rec, out, formats) for name in names if name not in remote}
    drawn.update({name: job.result() for name, job in remote.items()})
    return {name: drawn[name] for name in names if drawn[name]}


__all__ = [
    "WORKER_FIGURES",
    "agg_figure",
    "animate",
    "follower_color",
    "plot_errors",
    "plot_estimates",
    "plot_torques",
    "plot_trajectories",
    "save_figure",
    "start_worker",
    "write_figures",
]
