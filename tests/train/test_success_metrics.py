"""Success and slot error through the evaluation: per-episode rows, the summary with its
intervals, the results document, every table and the tasks' headlines."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_env.tasks import HEADLINE_FIRST, TASKS
from training import cli
from training.evaluation import tables
from training.evaluation.evaluate import (
    PER_EPISODE_KEYS,
    bootstrap_interval,
    evaluate,
    evaluate_many,
    summarize,
    wilson_interval,
)
from training.suite.suite_report import CORE_COLUMNS, depth_markdown, suite_markdown

SHORT = {"sim.duration": 2.0}
NEW = ("success", "slot_error_rms", "slot_error_max")


@pytest.fixture(scope="module")
def result() -> dict:
    return evaluate("ppc", "default", 3, 0, overrides=SHORT)


def test_rows_and_summary_carry_success_and_slot_errors_with_intervals(result):
    rows = result["per_episode"]
    assert all(list(r) == list(PER_EPISODE_KEYS) for r in rows)
    assert all(isinstance(r["success"], bool) for r in rows)
    n = len(rows)
    k = sum(r["success"] for r in rows)
    assert result["success_episodes"] == k and result["success_rate"] == k / n
    assert result["success_rate_ci95"] == wilson_interval(k, n)
    for key in ("slot_error_rms", "slot_error_max"):
        values = [r[key] for r in rows]
        assert all(math.isfinite(v) and v >= 0.0 for v in values)
        assert result[key] == pytest.approx(np.mean(values), rel=1e-12)
        assert result[f"{key}_ci95"] == bootstrap_interval(values)
    assert all(r["slot_error_max"] >= r["slot_error_rms"] for r in rows)


def test_summary_counts_every_episode_for_success_and_window_episodes_for_slots(result):
    rows = [dict(r) for r in result["per_episode"]]
    rows[0].update(success=True)
    rows[1].update(
        success=False, window_substeps=0, slot_error_rms=math.nan, slot_error_max=math.nan
    )
    rows[2].update(success=True)
    s = summarize(rows)
    assert s["success_rate"] == pytest.approx(2 / 3) and s["success_episodes"] == 2
    assert s["success_rate_ci95"] == wilson_interval(2, 3)
    assert s["slot_error_rms"] == pytest.approx(
        np.mean([rows[0]["slot_error_rms"], rows[2]["slot_error_rms"]])
    )
    assert math.isfinite(s["slot_error_max"])


def test_summary_refuses_rows_written_before_the_new_metrics(result):
    old = [{k: v for k, v in r.items() if k not in NEW} for r in result["per_episode"]]
    with pytest.raises(ValueError, match="success, slot_error_rms, slot_error_max"):
        summarize(old)


def test_results_document_is_strict_json_with_the_new_metrics():
    doc, _ = evaluate_many(["zero"], "default", 1, 0, overrides={"sim.duration": 1.0})
    r = json.loads(json.dumps(doc, allow_nan=False))["results"][0]
    for key in (
        "success_rate",
        "success_rate_ci95",
        "success_episodes",
        "slot_error_rms",
        "slot_error_rms_ci95",
        "slot_error_max",
        "slot_error_max_ci95",
    ):
        assert key in r, key
    row = r["per_episode"][0]
    assert r["success_rate"] == float(row["success"]) and r["success_episodes"] == row["success"]
    assert r["slot_error_rms"] == row["slot_error_rms"] > 0.0


def test_every_table_reports_success_slot_collisions_apart_errors_and_torque(result):
    text = cli.format_table([result])
    for column in (
        "success",
        "slot RMS [m]",
        "robot coll",
        "obst coll",
        "dist RMS [m]",
        "bear RMS [rad]",
        "torque TV [N m/s]",
    ):
        assert column in text, column
    doc = dict(result, policy="ppc")
    md = tables.table([doc])
    for column in (
        "success rate",
        "slot err RMS [m]",
        "robot-collision episodes",
        "obstacle-collision episodes",
        "bearing err RMS",
        "distance err RMS",
        "torque variation",
    ):
        assert column in md, column
    header, rule = md.splitlines()[2:4]
    assert header.count("|") == rule.count("|") == md.splitlines()[4].count("|")
    assert "slot_error_rms" in tables.paired_differences([doc, dict(doc, policy="other")])
    brief = {k: result[k] for k in CORE_COLUMNS}
    depth = depth_markdown(
        {
            "episodes": 3,
            "cases": {
                "chain-2": {
                    "depth": 2,
                    "results": {
                        "ppc": {**brief, "connectivity_rate": 1.0, "funnel_violation_rate": 0.0}
                    },
                }
            },
        }
    )
    for name in (
        "success",
        "slot RMS [m]",
        "robot-collision eps",
        "obstacle-hit eps",
        "bearing RMS [rad]",
        "distance RMS [m]",
        "torque variation [N m/s]",
    ):
        assert name in depth, name
    suite = suite_markdown(
        {
            "tasks": {
                "default": {
                    "episodes": 3,
                    "seed": 0,
                    "headline": ["connectivity_rate"],
                    "configs": {},
                    "results": {"ppc": {**brief, "connectivity_rate": 1.0}},
                }
            }
        }
    )
    header = suite.splitlines()[2]
    assert header.startswith("| policy | connected | success | slot RMS [m] |")
    assert f"| {result['success_episodes']}/3 |" in suite


def test_every_task_headline_starts_with_success_and_slot_error():
    for name, task in TASKS.items():
        assert task.headline[:2] == HEADLINE_FIRST == ("success_rate", "slot_error_rms"), name
        assert set(CORE_COLUMNS) <= set(task.headline), name  # the suite table shows them


def test_the_scenario_sets_the_success_bound_and_the_tasks_use_theirs():
    assert TASKS["default"].config().success.slot_error == 0.25
    assert TASKS["large"].config().success.slot_error == 0.25
    assert TASKS["obstacle-behind"].config().success.slot_error == 1.0
    loose = evaluate("ppc", "default", 2, 0, overrides={**SHORT, "success.slot_error": 1.0})
    tight = evaluate("ppc", "default", 2, 0, overrides={**SHORT, "success.slot_error": 1e-6})
    assert tight["success_slot_error"] == 1e-6 and loose["success_slot_error"] == 1.0
    # the same episodes: held by the loose bound, not by the tight one
    assert [r["slot_error_rms"] for r in loose["per_episode"]] == [
        r["slot_error_rms"] for r in tight["per_episode"]
    ]
    assert loose["success_episodes"] == 2 and tight["success_episodes"] == 0
    with pytest.raises(ValueError, match="success.slot_error"):
        TASKS["default"].config(**{"success.slot_error": 0.0})
