"""The suite's reporting: model selection on validation seeds, the deep-tree report and
the markdown tables."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from training.suite import suite_report
from training.suite.suite_report import (
    VALIDATION_SEED,
    depth_markdown,
    depth_report,
    suite_markdown,
)


def _result(collisions: int, connected: float, error: float) -> dict:
    return {
        "distance_error_rms": error,
        "bearing_error_rms": 0.1,
        "torque_variation": 5.0,
        "connectivity_rate": connected,
        "collision_episodes": collisions,
        "robot_collision_episodes": collisions,
        "obstacle_collision_episodes": 0,
        "funnel_violation_rate": 0.0,
    }


def _fake_runs(tmp_path: Path, canned, monkeypatch) -> Path:
    """A finished run folder per name of ``canned`` under tmp_path/runs (the model file
    holds the run's name) and an export that copies; returns the empty models folder."""

    def fake_export(src, dst):
        dst = Path(dst)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        return dst

    monkeypatch.setattr("training.learning.train.export_model", fake_export)
    for run in canned:
        (tmp_path / "runs" / run).mkdir(parents=True)
        (tmp_path / "runs" / run / "final_model.zip").write_bytes(run.encode())
    models = tmp_path / "models"
    models.mkdir()
    return models


def test_selection_ranks_safety_first_on_validation_seeds_and_ships_the_winner(
    tmp_path: Path, monkeypatch
) -> None:
    canned = {
        "a-s0": _result(0, 1.0, 0.010),
        "a-s1": _result(1, 1.0, 0.001),
        "b-s0": _result(0, 1.0, 0.005),
    }
    seen = []

    def fake_evaluate(policy, cfg, episodes, seed):
        if policy == "ppc":  # the torque budget's reference
            return _result(0, 1.0, 0.02)
        run = Path(policy).parent.name
        seen.append((run, episodes, seed, cfg.name))
        return canned[run]

    monkeypatch.setattr("training.evaluation.evaluate.evaluate", fake_evaluate)
    models = _fake_runs(tmp_path, canned, monkeypatch)
    rec = suite_report.select_and_ship(
        tmp_path / "runs",
        models,
        [("a", "faults-heavy"), ("b", "faults-heavy")],
        seeds=(0, 1, 2),
        episodes=4,
    )
    # a-s1 has the smallest error but a collision: b-s0 wins; a-s2 does not exist
    assert rec["tasks"]["faults-heavy"]["run"] == "b-s0"
    assert (models / "ppo_b.zip").read_bytes() == b"b-s0"
    assert {s[0] for s in seen} == set(canned)
    assert all(s[1:] == (4, VALIDATION_SEED, "faults-heavy") for s in seen)
    on_disk = json.loads((models / "selection.json").read_text())
    assert on_disk["validation_seeds"] == [VALIDATION_SEED, VALIDATION_SEED + 3]
    assert len(on_disk["tasks"]["faults-heavy"]["candidates"]) == 3


def test_ship_one_task_keeps_the_others_and_one_model_per_task(tmp_path: Path, monkeypatch) -> None:
    """``tasks=``: only that task is selected again; the other task's entry and model stay;
    the task's previous model (another configuration) is removed with its sidecar."""
    canned = {"a-s0": _result(0, 1.0, 0.010), "b-s0": _result(0, 1.0, 0.005)}
    monkeypatch.setattr(
        "training.evaluation.evaluate.evaluate",
        lambda policy, cfg, episodes, seed: (
            _result(0, 1.0, 0.02) if policy == "ppc" else canned[Path(policy).parent.name]
        ),
    )
    models = _fake_runs(tmp_path, canned, monkeypatch)
    for name in ("ppo_a.zip", "ppo_a.json", "ppo_other.zip"):
        (models / name).write_text("old")
    other = {"shipped": "ppo_other.zip", "run": "other-s0", "candidates": []}
    before = {"tasks": {"faults-heavy": {"shipped": "ppo_a.zip"}, "default": other}}
    (models / "selection.json").write_text(json.dumps(before))
    plan = [("a", "faults-heavy"), ("b", "faults-heavy"), ("other", "default")]
    rec = suite_report.select_and_ship(
        tmp_path / "runs", models, plan, seeds=(0,), episodes=2, tasks=["faults-heavy"]
    )
    assert rec["tasks"]["default"] == other and rec["tasks"]["faults-heavy"]["run"] == "b-s0"
    assert sorted(p.name for p in models.iterdir()) == [
        "ppo_b.zip",
        "ppo_other.zip",
        "selection.json",
    ]
    with pytest.raises(ValueError, match=r"\['large'\] have no configuration"):
        suite_report.select_and_ship(tmp_path / "runs", models, plan, (0,), tasks=["large"])


def test_ship_keep_absent_compares_with_the_recorded_scores(tmp_path: Path, monkeypatch) -> None:
    """``keep_absent``: a run lost from ``out`` competes with its recorded score; when it
    still wins (the shipped one) its model stays untouched, when a present run beats it the
    present one ships; a recorded winner that is not the shipped run raises."""
    canned = {"b-s0": _result(0, 1.0, 0.005)}
    monkeypatch.setattr(
        "training.evaluation.evaluate.evaluate",
        lambda policy, cfg, episodes, seed: (
            _result(0, 1.0, 0.02) if policy == "ppc" else canned[Path(policy).parent.name]
        ),
    )
    models = _fake_runs(tmp_path, canned, monkeypatch)
    (models / "ppo_a.zip").write_text("the shipped a-s0")
    plan = [("a", "faults-heavy"), ("b", "faults-heavy")]

    def recorded(score: float, run: str = "a-s0") -> None:
        entry = {"run": run, "config": run[0], "score": [0.0, score]}
        previous = {"shipped": "ppo_a.zip", "run": "a-s0", "candidates": [entry]}
        (models / "selection.json").write_text(json.dumps({"tasks": {"faults-heavy": previous}}))

    def ship(keep_absent: bool = True) -> dict:
        return suite_report.select_and_ship(
            tmp_path / "runs", models, plan, seeds=(0,), episodes=2, keep_absent=keep_absent
        )

    recorded(-1.0)  # the absent a-s0 scored better than b-s0 will
    rec = ship()["tasks"]["faults-heavy"]
    assert rec["run"] == "a-s0" and rec["shipped"] == "ppo_a.zip"
    assert [(c["run"], c.get("recorded", False)) for c in rec["candidates"]] == [
        ("a-s0", True),
        ("b-s0", False),
    ]
    assert (models / "ppo_a.zip").read_text() == "the shipped a-s0"
    assert not (models / "ppo_b.zip").exists()
    recorded(1.0)  # now b-s0 is better: it ships and a's model goes
    assert ship()["tasks"]["faults-heavy"]["run"] == "b-s0"
    assert (models / "ppo_b.zip").read_bytes() == b"b-s0" and not (models / "ppo_a.zip").exists()
    recorded(-1.0)  # without the flag an absent run is not a candidate
    assert [c["run"] for c in ship(False)["tasks"]["faults-heavy"]["candidates"]] == ["b-s0"]
    (models / "ppo_a.zip").write_text("the shipped a-s0")
    plan.append(("c", "faults-heavy"))
    recorded(-2.0, run="c-s0")  # recorded, absent and better, but not the shipped run
    with pytest.raises(ValueError, match="c-s0 wins on its recorded score"):
        ship()


def test_depth_report_runs_chains_and_large_with_their_depths() -> None:
    doc = depth_report(["ppc"], depths=[2, 3], episodes=1, overrides={"sim.duration": 0.5})
    assert {k: (c["followers"], c["depth"]) for k, c in doc["cases"].items()} == {
        "chain-2": (2, 2),
        "chain-3": (3, 3),
        "large": (16, 8),
    }
    table = depth_markdown(doc)
    assert table.count("\n") == 4  # header, rule, three rows
    assert "| chain-3 | 3 | PPC |" in table


def test_suite_markdown_counts_episodes_and_shows_paired_spreads() -> None:
    doc = {
        "tasks": {
            "obstacle-behind": {
                "episodes": 32,
                "seed": 0,
                "headline": ["robot_collision_episodes", "connectivity_rate", "distance_error_rms"],
                "results": {
                    "ppc": _result(12, 0.5, 0.03),
                    "ppc+offset": _result(0, 1.0, 0.02),
                    "ref-s0": _result(1, 1.0, 0.01),
                },
                "configs": {
                    "ref": {
                        "seeds": [0],
                        "wall_clock_s": [600.0],
                        "timesteps": [5.9e6],
                        "paired_vs_ppc": {
                            "distance_error_rms": {
                                "mean": -0.02,
                                "min": -0.02,
                                "max": -0.02,
                                "n": 1,
                            },
                            "torque_variation": {"n": 0},
                        },
                    }
                },
            }
        }
    }
    text = suite_markdown(doc)
    assert "| PPC | 12/32 | 16/32 | 0.03 |" in text
    assert "| PPC + constant offset (joint search) | 0/32 | 32/32 | 0.02 |" in text
    assert "| ref | 1 | -0.02 (-0.02, -0.02) | - | 10 | 5.9 |" in text
    assert "pairs" not in text  # no pooled differences in this document


def test_pooled_paired_differences_over_seeds_and_episodes() -> None:
    from training.suite.cli import _pooled

    base = {"per_episode": [{"seed": s, "d": 1.0} for s in range(4)]}
    runs = [
        {"per_episode": [{"seed": s, "d": 1.0 - 0.1 * (k + 1)} for s in range(4)]} for k in range(2)
    ]
    runs[1]["per_episode"][3]["d"] = None  # an episode without a value is left out
    p = _pooled(runs, base, "d")
    assert p["n"] == 7
    assert abs(p["mean"] - (4 * -0.1 + 3 * -0.2) / 7) < 1e-12
    assert -0.2 - 1e-12 <= p["ci95"][0] <= p["mean"] <= p["ci95"][1] <= -0.1 + 1e-12
    doc = {
        "tasks": {
            "faults-heavy": {
                "episodes": 4,
                "seed": 0,
                "headline": ["distance_error_rms"],
                "results": {"ppc": {"distance_error_rms": 1.0}},
                "configs": {
                    "ref": {
                        "seeds": [0, 1],
                        "wall_clock_s": [60.0, 60.0],
                        "timesteps": [1e6, 1e6],
                        "paired_vs_ppc": {
                            "distance_error_rms": {"n": 0},
                            "torque_variation": {"n": 0},
                        },
                        "pooled_vs_ppc": {
                            "distance_error_rms": p,
                            "torque_variation": {"n": 0},
                            "success": p,
                        },
                        "pooled_vs_offset": {"slot_error_rms": p},
                    }
                },
            }
        }
    }
    row = next(ln for ln in suite_markdown(doc).splitlines() if ln.startswith("| ref | 7 |"))
    # success and distance vs the PPC, slot vs the offset rung; the rest has no pairs
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert [c.startswith("-0.1") for c in cells[2:]] == [
        True,
        False,
        True,
        False,
        False,
        True,
        False,
    ]
    assert cells[3] == cells[5] == cells[6] == cells[8] == "-"  # loop and ceiling: no pairs


@pytest.mark.parametrize("bad", ["missing.json", "notjson.json"])
def test_table_command_names_the_unreadable_file(tmp_path: Path, bad: str, capsys) -> None:
    from training.suite.cli import main

    (tmp_path / "notjson.json").write_text("{")
    with pytest.raises(SystemExit):
        main(["table", "--json", str(tmp_path / bad)])
    assert f"--json {tmp_path / bad}: not a readable JSON document" in capsys.readouterr().err


def test_table_prints_every_document_of_tasks_evaluated_apart(tmp_path: Path, capsys) -> None:
    from training.suite.cli import main

    for task in ("faults-heavy", "obstacle-behind"):
        doc = {
            "tasks": {
                task: {
                    "episodes": 2,
                    "seed": 500000,
                    "headline": ["success_rate"],
                    "results": {"ppc": {"success_rate": 0.5}},
                    "configs": {},
                }
            }
        }
        (tmp_path / f"{task}.json").write_text(json.dumps(doc))
    assert (
        main(
            [
                "table",
                "--json",
                str(tmp_path / "faults-heavy.json"),
                "--json",
                str(tmp_path / "obstacle-behind.json"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert out.index("**`faults-heavy`**") < out.index("**`obstacle-behind`**")
    assert out.count("| PPC | 1/2 |") == 2
    assert not out.startswith("#")  # no heading unless asked
    args = ["table", "--json", str(tmp_path / "faults-heavy.json")]
    assert main([*args, "--title", "Every table", "--note", "From the JSON."]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# Every table\n\nFrom the JSON.\n\n**`faults-heavy`**")
