"""Learning curves of training runs, headless (matplotlib Agg).

Reads what ``formation train`` leaves in a run directory and plots every logged scalar
that describes learning against **environment steps** (formation steps; SB3 counts
follower steps, ``timesteps = env_steps * followers`` with parameter sharing):

- TensorBoard event files under ``RUN/tb/**/events.out.tfevents.*`` (one file per
  training session; a resumed run has several). Scalars of all files are merged by step;
  where two sessions logged the same step (a session interrupted after its last
  checkpoint and resumed from it) the later session wins, because the earlier one's
  steps past that checkpoint were discarded by the resume.
- Or SB3 ``Monitor``/``VecMonitor`` CSV files (``*monitor.csv``: a ``#{json}`` header,
  then ``r,l,t`` per finished episode), when a run has no event files or ``--monitor``
  is given: episode return and length against cumulative steps (the sum of ``l``).

The followers-per-environment factor is ``--followers`` when given, else the run's
``segments.jsonl`` (field ``followers``), else ``summary.json`` (``timesteps / env_steps``),
else 1.
Resume boundaries (from ``segments.jsonl``) are drawn as dotted vertical lines.

Seed bands (``--bands``): runs of one configuration trained with different seeds live in
directories ``<config>-s<seed>``. With ``--bands`` the runs are grouped by ``<config>`` (the
name without its trailing ``-s<digits>``) and each group is drawn as one line, the mean over
its seeds, with a shaded min-max band; the curves are interpolated on a common grid of
environment steps over the range every seed covers (so an unfinished seed cuts the band
short). A group of one run is drawn as a plain line.

Usage::

    python -m training.learning.curves runs/residual_ppo --out curve.png
    python -m training.learning.curves runs/residual_ppo runs/pure_ppo \\
        --out docs/figures/learning_overlay.png \\
        --tags formation/abs_distance_error,formation/abs_bearing_error
    python -m training.learning.curves runs/suite/ref_faults_heavy-s* \\
        runs/suite/res_faults_heavy-s* --bands --out docs/figures/learning_faults_heavy.png
    python -m training.learning.curves RUN --list          # which scalars the logs hold

Nothing here touches pyplot's global state (figures are built on an Agg canvas).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_TAGS = (
    "rollout/ep_rew_mean",
    "formation/abs_distance_error",
    "formation/abs_bearing_error",
    "formation/cost_per_step",
    "rollout/ep_len_mean",
    "formation/episodes_ended",
    "train/std",
    "train/explained_variance",
    "train/approx_kl",
    "time/rollout_env_steps_per_s",
)
"""Panels drawn by default (those a run does not hold are skipped)."""

LABELS = {
    "rollout/ep_rew_mean": "episode return (training reward, mean of last 100 eps)",
    "rollout/ep_len_mean": "episode length [env steps]",
    "formation/abs_distance_error": "mean |distance error| per step [m]",
    "formation/abs_bearing_error": "mean |bearing error| per step [rad]",
    "formation/cost_per_step": "constraint cost per follower step",
    "formation/episodes_ended": "formation episodes ended per rollout",
    "train/std": "policy std (action units)",
    "train/explained_variance": "value explained variance",
    "train/approx_kl": "approx. KL per update",
    "time/rollout_env_steps_per_s": "rollout env-steps/s",
    "monitor/episode_return": "episode return (monitor)",
    "monitor/episode_length": "episode length (monitor)",
}


# ----------------------------------------------------------------------------- reading
def event_files(run: str | Path) -> list[Path]:
    """TensorBoard event files of a run (or the file itself), oldest first."""
    p = Path(run)
    if p.is_file():
        return [p]
    files = list(p.glob("**/events.out.tfevents.*"))

    # file names carry the creation time (seconds) after 'tfevents.'
    def key(f: Path) -> tuple[float, str]:
        try:
            return float(f.name.split("tfevents.")[1].split(".")[0]), str(f)
        except (IndexError, ValueError):
            return f.stat().st_mtime, str(f)

    return sorted(files, key=key)


def read_tensorboard(run: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{tag: (steps, values)}`` over all event files of a run, merged by step (the later
    file wins on a duplicate step), steps in SB3 timesteps (follower steps)."""
    files = event_files(run)
    if not files:  # nothing to read (monitor CSVs may still be there): no tensorboard needed
        return {}
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    merged: dict[str, dict[int, float]] = {}
    for f in files:
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            d = merged.setdefault(tag, {})
            for ev in acc.Scalars(tag):
                d[int(ev.step)] = float(ev.value)
    out = {}
    for tag, d in merged.items():
        steps = np.array(sorted(d), dtype=np.int64)
        out[tag] = (steps, np.array([d[s] for s in steps], dtype=float))
    return out


