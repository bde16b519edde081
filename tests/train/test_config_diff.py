"""training.common.config_diff names every field in which an evaluated scenario differs from a
model's training scenario."""

from __future__ import annotations

import warnings

import pytest

from formation_env.presets import get_preset
from training.common.config_diff import (
    TrainingConfigWarning,
    config_differences,
    describe,
    flat_config,
    warn_differences,
)


def test_same_scenario_has_no_difference():
    assert config_differences(get_preset("faults-heavy"), get_preset("faults-heavy")) == {}
    flat = flat_config(get_preset("default"))
    assert "faults.kind" in flat and "formation.distance" in flat and "name" in flat


def test_every_changed_field_is_named_with_both_values():
    trained = get_preset("faults-heavy")
    evaluated = trained.replace(
        **{"faults.kind": "none", "sim.duration": 10.0, "formation.distance": [3.0, 3.0, 2.5]}
    )
    diff = config_differences(trained, evaluated)
    assert set(diff) == {"faults.kind", "sim.duration", "formation.distance"}
    assert diff["faults.kind"][1] == "none" and diff["sim.duration"] == [trained.sim.duration, 10.0]
    line = describe(diff, "model.zip")
    assert line.startswith("model.zip:") and "3 field(s)" in line and "faults.kind" in line


def test_another_preset_differs_in_its_fields_not_only_its_name():
    diff = config_differences(get_preset("default"), get_preset("large"))
    assert "name" not in diff and any(k.startswith("formation.") for k in diff)


def test_warning_only_when_something_differs():
    cfg = get_preset("default")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert warn_differences(cfg, cfg, "m") == {}
        assert warn_differences(None, cfg, "m") == {}
    with pytest.warns(TrainingConfigWarning, match="leader"):
        warn_differences(cfg, cfg.replace(**{"leader.speed": 0.7}), "m")


def test_formation_eval_names_what_differs_from_a_models_training_scenario():
    pytest.importorskip("stable_baselines3")
    from pathlib import Path

    import training
    from formation_env.tasks import get_task
    from training.evaluation.evaluate import evaluate

    model = Path(training.__file__).parent / "models" / "ppo_base_faults_heavy.zip"
    task = get_task("faults-heavy")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # on its own task: no warning at all
        same = evaluate(str(model), task.config(), 1, 0)
    assert same["training_config_differences"] == {}
    with pytest.warns(TrainingConfigWarning, match="faults.kind 'random' -> 'none'"):
        moved = evaluate(
            str(model), task.config(), 1, 0, overrides={"faults.kind": "none", "sim.duration": 2.0}
        )
    assert set(moved["training_config_differences"]) == {"faults.kind", "sim.duration"}
