"""The generalisation table: its conditions build for every task, each changes what it
says, a policy's home task is read from its files, and the table shows every condition."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import training
from formation_env.tasks import TASKS, get_task
from training.studies.generalisation import (
    conditions,
    generalisation_markdown,
    home_task,
)

MODELS = Path(training.__file__).resolve().parent / "models"  # the installed package


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_condition_builds_and_changes_one_thing(task: str) -> None:
    home = get_task(task).config()
    conds = conditions(task)
    assert {t for label, t, _ in conds if label.startswith("task ")} == set(TASKS) - {task}
    built = {}
    for label, t, ov in conds:
        try:
            built[label] = get_task(t).config(**ov)
        except ValueError as exc:  # recorded as the condition's error, naming the field
            assert label == "two followers" and "obstacles.on_paths" in str(exc), (label, exc)
    assert built["faults off"].faults.kind == "none"
    assert built["faults harsher"].faults.effectiveness_floor == 0.2
    assert built["leader figure eight"].leader.kind == "figure_eight"
    wider = built["formation 25 % wider"].formation.distance
    assert wider == pytest.approx([1.25 * d for d in home.formation.distance])
    if "two followers" in built:
        assert built["two followers"].num_followers == 2
    assert built["faults off"].formation == home.formation  # one change only


def test_home_task_from_a_sidecar_and_from_a_policy_file(tmp_path: Path) -> None:
    assert home_task(str(MODELS / "ladder_pi_loop_large.json")) == "large"
    model = tmp_path / "m.zip"
    model.write_bytes(b"")
    model.with_suffix(".json").write_text(
        json.dumps({"action_mode": "reference", "scenario": "obstacle-behind"})
    )
    assert home_task(str(model)) == "obstacle-behind"
    model.with_suffix(".json").write_text(json.dumps({"scenario": "my-file.yaml"}))
    with pytest.raises(ValueError, match="m.zip: its training task 'my-file.yaml'"):
        home_task(str(model))


def test_the_table_has_a_row_per_condition_and_the_base_rung_column() -> None:
    row = {
        "success_rate": 0.5,
        "slot_error_rms": 0.61,
        "robot_collision_episodes": 1,
        "obstacle_collision_episodes": 0,
    }
    doc = {
        "episodes": 4,
        "split": "test",
        "policies": {
            "runs/a.zip": {
                "home_task": "faults-heavy",
                "conditions": {
                    "faults off": {
                        "results": {
                            "policy": row,
                            "ppc": {**row, "success_rate": 1.0},
                            "base rung": {**row, "slot_error_rms": 0.7},
                        }
                    },
                    "two followers": {"error": "formation.parents: bad"},
                },
            }
        },
    }
    text = generalisation_markdown(doc)
    assert "success: base rung" in text
    assert "| faults off | 2/4 | 4/4 | 2/4 | 0.61 | 0.61 | 0.7 | 1 / 0 | 1 / 0 |" in text
    assert "| two followers | n/a: formation.parents: bad |" in text