def monitor_files(run: str | Path) -> list[Path]:
    p = Path(run)
    return [p] if p.is_file() else sorted(p.glob("**/*monitor.csv"))


def read_monitor(run: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Episode return and length from SB3 monitor CSVs against cumulative SB3 steps."""
    rows: list[tuple[float, float, float]] = []
    for f in monitor_files(run):
        with open(f) as fh:
            first = fh.readline()
            if not first.startswith("#"):
                fh.seek(0)
            for r in csv.DictReader(fh):
                rows.append((float(r["t"]), float(r["r"]), float(r["l"])))
    if not rows:
        return {}
    rows.sort()
    _, ret, length = (np.array(c) for c in zip(*rows, strict=True))
    steps = np.cumsum(length).astype(np.int64)
    return {"monitor/episode_return": (steps, ret), "monitor/episode_length": (steps, length)}


def run_meta(run: str | Path, followers: int | None = None) -> dict[str, Any]:
    """Followers per env, segment boundaries [timesteps] and the run's name."""
    p = Path(run)
    p = p if p.is_dir() else p.parent
    for cand in (p, *p.parents):  # an event file deep under RUN/tb/PPO_0/ -> RUN
        if any((cand / n).exists() for n in ("segments.jsonl", "summary.json", "config.yaml")):
            p = cand
            break
    segs = []
    if (p / "segments.jsonl").exists():
        text = (p / "segments.jsonl").read_text()
        segs = [json.loads(line) for line in text.splitlines() if line]
    f = followers
    if f is None and segs and "followers" in segs[-1]:
        f = int(segs[-1]["followers"])
    if f is None and (p / "summary.json").exists():
        s = json.loads((p / "summary.json").read_text())
        if s.get("env_steps"):
            f = int(round(s["timesteps"] / s["env_steps"]))
    return {
        "name": p.name,
        "followers": f or 1,
        "segments": segs,
        "boundaries": [int(s["timesteps_start"]) for s in segs if s.get("resumed")],
    }


def load_run(
    run: str | Path, monitor: bool = False, followers: int | None = None
) -> dict[str, Any]:
    scalars = {} if monitor else read_tensorboard(run)
    if not scalars:
        scalars = read_monitor(run)
    if not scalars:
        raise FileNotFoundError(f"{run}: no TensorBoard event files or monitor CSVs")
    return {**run_meta(run, followers), "scalars": scalars, "path": str(run)}


# ------------------------------------------------------------------------------ seeds
_SEED_SUFFIX = re.compile(r"^(?P<config>.+)-s\d+$")


def config_name(name: str) -> str | None:
    """``name`` without a trailing ``-s<digits>`` (``"ref_faults_heavy-s2"`` ->
    ``"ref_faults_heavy"``), or None when ``name`` has no such suffix."""
    m = _SEED_SUFFIX.match(name)
    return m.group("config") if m else None


def group_by_config(runs: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """``{config name: [runs]}`` in order of first appearance; the config name is the run's
    ``"name"`` with a trailing ``-s<digits>`` removed, so ``X-s0``, ``X-s1`` form group ``X``.
    A run without that suffix is a group of its own, keyed by its name (by
    ``"name (path)"`` should that name already be taken, so it never joins a seed group)."""
    seeded = {c for r in runs if (c := config_name(r["name"])) is not None}
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in runs:
        key = config_name(r["name"])
        if key is None:
            key = r["name"]
            if key in seeded or key in groups:
                key = f"{r['name']} ({r.get('path', len(groups))})"
        groups.setdefault(key, []).append(r)
    return groups


def env_curve(run: Mapping[str, Any], tag: str, smooth: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)`` of ``tag`` in ``run``: x in environment steps (SB3 steps / followers,
    float, shape (n,)), y the logged values (moving average over ``smooth`` points)."""
    steps, vals = run["scalars"][tag]
    return (
        np.asarray(steps, dtype=float) / run["followers"],
        _smooth(np.asarray(vals, dtype=float), smooth),
    )


def band(
    runs: Sequence[Mapping[str, Any]], tag: str, points: int = 200, smooth: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Spread of ``tag`` over the runs (the seeds of one configuration).

    Each run that logged ``tag`` is taken in environment steps (SB3 steps / its followers),
    smoothed over ``smooth`` logged points (see ``_smooth``) and linearly interpolated
    (``np.interp``) on ``points`` evenly spaced environment steps from the largest first
    step to the smallest last step of those runs, the range all of them cover. Runs
    without ``tag`` are left out.

    Returns ``(x, mean, low, high, n)``: ``x`` the grid [environment steps], and the mean,
    minimum and maximum across the runs at each grid point, all float arrays of shape
    ``(points,)``; ``n`` the number of runs that went in. A NaN in a run's values
    propagates to the statistics at the grid points it touches.

    Raises ValueError (naming ``tag``) when no run logged ``tag`` or the common range is
    empty (its last step not past its first), and when ``points < 2``.
    """
    if points < 2:
        raise ValueError(f"{tag!r}: points={points}, need at least 2 grid points")
    curves = [env_curve(r, tag, smooth) for r in runs if tag in r["scalars"]]
    curves = [(x, y) for x, y in curves if len(x)]
    if not curves:
        raise ValueError(f"no run has scalar {tag!r}")
    lo = max(float(x[0]) for x, _ in curves)
    hi = min(float(x[-1]) for x, _ in curves)
    if not hi > lo:
        raise ValueError(
            f"{tag!r}: the runs cover no common range of environment steps "
            f"(largest first step {lo:g}, smallest last step {hi:g})"
        )
    grid = np.linspace(lo, hi, int(points))
    ys = np.stack([np.interp(grid, x, y) for x, y in curves])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0), len(curves)


# ---------------------------------------------------------------------------- plotting
def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average (no lag); the window shrinks at both ends. A window that
    spans whole episodes removes the aliasing of per-rollout means: every sub-env resets
    at the same time, so consecutive rollouts cover different phases of an episode."""
    if window <= 1 or len(y) < 2:
        return y
    h = window // 2
    c = np.concatenate([[0.0], np.cumsum(y)])
    i = np.arange(len(y))
    lo, hi = np.maximum(i - h, 0), np.minimum(i + h + 1, len(y))
    return (c[hi] - c[lo]) / (hi - lo)


COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:red")
"""Line colours, cycled over runs (or over configurations with bands)."""


def _draw_run(ax: Any, r: Mapping[str, Any], tag: str, c: str, smooth: int) -> None:
    """One run's curve of ``tag`` (raw faintly when smoothed) and its resume boundaries."""
    steps, vals = r["scalars"][tag]
    x = steps / r["followers"] / 1e6
    if smooth > 1:
        ax.plot(x, vals, color=c, alpha=0.25, lw=0.8)
    ax.plot(
        x,
        _smooth(vals, smooth),
        color=c,
        lw=1.3,
        label=f"{r['name']} ({r['followers']} followers/env)",
    )
    _draw_boundaries(ax, r, c)


def _draw_boundaries(ax: Any, r: Mapping[str, Any], c: str) -> None:
    for b in r["boundaries"]:
        ax.axvline(b / r["followers"] / 1e6, color=c, ls=":", lw=1.0)


def _draw_group(
    ax: Any, config: str, group: Sequence[Mapping[str, Any]], tag: str, c: str, smooth: int
) -> None:
    """A configuration's seeds: mean line with a min-max band (one run: a plain line)."""
    have = [r for r in group if tag in r["scalars"]]
    if not have:
        return
    if len(have) == 1:
        _draw_run(ax, have[0], tag, c, smooth)
        return
    try:
        x, mean, low, high, n = band(have, tag, smooth=smooth)
    except ValueError as e:  # seeds that share no steps: draw them one by one
        warnings.warn(f"{config}: {e}; drawing its runs separately", stacklevel=3)
        for r in have:
            _draw_run(ax, r, tag, c, smooth)
        return
    ax.fill_between(x / 1e6, low, high, color=c, alpha=0.2, lw=0)
    ax.plot(x / 1e6, mean, color=c, lw=1.3, label=f"{config} (n={n} seeds)")
    for r in have:
        _draw_boundaries(ax, r, c)


def build_figure(
    runs: Sequence[Mapping[str, Any]],
    tags: Sequence[str] | None = None,
    smooth: int = 1,
    title: str | None = None,
    ncols: int = 2,
    bands: bool = False,
) -> Any:
    """The learning-curve figure (a matplotlib ``Figure`` on an Agg canvas): one panel per
    tag present in any run, x = environment steps [millions]. ``bands=False``: one line
    per run. ``bands=True``: one line per configuration (``group_by_config``), the mean
    over its seeds with a shaded min-max band (see ``band``). ``smooth``: centred moving
    average over that many logged points, applied to each run before banding (with bands
    the raw curves are not drawn)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    wanted = (
        list(tags)
        if tags
        else list(DEFAULT_TAGS) + ["monitor/episode_return", "monitor/episode_length"]
    )
    present = [t for t in wanted if any(t in r["scalars"] for r in runs)]
    if not present:
        raise ValueError(f"none of {wanted} in the logs")
    nrows = math.ceil(len(present) / ncols)
    fig = Figure(figsize=(5.2 * ncols, 2.5 * nrows + 0.5))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    groups = group_by_config(runs) if bands else {}
    for config, group in groups.items():
        if len({r["followers"] for r in group}) > 1:
            warnings.warn(
                f"{config}: seeds with different followers/env "
                f"{[(r['name'], r['followers']) for r in group]}; is one of them "
                "missing segments.jsonl / summary.json (an unfinished run)?",
                stacklevel=2,
            )
    for ax, tag in zip(axes, present, strict=False):  # the grid's spare axes: hidden below
        if bands:
            for i, (config, group) in enumerate(groups.items()):
                _draw_group(ax, config, group, tag, COLORS[i % len(COLORS)], smooth)
        else:
            for i, r in enumerate(runs):
                if tag in r["scalars"]:
                    _draw_run(ax, r, tag, COLORS[i % len(COLORS)], smooth)
        ax.set_title(LABELS.get(tag, tag), fontsize=9)
        ax.set_xlabel("environment steps [M]", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[len(present) :]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7.5, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def plot_runs(
    runs: Sequence[Mapping[str, Any]],
    out: str | Path,
    tags: Sequence[str] | None = None,
    smooth: int = 1,
    title: str | None = None,
    ncols: int = 2,
    bands: bool = False,
) -> Path:
    """Write ``build_figure(runs, tags, smooth, title, ncols, bands)`` to the PNG ``out``
    (parent directories created, 90 dpi); returns ``out``. ``bands=True`` draws one line
    per configuration (mean over its seeds ``<config>-s<N>``) with a min-max band."""
    fig = build_figure(runs, tags, smooth, title, ncols, bands)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    return out


def summary_rows(
    runs: Sequence[Mapping[str, Any]],
    tags: Sequence[str] = (
        "rollout/ep_rew_mean",
        "formation/abs_distance_error",
        "formation/abs_bearing_error",
    ),
) -> list[str]:
    """First / last values of a few tags, as text lines (for the docs)."""
    lines = []
    for r in runs:
        for t in tags:
            if t in r["scalars"]:
                s, v = r["scalars"][t]
                lines.append(
                    f"{r['name']:>14s} {t:32s} env_step {s[0] // r['followers']:>9d}: "
                    f"{v[0]:.4g}  ->  env_step {s[-1] // r['followers']:>9d}: {v[-1]:.4g}"
                    f"  (min {v.min():.4g}, max {v.max():.4g}, n={len(v)})"
                )
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m training.learning.curves", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("runs", nargs="+", help="run directories (or event / monitor files)")
    p.add_argument("--out", help="PNG to write")
    p.add_argument("--tags", help="comma-separated scalar tags (default: a learning set)")
    p.add_argument(
        "--smooth",
        type=int,
        default=1,
        help="centred moving-average window [logged points, i.e. rollouts]; "
        "raw data stay drawn faintly",
    )
    p.add_argument("--title")
    p.add_argument("--monitor", action="store_true", help="read monitor CSVs, not TensorBoard")
    p.add_argument("--followers", type=int, help="followers per env if the run does not say")
    p.add_argument("--list", action="store_true", help="list the scalars and exit")
    p.add_argument(
        "--bands",
        action="store_true",
        help="one line per configuration: mean over the training seeds "
        "`<config>-s<N>` with a min-max band",
    )
    a = p.parse_args(argv)
    runs = [load_run(r, a.monitor, a.followers) for r in a.runs]
    if a.list:
        for r in runs:
            print(f"{r['path']} (followers/env {r['followers']}, resumes at {r['boundaries']})")
            for t, (s, _) in sorted(r["scalars"].items()):
                print(f"  {t:40s} n={len(s):4d} steps {s[0]}..{s[-1]}")
        return 0
    for line in summary_rows(runs):
        print(line)
    if a.out:
        tags = [t.strip() for t in a.tags.split(",")] if a.tags else None
        print(f"wrote {plot_runs(runs, a.out, tags, a.smooth, a.title, bands=a.bands)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
