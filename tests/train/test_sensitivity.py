"""The sensitivity map (training.studies.sensitivity*): the batched cell runner against the
evaluation, the grid helpers, the ranking, and the quick mode end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation_env.presets import get_preset
from training.evaluation.evaluate import evaluate
from training.studies import sensitivity, sensitivity_grid
from training.studies.sensitivity_run import Cell, reversal_share, run_cell, summarize_cell


def test_cell_counts_agree_with_the_evaluation_on_the_same_seeds():
    cfg = get_preset("obstacle-behind", **{"sim.duration": 20.0})
    cell = run_cell(Cell(cfg, "ppc"), 6, 1000)
    ev = evaluate("ppc", cfg, 6, 1000, overrides={"termination.on_collision": False})
    assert cell["episodes"] == 6 and cell["seeds"] == [1000, 1005]
    assert cell["connected"] == round(ev["connectivity_rate"] * 6)
    assert cell["robot_collision"] == ev["robot_collision_episodes"]
    assert cell["obstacle_collision"] == ev["obstacle_collision_episodes"]
    assert cell["funnel_violation"] == round(ev["funnel_violation_rate"] * 6)
    for key in ("torque_variation", "distance_error_rms", "bearing_error_rms"):
        assert np.isclose(cell[key], ev[key], rtol=1e-12), key
    assert np.isclose(cell["min_clearance"], ev["min_obstacle_clearance"])
    assert cell["max_abs_z"] == pytest.approx(ev["max_abs_z"])


def test_windows_split_the_torque_variation():
    cfg = get_preset("default", **{"sim.duration": 12.0})
    res = run_cell(Cell(cfg, "ppc"), 3, 1000, per_tick=True)
    # the start window dominates the episode's variation at the default
    assert res["tv_start"] > res["torque_variation"] > res["tv_late"] > 0
    assert res["tv_start_worst_wheel"] >= res["tv_start"]
    assert res["ticks"].shape == (1200, 3, 3, 2)  # one record per 10 ms tick
    assert set(res["reversal_share"]) == {"0-5", "10-end"}
    plain = run_cell(Cell(cfg, "ppc"), 3, 1000)  # the env step does not enter the loop
    for key in ("tv_start", "tv_late", "torque_variation", "distance_error_rms"):
        assert plain[key] == res[key], key


def test_reversal_share_tells_chatter_from_a_smooth_signal():
    t = np.arange(1000) * 0.01
    smooth = np.sin(t)[:, None, None, None] * np.ones((1, 2, 1, 2))
    chatter = smooth + 0.5 * (-1.0) ** np.arange(1000)[:, None, None, None]
    assert reversal_share(smooth, 0.01)["0-5"] < 0.01
    assert reversal_share(chatter, 0.01)["0-5"] > 0.99


def _row(**kw):
    base = {
        "connected": True,
        "robot_collision": False,
        "obstacle_collision": False,
        "funnel_violation": False,
        "max_abs_z": [0.1] * 5,
        "min_obstacle_clearance": 0.3,
        "min_pair_distance": 2.0,
        "distance_error_rms": 0.02,
        "bearing_error_rms": 0.02,
        "torque_variation": 3.0,
        "torque_rms": 9.0,
        "peak_torque": 40.0,
        "diverged": False,
        "tv_start": np.ones((3, 2)),
        "tv_late": np.ones((3, 2)),
        "seed": 0,
    }
    return {**base, **kw}


@pytest.mark.parametrize(
    "bad",
    [
        {"connected": False},
        {"robot_collision": True},
        {"obstacle_collision": True},
        {"funnel_violation": True},
    ],
)
def test_a_cell_holds_only_when_every_objective_holds_in_every_episode(bad):
    assert summarize_cell([_row(), _row()])["holds"]
    res = summarize_cell([_row(), _row(**bad)])
    assert not res["holds"] and res["episodes_ok"] == 1


def test_scene_config_and_cells():
    cfg = sensitivity_grid.scene_config("obstacle-behind", {"sim.controller_dt": 0.02})
    assert cfg.obstacles.on_paths == (2,) and cfg.sim.env_dt == pytest.approx(0.06)
    assert sensitivity_grid.scene_config("chain-5").formation.parents == (0, 1, 2, 3, 4)
    with pytest.raises(ValueError, match="scene"):
        sensitivity_grid.scene_config("nowhere")
    axis = next(a for a in sensitivity_grid.AXES if a.key == "bearing_filter_time")
    cell = sensitivity_grid.axis_cell(axis, 0.5, "obstacle-side")
    assert cell.controller_overrides == {"bearing_filter_time": 0.5}
    assert cell.config.obstacles.on_paths == (0,)
    depth = next(a for a in sensitivity_grid.AXES if a.kind == "depth")
    assert sensitivity_grid.axis_cell(depth, 3, "chain").config.num_followers == 3
    m = sensitivity_grid.MAPS[2]
    c = sensitivity_grid.map_cell(m, 1.0, 0.25)
    assert c.config.obstacles.lateral_offset == 1.0
    assert c.controller_overrides == {"bearing_filter_time": 0.25}
    for axis in sensitivity_grid.AXES:  # every default lies on its axis
        assert axis.default in axis.values, axis.name
    assert sensitivity_grid.CANDIDATES[0].name == "default"
    assert not sensitivity_grid.CANDIDATES[0].overrides


def _cand(name, held, ok, z):
    res = {"holds": True, "max_abs_z": {"distance": z}}
    return {"name": name, "cells_held": held, "episodes_ok": ok, "cells": [{"result": res}]}


def test_ranking_and_depth_limit():
    ranked = sensitivity.rank_tunings(
        [_cand("a", 3, 90, 0.5), _cand("b", 4, 80, 0.9), _cand("c", 3, 90, 0.4)]
    )
    assert ranked == ["b", "c", "a"]

    def res(conn, holds=True):
        return {"connected": conn, "episodes": 10, "holds": holds}

    rows = [(1, res(10)), (2, res(10, False)), (3, res(9)), (4, res(10))]
    assert sensitivity.depth_limit(rows, "connected") == 2
    assert sensitivity.depth_limit(rows, "holds") == 1
    assert sensitivity.depth_limit([(2, res(10))]) == 0  # depth 1 missing


def test_paired_counts_per_seed():
    def ep(**kw):
        return {
            "robot_collision": False,
            "obstacle_collision": False,
            "disconnected": False,
            "funnel_violation": False,
            **kw,
        }

    base = {"per_episode": [ep(robot_collision=True), ep(), ep(obstacle_collision=True)]}
    other = {"per_episode": [ep(), ep(robot_collision=True), ep(obstacle_collision=True)]}
    p = sensitivity.paired(base, other)
    assert p["robot_collision"] == {"base": 1, "option": 1, "removed": 1, "introduced": 1}
    assert p["obstacle_collision"] == {"base": 1, "option": 1, "removed": 0, "introduced": 0}


def test_quick_run_end_to_end(tmp_path):
    out, fig = tmp_path / "data", tmp_path / "fig"
    assert sensitivity.main(["--quick", "--out", str(out), "--figures", str(fig)]) == 0
    doc = json.loads((out / "sensitivity.json").read_text())
    assert doc["quick"] and doc["seed"] == 1000 and doc["episodes"] == 2
    assert {"axes", "maps", "tuning", "transient", "depth"} <= set(doc)
    assert doc["cells"] == (
        len(doc["axes"])
        + sum(len(m["cells"]) * len(m["cells"][0]) for m in doc["maps"])
        + sum(len(c["cells"]) for c in doc["tuning"]["candidates"])
        + len(doc["transient"]["cells"])
        + sum(len(c["results"]) for c in doc["transient"]["checks"])
        + len(doc["depth"]["rows"])
        + sum(len(r) for r in doc["depth"]["relax"])
    )
    for row in doc["axes"]:
        assert row["result"]["episodes"] == 2 and row["result"]["seeds"] == [1000, 1001]
    assert doc["tuning"]["recommended"] in doc["tuning"]["ranking"]
    assert "reversal_share" in doc["transient"]["cells"][0]["result"]
    tables = (out / "tables.md").read_text()
    for head in (
        "## One knob at a time",
        "## Maps",
        "## Tuning over the region",
        "## Start transient",
        "## Tree depth",
    ):
        assert head in tables
    pngs = sorted(p.name for p in fig.glob("*.png"))
    assert "sensitivity_axes.png" in pngs and "sensitivity_depth.png" in pngs
    assert "sensitivity_transient.png" in pngs and "sensitivity_tuning.png" in pngs
    assert sum(p.startswith("sensitivity_map_") for p in pngs) == len(doc["maps"])


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert sensitivity.main(["--episodes", "0", "--out", str(tmp_path)]) == 2
    assert "--episodes" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert sensitivity.main(["--quick", "--out", str(blocker / "sub")]) == 2


def test_cli_delegates_the_command():
    from training import cli

    assert cli.DELEGATED["sensitivity"][0] == "training.studies.sensitivity"
