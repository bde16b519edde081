"""The summary of an evaluation: metrics over episodes, with 95 % intervals.

:func:`summarize` turns the per-episode rows of :mod:`training.evaluation.episodes` (each episode's
metrics as :mod:`formation_env.metrics` defines them) into the numbers a results file
reports: each statistic that a row of the metrics table
:data:`formation_env.metric_table.METRICS` declares, its mean, rate, count, min or max over
the episodes (:func:`statistic`), in the order of results files. Over K episodes:

- ``success_rate`` (headline): fraction of episodes with ``success`` (no robot collision,
  no obstacle collision, connected throughout, not diverged, and a slot-error RMS at most
  ``formation_env.metrics.SUCCESS_SLOT_ERROR`` = 1.0 m, its docstring says why);
  ``success_episodes`` counts them. Every episode counts: one that ended before the
  steady-state window failed.
- ``slot_error_rms`` [m] (headline), ``slot_error_max`` [m]: per episode the RMS and the
  max, over followers and env steps of the steady-state window, of the world-frame
  distance from each follower to its nominal slot (``formation_env.metrics``), then the
  mean over the episodes that entered the window (like the two RMS below). A policy cannot
  hold it by trading the bearing for the distance or the reverse.
- ``distance_error_rms`` [m], ``bearing_error_rms`` [rad]: RMS over all followers and
  every physics sub-step of the steady-state window (t > duration / 2 of the *scheduled*
  episode, accumulated by the simulator at the physics rate), then the mean over
  episodes. An episode that terminates early (collision) contributes the part of the
  window it reached; one that ended before the window has no tracking error and is left
  out of these two means (``window_episodes`` counts the episodes that entered it) - it
  is counted in ``collision_episodes`` instead, never hidden.
- ``connectivity_rate``: fraction of episodes in which every tree edge stayed connected
  (d_ij < D) at every simulated physics sub-step.
- ``collision_episodes``: episodes with any robot-robot collision OR obstacle collision
  (clearance < 0); also ``robot_collision_episodes``, ``obstacle_collision_episodes`` and
  ``collision_rate``. ``early_terminations`` counts episodes that ended before the time
  limit.
- ``min_obstacle_clearance`` [m]: minimum over episodes (and followers and sub-steps) of
  distance to obstacle centre - radius - R_m; ``null`` for scenarios without obstacles.
- ``funnel_violation_rate``: fraction of episodes in which the inner controller reported
  any |z| >= 1 (its sticky ``funnel_violation`` flag); ``null`` when the inner loop has no
  funnels (classical, potential field, zero, pure torque-mode policies).
- ``max_abs_z``: per channel (distance, bearing, heading, linear_velocity,
  angular_velocity), the maximum over episodes and followers of the controller's running
  max |z| (when it provides ``diagnostics()``), else ``null``.
- ``torque_rms`` [N m]: RMS of the applied torque (after faults) over both wheels, all
  followers and every simulated physics sub-step, mean over episodes.
- ``torque_variation`` [N m/s]: total variation of the applied torque at the physics rate
  divided by the simulated time, averaged over wheels and followers, mean over episodes.
  It counts every jump of the applied torque between sub-steps, including the steps
  caused by fault onsets and ends (the simulator does not count a jump from rest at the
  episode's first sub-step).
- ``peak_torque`` [N m]: maximum |applied torque| over episodes.
- ``diverged_episodes``: episodes the simulator ended because the closed loop blew up
  numerically (its ``diverged`` flag; e.g. the printed PPC law), or whose state became
  non-finite. They count in ``early_terminations``; a mean that would include a
  non-finite value is written as ``null``, never silently averaged over the rest.
- ``<metric>_ci95 = [lo, hi]``: for means (errors, torques) a percentile bootstrap over
  episodes (2000 resamples, fixed generator seed 0, so the interval is reproducible); for
  rates (success, connectivity, collision, funnel violation) the Wilson score interval, which
  stays honest at 0 % and 100 %. ``ci_method`` in every result says so.

Non-finite numbers are written to JSON as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.metric_table import Metric, Statistic, metric, summary_statistics
from training.evaluation.episodes import per_episode_keys

Z_CHANNELS = metric("max_abs_z").channels
"""Names of the PPC's five normalised errors z1..z5 (eq. (9)): the channels of
``max_abs_z``."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
CI_METHOD = {
    "means": f"percentile bootstrap over episodes ({BOOTSTRAP_RESAMPLES} resamples, "
    f"generator seed {BOOTSTRAP_SEED})",
    "rates": "Wilson score interval",
}
MEAN_METRICS = tuple(k for _, k, st in summary_statistics() if st.how == "mean" and st.ci)
"""The means with a bootstrap interval (the metrics table's, in results-file order)."""
RATE_METRICS = tuple(k for _, k, st in summary_statistics() if st.how == "rate")
"""The rates (with a Wilson interval)."""
WINDOW_METRICS = frozenset(k for m, k, st in summary_statistics() if st.how == "mean" and m.window)
"""The means over the episodes that entered the steady-state window only."""
WINDOW_KEY = "window_substeps"
"""The per-episode value that says whether an episode entered the window (> 0)."""


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> list[float]:
    """95 % Wilson score interval of a proportion."""
    if n <= 0:
        return [math.nan, math.nan]
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return [lo, hi]


