"""The metrics table (formation_env/metric_table.py): a new per-episode metric is its formula
plus one row, and reaches the per-episode rows, the summary, the results file and the
printed table; a value without a row, or a row without a value, is an error naming it."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from formation_env import metric_table
from formation_env.metric_table import (
    CONTINUOUS,
    FLAG,
    METRICS,
    Metric,
    Statistic,
    check_table,
    metric_names,
    summary_key,
    summary_statistics,
)
from formation_env.metrics import EpisodeStats, episode_metrics
from formation_env.tasks import TASKS
from training.evaluation import episodes
from training.evaluation.eval_table import TABLE_COLUMNS, format_table
from training.evaluation.evaluate import (
    MEAN_METRICS,
    PER_EPISODE_KEYS,
    RATE_METRICS,
    bootstrap_interval,
    evaluate,
    evaluate_many,
    summarize,
)
from training.studies import calibration, generalisation

SHORT = {"sim.duration": 2.0}
SHARE = Metric(
    "window_share",
    "",
    "share of the episode's physics sub-steps in the steady-state window",
    CONTINUOUS,
    (Statistic("mean"), Statistic("max", "window_share_max")),
    title="window share",
    style="interval",
    digits=2,
)


def _with_share(original: Any) -> Any:
    """``episode_metrics`` plus the formula of :data:`SHARE`."""

    def formula(stats: EpisodeStats, time: Any, followers: Any, b: int, bound: float) -> Any:
        out = original(stats, time, followers, b, bound)
        out["window_share"] = int(stats.steady_substeps[b]) / max(int(stats.substeps[b]), 1)
        return out

    return formula


def test_a_new_row_and_its_formula_reach_rows_summary_results_file_and_table(monkeypatch):
    monkeypatch.setattr(metric_table, "METRICS", (*METRICS, SHARE))
    monkeypatch.setattr(episodes, "episode_metrics", _with_share(episodes.episode_metrics))
    doc, raw = evaluate_many(["ppc"], "default", 2, 0, overrides=SHORT, command="test")
    result = raw[0]
    rows = result["per_episode"]
    assert [list(r) for r in rows] == [[*PER_EPISODE_KEYS, "window_share"]] * 2
    share = [r["window_share"] for r in rows]
    assert all(0.4 < s < 0.6 for s in share)  # the second half of a 2 s episode
    assert result["window_share"] == pytest.approx(np.mean(share), rel=1e-12)
    assert result["window_share_ci95"] == bootstrap_interval(share)
    assert result["window_share_max"] == max(share)
    keys = [k for k in result if k not in ("per_episode", "task")]
    assert keys[-4:] == ["window_share", "window_share_ci95", "window_share_max", "ci_method"]
    on_disk = json.loads(json.dumps(doc, allow_nan=False))["results"][0]
    assert on_disk["window_share_max"] == result["window_share_max"]
    assert on_disk["per_episode"][1]["window_share"] == share[1]
    header, _, line, _ = format_table([result]).splitlines()
    assert header.rstrip().endswith("peak [N m]  window share")
    lo, hi = result["window_share_ci95"]
    assert line.rstrip().endswith(f"{result['window_share']:.2f} [{lo:.2f}, {hi:.2f}]")


def test_a_value_without_a_row_is_an_error_naming_it(monkeypatch):
    monkeypatch.setattr(episodes, "episode_metrics", _with_share(episodes.episode_metrics))
    with pytest.raises(ValueError, match=r"window_share without a row in the metrics table"):
        evaluate("zero", "default", 1, 0, overrides=SHORT)


def test_a_row_without_a_formula_is_an_error_naming_it(monkeypatch):
    monkeypatch.setattr(metric_table, "METRICS", (*METRICS, SHARE))
    with pytest.raises(
        ValueError, match=r"window_share \(computed by formation_env\.metrics\.episode_metrics\)"
    ):
        evaluate("zero", "default", 1, 0, overrides=SHORT)


def test_summarize_refuses_a_key_the_table_does_not_know():
    rows = evaluate("zero", "default", 2, 0, overrides=SHORT)["per_episode"]
    with pytest.raises(ValueError, match=r"per-episode rows with window_share, which"):
        summarize([rows[0], {**rows[1], "window_share": 0.5}])


def test_the_table_matches_what_episode_metrics_computes():
    stats = EpisodeStats.zeros(1, 3)
    got = episode_metrics(stats, np.array([1.0]), np.zeros((1, 3, 5)), 0)
    assert set(got) == set(metric_names("episode_metrics"))
    assert set(metric_names("runner")) == {"terminated", "funnel_violation", "max_abs_z"}


def test_the_table_gives_the_lists_it_replaced():
    """Results files and tables written before the table existed keep their layout."""
    assert PER_EPISODE_KEYS == (
        "seed",
        "duration",
        "terminated",
        "success",
        "slot_error_rms",
        "slot_error_max",
        "robot_collision",
        "obstacle_collision",
        "collision",
        "connected",
        "window_substeps",
        "distance_error_rms",
        "bearing_error_rms",
        "min_obstacle_clearance",
        "torque_rms",
        "torque_variation",
        "peak_torque",
        "funnel_violation",
        "max_abs_z",
        "diverged",
    )
    assert MEAN_METRICS == (
        "slot_error_rms",
        "slot_error_max",
        "distance_error_rms",
        "bearing_error_rms",
        "torque_rms",
        "torque_variation",
    )
    assert RATE_METRICS == (
        "success_rate",
        "connectivity_rate",
        "collision_rate",
        "funnel_violation_rate",
    )
    assert [c[0] for c in TABLE_COLUMNS] == [
        "policy",
        "success",
        "slot RMS [m]",
        "slot max [m]",
        "dist RMS [m]",
        "bear RMS [rad]",
        "connected",
        "robot coll",
        "obst coll",
        "min clear [m]",
        "funnel viol",
        "max|z|",
        "torque RMS [N m]",
        "torque TV [N m/s]",
        "peak [N m]",
    ]
    assert [c[1] for c in TABLE_COLUMNS][:3] == ["policy", "success_rate", "slot_error_rms"]
    assert [k for _, k, _ in summary_statistics()] == list(metric_table.SUMMARY_ORDER)


def test_headlines_and_briefs_name_summary_keys():
    keys = {summary_key(m, s) for m in METRICS for s in m.summary}
    for task in TASKS.values():
        assert set(task.headline) <= keys, task.name
    assert set(generalisation.BRIEF) <= keys
    assert set(calibration.METRICS) <= keys


@pytest.mark.parametrize(
    ("row", "message"),
    [
        (Metric("x", "", "a rate of a number", CONTINUOUS, (Statistic("rate"),)), "a rate of"),
        (Metric("x", "", "a mean of a flag", FLAG, (Statistic("mean"),)), "a mean of a flag"),
        (Metric("x", "", "", FLAG, (Statistic("median"),)), "how='median'"),
        (Metric("success", "", "", FLAG, (Statistic("count", "k"),)), "a repeated name"),
        (Metric("x", "", "", FLAG, (Statistic("count", "success_rate_ci95"),)), "repeated"),
        (Metric("x", "", "", FLAG, (), title="x"), "a title but no statistic"),
        (Metric("x", "", "", FLAG, (Statistic("count"),), style="bold"), "style 'bold'"),
    ],
)
def test_malformed_rows_are_refused_naming_them(row: Metric, message: str):
    with pytest.raises(ValueError, match=message):
        check_table((*METRICS, row))


def test_an_order_naming_what_the_table_lacks_is_refused():
    table = tuple(m for m in METRICS if m.name != "peak_torque")
    with pytest.raises(ValueError, match="'peak_torque' is ordered"):
        check_table(table)
