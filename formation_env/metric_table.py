"""The metrics table: every per-episode metric as data, one row each.

:data:`METRICS` lists, in the order of a per-episode row, each metric an evaluation reports
per episode: its name, unit and one-line description (the definitions in full:
:mod:`formation_env.metrics`), its kind, who computes it
(:func:`~formation_env.metrics.episode_metrics`, or the episode runner of
``training.evaluation.episodes`` for what it reads at an episode's end and from the inner
controller),
how it is aggregated over episodes into the per-policy summary (:class:`Statistic`: mean,
rate, count, min, max, with or without a 95 % interval) and how ``formation eval`` prints it
(column title, style, digits).

The evaluation iterates this table: the keys of a per-episode row
(``training.evaluation.episodes.PER_EPISODE_KEYS``: ``seed`` then :func:`metric_names`), the summary
(``training.evaluation.statistics.summarize``: :func:`summary_statistics`) and the columns of the
printed table (``training.evaluation.eval_table``: :func:`printed_metrics`). A value the runner or
:func:`~formation_env.metrics.episode_metrics` produces without a row here, or a row that
nothing produces, is an error naming it. :data:`SUMMARY_ORDER` and :data:`COLUMN_ORDER` only
fix where the existing summary keys and columns stand (results files and tables stay as they
were); a new row's summary keys and column come after them.

Adding a metric: its accumulator and formula in :mod:`formation_env.metrics` and one row
here.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

FLAG, COUNT, CONTINUOUS = "flag", "count", "continuous"
KINDS = (FLAG, COUNT, CONTINUOUS)
"""The kinds of a per-episode value: a bool (rates and counts of episodes), an integer, a
number (means, minima, maxima)."""
OF_KIND = {
    "mean": (COUNT, CONTINUOUS),
    "rate": (FLAG,),
    "count": (FLAG, COUNT),
    "min": (COUNT, CONTINUOUS),
    "max": (COUNT, CONTINUOUS),
}
"""The aggregations over episodes (:class:`Statistic`) and the kinds of value each takes."""
STYLES = ("value", "interval", "of_episodes", "channel_max")
SOURCES = ("episode_metrics", "runner")


@dataclass(frozen=True)
class Statistic:
    """One number of the per-policy summary, made of a metric's values over the K episodes.

    ``how``: ``mean`` (over every episode, or with the metric's ``window`` over those that
    reached the steady-state window; not finite if any of them is not), ``rate`` (the
    fraction of episodes with the flag; null when any episode has none), ``count`` (episodes
    with the flag, or with a value other than 0), ``min`` (null when not finite: no
    obstacles), ``max`` (per channel for a metric with ``channels``; null when any episode
    has none). ``key``: its summary key ("" = the metric's name). ``ci``: with a 95 %
    interval ``<key>_ci95`` (means: percentile bootstrap; rates: Wilson; ignored otherwise).
    """

    how: str
    key: str = ""
    ci: bool = True


@dataclass(frozen=True)
class Metric:
    """One row of :data:`METRICS`: a per-episode value, its summary and its column.

    ``name``: its key in a per-episode row; ``unit``: "" for flags and counts;
    ``description``: one line; ``kind``: :data:`FLAG`, :data:`COUNT` or :data:`CONTINUOUS`;
    ``summary``: its :class:`Statistic` entries; ``window``: its means are over the episodes
    that reached the steady-state window; ``source``: who computes it, ``episode_metrics``
    (:mod:`formation_env.metrics`) or ``runner`` (the evaluation's episode runner,
    ``training.evaluation.episodes``, from the episode's end and the inner controller);
    ``channels``:
    the names of the values of a per-episode list; ``title``: its column in ``formation
    eval``'s table ("": none), which shows the first statistic as ``style`` (``value``,
    ``interval``: value [lo, hi], ``of_episodes``: count/K, ``channel_max``: the largest
    channel) with ``digits`` decimals.
    """

    name: str
    unit: str
    description: str
    kind: str
    summary: tuple[Statistic, ...]
    window: bool = False
    source: str = "episode_metrics"
    channels: tuple[str, ...] = ()
    title: str = ""
    style: str = "value"
    digits: int = 3


_MEAN = (Statistic("mean"),)

METRICS: tuple[Metric, ...] = (
    Metric(
        "duration",
        "s",
        "simulated time at the episode's end",
        CONTINUOUS,
        (Statistic("mean", "mean_episode_duration", ci=False),),
    ),
    Metric(
        "terminated",
        "",
        "ended before the time limit (collision with termination on, divergence)",
        FLAG,
        (Statistic("count", "early_terminations"),),
        source="runner",
    ),
    Metric(
        "success",
        "",
        "held safely: no collision, connected, not diverged, slot RMS at most the bound",
        FLAG,
        (Statistic("rate", "success_rate"), Statistic("count", "success_episodes")),
        title="success",
        style="interval",
        digits=2,
    ),
    Metric(
        "slot_error_rms",
        "m",
        "RMS over followers and window steps of the distance to the nominal slot",
        CONTINUOUS,
        _MEAN,
        window=True,
        title="slot RMS [m]",
        style="interval",
    ),
    Metric(
        "slot_error_max",
        "m",
        "max over followers and window steps of the distance to the nominal slot",
        CONTINUOUS,
        _MEAN,
        window=True,
        title="slot max [m]",
    ),
    Metric(
        "robot_collision",
        "",
        "two robots closer than the collision radius at a sub-step",
        FLAG,
        (Statistic("count", "robot_collision_episodes"),),
        title="robot coll",
        style="of_episodes",
    ),
    Metric(
        "obstacle_collision",
        "",
        "a follower's obstacle clearance below 0 at a sub-step",
        FLAG,
        (Statistic("count", "obstacle_collision_episodes"),),
        title="obst coll",
        style="of_episodes",
    ),
    Metric(
        "collision",
        "",
        "a robot or an obstacle collision",
        FLAG,
        (Statistic("count", "collision_episodes"), Statistic("rate", "collision_rate")),
    ),
    Metric(
        "connected",
        "",
        "every tree edge within the communication range at every sub-step",
        FLAG,
        (Statistic("rate", "connectivity_rate"),),
        title="connected",
        digits=2,
    ),
    Metric(
        "window_substeps",
        "",
        "physics sub-steps in the steady-state window (0: the episode ended before it)",
        COUNT,
        (Statistic("count", "window_episodes"),),
    ),
    Metric(
        "distance_error_rms",
        "m",
        "RMS over followers and window sub-steps of the distance error",
        CONTINUOUS,
        _MEAN,
        window=True,
        title="dist RMS [m]",
        style="interval",
    ),
    Metric(
        "bearing_error_rms",
        "rad",
        "RMS over followers and window sub-steps of the bearing error",
        CONTINUOUS,
        _MEAN,
        window=True,
        title="bear RMS [rad]",
        style="interval",
    ),
    Metric(
        "min_obstacle_clearance",
        "m",
        "min over followers and sub-steps of centre distance - radius - R_m (inf: none)",
        CONTINUOUS,
        (Statistic("min"),),
        title="min clear [m]",
        digits=2,
    ),
    Metric(
        "torque_rms",
        "N m",
        "RMS of the applied torque over wheels, followers and sub-steps",
        CONTINUOUS,
        _MEAN,
        title="torque RMS [N m]",
        digits=2,
    ),
    Metric(
        "torque_variation",
        "N m/s",
        "total variation of the applied torque per simulated second, mean over wheels",
        CONTINUOUS,
        _MEAN,
        title="torque TV [N m/s]",
        digits=1,
    ),
    Metric(
        "peak_torque",
        "N m",
        "max |applied torque| over wheels, followers and sub-steps",
        CONTINUOUS,
        (Statistic("max"),),
        title="peak [N m]",
        digits=1,
    ),
    Metric(
        "funnel_violation",
        "",
        "the inner controller reported |z| >= 1 (None: it has no funnels)",
        FLAG,
        (Statistic("rate", "funnel_violation_rate"),),
        source="runner",
        title="funnel viol",
        digits=2,
    ),
    Metric(
        "max_abs_z",
        "",
        "per channel, max over followers of the PPC's running max |z| (None: no funnels)",
        CONTINUOUS,
        (Statistic("max"),),
        source="runner",
        channels=("distance", "bearing", "heading", "linear_velocity", "angular_velocity"),
        title="max|z|",
        style="channel_max",
        digits=2,
    ),
    Metric(
        "diverged",
        "",
        "the closed loop blew up numerically, or the state is not finite",
        FLAG,
        (Statistic("count", "diverged_episodes"),),
    ),
)
"""Every per-episode metric, in the order of a per-episode row (after its ``seed``)."""

SUMMARY_ORDER = (
    "success_rate",
    "success_episodes",
    "slot_error_rms",
    "slot_error_max",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_rms",
    "torque_variation",
    "window_episodes",
    "diverged_episodes",
    "connectivity_rate",
    "collision_episodes",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "collision_rate",
    "early_terminations",
    "mean_episode_duration",
    "min_obstacle_clearance",
    "funnel_violation_rate",
    "peak_torque",
    "max_abs_z",
)
"""The order of the summary keys in results files (each ``<key>_ci95`` right after its key),
kept so that files stay the same; a summary key not listed here follows them, in table
order. Only the order: a metric is added by its row alone."""
COLUMN_ORDER = (
    "success",
    "slot_error_rms",
    "slot_error_max",
    "distance_error_rms",
    "bearing_error_rms",
    "connected",
    "robot_collision",
    "obstacle_collision",
    "min_obstacle_clearance",
    "funnel_violation",
    "max_abs_z",
    "torque_rms",
    "torque_variation",
    "peak_torque",
)
"""The order of the columns of ``formation eval``'s table (after ``policy``); a metric with
a ``title`` not listed here follows them, in table order."""


def summary_key(m: Metric, stat: Statistic) -> str:
    """The summary key of statistic ``stat`` of metric ``m``."""
    return stat.key or m.name


def check_table(
    table: tuple[Metric, ...],
    summary_order: tuple[str, ...] | None = None,
    column_order: tuple[str, ...] | None = None,
) -> None:
    """ValueError naming the row of ``table`` that is not well formed, or the name in
    ``summary_order`` / ``column_order`` (default :data:`SUMMARY_ORDER` /
    :data:`COLUMN_ORDER`) that it does not produce."""
    names: set[str] = set()
    keys: set[str] = set()
    for m in table:
        bad = (
            ("a repeated name", m.name in names),
            (f"kind {m.kind!r} (not {FLAG}, {COUNT} or {CONTINUOUS})", m.kind not in KINDS),
            (f"source {m.source!r} (not one of {', '.join(SOURCES)})", m.source not in SOURCES),
            (f"style {m.style!r} (not one of {', '.join(STYLES)})", m.style not in STYLES),
            ("a title but no statistic to show", bool(m.title) and not m.summary),
            (
                "channels but a statistic other than max",
                bool(m.channels) and any(s.how != "max" for s in m.summary),
            ),
        )
        for what, wrong in bad:
            if wrong:
                raise ValueError(f"metrics table: row {m.name!r} has {what}")
        names.add(m.name)
        for stat in m.summary:
            key = summary_key(m, stat)
            if stat.how not in OF_KIND:
                raise ValueError(
                    f"metrics table: row {m.name!r}: statistic {key!r} has how={stat.how!r} "
                    f"(not one of {', '.join(OF_KIND)})"
                )
            if m.kind not in OF_KIND[stat.how]:
                raise ValueError(
                    f"metrics table: row {m.name!r}: a {stat.how} of a {m.kind} value (a "
                    f"{stat.how} is of {' or '.join(OF_KIND[stat.how])} values)"
                )
            with_ci = [key, f"{key}_ci95"] if stat.ci and stat.how in ("mean", "rate") else [key]
            if keys & set(with_ci):
                raise ValueError(f"metrics table: row {m.name!r}: summary key {key!r} repeated")
            keys.update(with_ci)
    titled = {m.name for m in table if m.title}
    for order, known, what in (
        (SUMMARY_ORDER if summary_order is None else summary_order, keys, "summary key"),
        (COLUMN_ORDER if column_order is None else column_order, titled, "metric with a title"),
    ):
        for name in order:
            if name not in known:
                raise ValueError(
                    f"metrics table: {name!r} is ordered but the table has no such {what}"
                )


@functools.lru_cache(maxsize=8)
def _layout(
    table: tuple[Metric, ...], summary_order: tuple[str, ...], column_order: tuple[str, ...]
) -> tuple[tuple[tuple[Metric, str, Statistic], ...], tuple[Metric, ...]]:
    """(:func:`summary_statistics`, :func:`printed_metrics`) of a checked table."""
    check_table(table, summary_order, column_order)
    stats = [(m, summary_key(m, s), s) for m in table for s in m.summary]
    rank = {k: i for i, k in enumerate(summary_order)}
    stats.sort(key=lambda e: rank.get(e[1], len(rank)))  # (stable: the rest in table order)
    cols = [m for m in table if m.title]
    place = {k: i for i, k in enumerate(column_order)}
    cols.sort(key=lambda m: place.get(m.name, len(place)))
    return tuple(stats), tuple(cols)


def metric_names(source: str | None = None) -> tuple[str, ...]:
    """The names of the rows of :data:`METRICS` (those computed by ``source``), in order."""
    _layout(METRICS, SUMMARY_ORDER, COLUMN_ORDER)  # (checks the table)
    return tuple(m.name for m in METRICS if source is None or m.source == source)


def metric(name: str) -> Metric:
    """The row ``name`` of :data:`METRICS` (KeyError naming it when there is none)."""
    for m in METRICS:
        if m.name == name:
            return m
    raise KeyError(f"no metric {name!r} in formation_env.metric_table.METRICS")


def summary_statistics() -> tuple[tuple[Metric, str, Statistic], ...]:
    """(metric, summary key, statistic) of every summary number, in results-file order
    (:data:`SUMMARY_ORDER`)."""
    return _layout(METRICS, SUMMARY_ORDER, COLUMN_ORDER)[0]


def printed_metrics() -> tuple[Metric, ...]:
    """The metrics with a column in ``formation eval``'s table, in its order
    (:data:`COLUMN_ORDER`)."""
    return _layout(METRICS, SUMMARY_ORDER, COLUMN_ORDER)[1]


__all__ = [
    "COLUMN_ORDER",
    "CONTINUOUS",
    "COUNT",
    "FLAG",
    "KINDS",
    "METRICS",
    "OF_KIND",
    "SOURCES",
    "STYLES",
    "SUMMARY_ORDER",
    "Metric",
    "Statistic",
    "check_table",
    "metric",
    "metric_names",
    "printed_metrics",
    "summary_key",
    "summary_statistics",
]