def bootstrap_interval(values: Sequence[float]) -> list[float]:
    """95 % percentile-bootstrap interval of the mean (finite values only)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return [math.nan, math.nan]
    if x.size == 1:
        return [float(x[0]), float(x[0])]
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return [float(lo), float(hi)]


def _mean(values: Sequence[float], include: Sequence[bool]) -> float:
    """Mean over the included episodes; NaN (JSON null) if any of them is not finite
    (a diverged simulation has no honest finite value) or none is included."""
    x = [float(v) for v, ok in zip(values, include, strict=True) if ok]
    if not x or not all(math.isfinite(v) for v in x):
        return math.nan
    return float(np.mean(x))


def _count(values: Sequence[Any]) -> int:
    return int(sum(bool(v) for v in values))


def statistic(
    m: Metric, key: str, stat: Statistic, values: Sequence[Any], in_window: Sequence[bool]
) -> dict[str, Any]:
    """Summary entry ``key`` (and ``key_ci95``) of statistic ``stat`` of metric ``m`` over
    its per-episode ``values`` (:class:`formation_env.metric_table.Statistic`); ``in_window``
    says per episode whether it entered the steady-state window."""
    n = len(values)
    ci = f"{key}_ci95"
    if stat.how == "rate":
        if any(v is None for v in values):
            return {key: None, ci: None} if stat.ci else {key: None}
        k = _count(values)
        return {key: k / n, ci: wilson_interval(k, n)} if stat.ci else {key: k / n}
    if stat.how == "count":
        return {key: _count(values)}
    if stat.how == "mean":
        include = in_window if m.window else [True] * n
        out: dict[str, Any] = {key: _mean(values, include)}
        if stat.ci:
            vals = [v for v, ok in zip(values, include, strict=True) if ok]
            out[ci] = bootstrap_interval(vals) if math.isfinite(out[key]) else [math.nan] * 2
        return out
    if stat.how == "min":
        low = float(np.min(values))
        return {key: low if math.isfinite(low) else None}
    if stat.how == "max":
        if any(v is None for v in values):
            return {key: None}
        x = np.asarray(values, dtype=float)
        if m.channels:
            top = np.max(x, axis=0)
            return {key: {c: float(v) for c, v in zip(m.channels, top, strict=True)}}
        return {key: float(x.max()) if np.all(np.isfinite(x)) else math.nan}
    raise ValueError(f"metric {m.name!r}: statistic {key!r}: unknown how={stat.how!r}")


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The summary metrics of per-episode rows (see the module docstring): every statistic
    of the metrics table, in results-file order, then ``ci_method``. ValueError naming the
    keys of the table that a row lacks, or the keys of a row that the table does not know."""
    keys = per_episode_keys()
    lacking = [k for k in keys if any(k not in r for r in rows)]
    if lacking:
        raise ValueError(
            f"per-episode rows without {', '.join(lacking)} (written by an older "
            "version: evaluate those episodes again)"
        )
    unknown = list(dict.fromkeys(k for r in rows for k in r if k not in keys))
    if unknown:
        raise ValueError(
            f"per-episode rows with {', '.join(unknown)}, which the metrics table "
            "formation_env.metric_table.METRICS does not know (written by another version, "
            "or a metric without its row in the table)"
        )
    col = {k: [r[k] for r in rows] for k in keys}
    in_window = [w > 0 for w in col[WINDOW_KEY]]
    out: dict[str, Any] = {}
    for m, key, stat in summary_statistics():
        out.update(statistic(m, key, stat, col[m.name], in_window))
    out["ci_method"] = dict(CI_METHOD)
    return out


__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_SEED",
    "CI_METHOD",
    "MEAN_METRICS",
    "RATE_METRICS",
    "WINDOW_KEY",
    "WINDOW_METRICS",
    "Z_CHANNELS",
    "bootstrap_interval",
    "statistic",
    "summarize",
    "wilson_interval",
]
