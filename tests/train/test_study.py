"""The study command (training.studies.study): its helpers and a tiny end-to-end run."""

from __future__ import annotations

import json

import numpy as np

from formation_env.presets import wedge
from training.studies import study


def _row(seed, robot=False, obstacle=False, connected=True, funnel=False, clearance=0.5):
    return {
        "seed": seed,
        "robot_collision": robot,
        "obstacle_collision": obstacle,
        "connected": connected,
        "funnel_violation": funnel,
        "min_obstacle_clearance": clearance,
    }


def test_paired_counts_removed_and_introduced_events_on_the_same_seeds():
    base = [_row(0, robot=True), _row(1, robot=True), _row(2), _row(3, connected=False)]
    other = [_row(0), _row(1, robot=True), _row(2, obstacle=True, clearance=-0.1), _row(3)]
    p = study.paired(base, other)
    assert p["episodes"] == 4
    assert p["robot_collision"] == {"base": 2, "option": 1, "removed": 1, "introduced": 0}
    assert p["obstacle_collision"] == {"base": 0, "option": 1, "removed": 0, "introduced": 1}
    assert p["disconnected"]["removed"] == 1
    assert np.isclose(p["median_clearance_change"], 0.0)


def test_chain_depths_of_the_large_wedge():
    depth = study.chain_depths(wedge(16).parents)
    assert depth.tolist() == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8]
    assert study.chain_depths((0, 0, 1)).tolist() == [1, 1, 2]


def test_spec_accepts_the_controllers_beyond_the_paper():
    for name in study.DEFAULT_CONTROLLERS:
        s = study.spec(name)
        assert s.action_mode == "residual" and s.controller == name


def test_tiny_study_end_to_end(tmp_path):
    out, fig = tmp_path / "data", tmp_path / "fig"
    rc = study.main(
        [
            "--episodes",
            "2",
            "--duration",
            "1.0",
            "--presets",
            "default",
            "obstacles-simultaneous",
            "--controllers",
            "ppc",
            "ppc-safe",
            "--sensitivity-presets",
            "default",
            "--sensitivity-controllers",
            "ppc",
            "--sensitivity-episodes",
            "1",
            "--no-analyses",
            "--out",
            str(out),
            "--figures",
            str(fig),
        ]
    )
    assert rc == 0
    doc = json.loads((out / "study.json").read_text())
    assert (
        doc["settings"]["episodes"] == 2
        and doc["settings"]["overrides"]["termination.on_collision"] is False
    )
    cells = {(r["preset"], r["controller"]) for r in doc["main"]}
    assert cells == {
        (p, c) for p in ("default", "obstacles-simultaneous") for c in ("ppc", "ppc-safe")
    }
    for r in doc["main"]:
        assert r["episodes"] == 2
        for key in (
            "connectivity_rate",
            "robot_collision_episodes",
            "obstacle_collision_episodes",
            "distance_error_rms",
            "bearing_error_rms",
            "max_abs_z",
            "torque_rms",
            "torque_variation",
            "share_distance_rms_within_rho_inf",
        ):
            assert key in r
    assert {r["option"] for r in doc["paired"]} == {"ppc-safe"}
    assert len(doc["sensitivity"]) == len(study.RATE_SETTINGS)
    assert {r["setting"] for r in doc["sensitivity"]} == {s[0] for s in study.RATE_SETTINGS}
    assert "default" in doc["configs"] and "version" in doc and "git_commit" in doc
    episodes = json.loads((out / "study_episodes.json").read_text())
    assert len(episodes["cells"]) == 4 and len(episodes["cells"][0]["episodes"]) == 2
    tables = (out / "tables.md").read_text()
    assert "robot-robot" in tables and "Rate sensitivity" in tables
    assert (fig / "study_events.png").is_file() and (fig / "study_rates.png").is_file()
