"""Evaluation sweeps: the sweep file is validated once; on a local Ray instance
a sweep's per-episode rows and summaries equal ``formation eval`` on the same seeds
exactly; an interrupted sweep resumes without recomputing or losing finished cells.

The tests that need Ray are marked ``ray`` and skip themselves when it is not installed
(``pip install 'formation-env[ray]'``); the validation tests run everywhere.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from training.evaluation.evaluate import evaluate, jsonable
from training.sweeps.sweep import (
    RESULTS_FILE,
    ResultsStore,
    SweepConfig,
    cell_id,
    group_cells,
    run_sweep,
    summary_document,
    sweep_config_from_dict,
    write_outputs,
)

SHORT = {"sim.duration": 2.0}
GRID: dict[str, Any] = {
    "name": "t",
    "grid": {
        "policies": ["ppc", "zero"],
        "scenarios": ["default", "obstacles"],
        "overrides": {"short": SHORT},
        "seed": 3,
        "episodes": 4,
        "episodes_per_cell": 2,
    },
    # an explicit cell of its own group, batched one episode at a time
    "cells": [
        {
            "policy": "classical",
            "scenario": "default",
            "seed": 10,
            "episodes": 3,
            "overrides": {"sim.duration": 1.5},
            "label": "x",
        }
    ],
}


def _config(**changes: Any) -> SweepConfig:
    return sweep_config_from_dict({**GRID, **changes})


def _dumps(x: Any) -> str:
    return json.dumps(jsonable(x), sort_keys=True)


# --------------------------------------------------------------------------- validation
def test_grid_expands_to_cells_in_order_with_contiguous_groups() -> None:
    cfg = _config()
    assert len(cfg.cells) == 2 * 2 * 2 + 1
    first = cfg.cells[0]
    assert (first.policy, first.scenario, first.seed, first.episodes, first.label) == (
        "ppc",
        "default",
        3,
        2,
        "short",
    )
    assert dict(first.overrides) == SHORT
    groups = group_cells(cfg.cells)
    assert len(groups) == 5
    assert [c.seed for c in groups[first.group]] == [3, 5]


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"bogus": 1}, "unknown: ['bogus']"),
        ({"batch_size": 0}, "sweep.batch_size"),
        ({"cpus_per_task": 0}, "sweep.cpus_per_task"),
        (
            {"cells": [{"policy": "nope", "scenario": "default", "episodes": 1}]},
            "sweep.cells[0].policy",
        ),
        (
            {"cells": [{"policy": "ppc", "scenario": "default", "episodes": 0}]},
            "sweep.cells[0].episodes",
        ),
        (
            {
                "cells": [
                    {
                        "policy": "ppc",
                        "scenario": "default",
                        "episodes": 1,
                        "overrides": {"sim.durration": 1},
                    }
                ]
            },
            "sweep.cells[0].overrides",
        ),
        (
            {"cells": [{"policy": "ppc", "scenario": "nowhere", "episodes": 1}]},
            "sweep.cells[0].scenario: scenario must be",
        ),
        (
            {"cells": [{"policy": "ppc", "scenario": "default", "episodes": 1, "seeed": 2}]},
            "unknown: ['seeed']",
        ),
    ],
)
def test_bad_sweep_files_name_the_field(changes: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError) as info:
        _config(**changes)
    assert message in str(info.value)


def test_overlapping_or_gapped_seeds_in_a_group_are_errors() -> None:
    cell = {
        "policy": "classical",
        "scenario": "default",
        "overrides": {"sim.duration": 1.5},
        "label": "x",
    }
    with pytest.raises(ValueError, match="repeated episodes"):
        _config(cells=[{**cell, "seed": 10, "episodes": 3}, {**cell, "seed": 12, "episodes": 2}])
    with pytest.raises(ValueError, match="contiguous"):
        _config(cells=[{**cell, "seed": 10, "episodes": 3}, {**cell, "seed": 20, "episodes": 2}])
    # another label makes another group: fine
    _config(
        cells=[
            {**cell, "seed": 10, "episodes": 3},
            {**cell, "seed": 20, "episodes": 2, "label": "y"},
        ]
    )


def test_cell_ids_are_stable_and_depend_on_what_changes_results() -> None:
    a, b = _config(), _config()
    ids = [cell_id(c) for c in a.cells]
    assert ids == [cell_id(c) for c in b.cells]
    assert len(set(ids)) == len(ids)
    assert [cell_id(c) for c in _config(batch_size=1).cells] == ids  # no effect on results
    grid = {**GRID["grid"], "overrides": {"short": {"sim.duration": 2.5}}}
    assert cell_id(_config(grid=grid).cells[0]) != ids[0]


def test_store_drops_a_torn_last_line(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / RESULTS_FILE)
    store.append({"cell_id": "a", "x": float("nan")})
    store.append({"cell_id": "b", "x": float("inf")})
    with open(store.path, "ab") as fh:
        fh.write(b'{"cell_id": "c", "x"')  # a crash inside the write
    got = store.load()
    assert list(got) == ["a", "b"] and got["b"]["x"] == float("inf")
    assert store.path.read_bytes().endswith(b"\n")
    store.append({"cell_id": "c", "x": 1})
    assert list(store.load()) == ["a", "b", "c"]


# --------------------------------------------------------------------------- on Ray
@pytest.fixture(scope="module")
def ray_local():
    """One local Ray instance with 2 CPUs for the module (the sweep reuses it)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def full_sweep(ray_local, tmp_path_factory) -> tuple[SweepConfig, Path, Any]:
    cfg = _config()
    out = tmp_path_factory.mktemp("sweep")
    outcome = run_sweep(cfg, out, verbose=False)
    return cfg, out, outcome


@pytest.mark.ray
def test_sweep_equals_formation_eval_on_the_same_seeds(full_sweep) -> None:
    cfg, out, outcome = full_sweep
    assert len(outcome.ran) == len(cfg.cells) and not outcome.skipped
    doc = write_outputs(cfg, out, outcome.records, command="test")
    assert not doc["incomplete"] and len(doc["results"]) == 5
    for res, grp, cells in zip(
        doc["results"], doc["groups"], group_cells(cfg.cells).values(), strict=True
    ):
        seed, episodes = cells[0].seed, sum(c.episodes for c in cells)
        ev = evaluate(grp["policy"], grp["scenario"], episodes, seed, overrides=grp["overrides"])
        assert _dumps(res["per_episode"]) == _dumps(ev["per_episode"])
        assert _dumps(res) == _dumps(ev), grp  # every summary number, bit for bit
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["results"] == doc["results"]
    assert on_disk["version"] and on_disk["code"]["source_sha256"]
    lines = (out / "episodes.csv").read_text().splitlines()
    assert len(lines) == 1 + 2 * 2 * 4 + 3


@pytest.mark.ray
def test_rerun_recomputes_nothing(full_sweep) -> None:
    cfg, out, first = full_sweep
    again = run_sweep(cfg, out, verbose=False)
    assert again.ran == () and set(again.skipped) == set(first.ran)
    assert _dumps(again.records) == _dumps(first.records)
    assert len((out / RESULTS_FILE).read_text().splitlines()) == len(cfg.cells)


@pytest.mark.ray
def test_interrupted_sweep_resumes_and_loses_nothing(full_sweep, tmp_path: Path) -> None:
    cfg, _, reference = full_sweep
    seen: list[str] = []

    def interrupt_after_three(rec: dict[str, Any]) -> None:
        seen.append(rec["cell_id"])
        if len(seen) == 3:
            raise KeyboardInterrupt("simulated Ctrl-C")

    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfg, tmp_path, on_record=interrupt_after_three, verbose=False)
    on_disk = ResultsStore(tmp_path / RESULTS_FILE).load()
    assert list(on_disk) == seen  # every finished cell was written as it came
    partial = summary_document(cfg, on_disk)
    assert partial["incomplete"]
    resumed = run_sweep(cfg, tmp_path, verbose=False)
    assert set(resumed.skipped) == set(seen)
    assert set(resumed.ran) == {cell_id(c) for c in cfg.cells} - set(seen)
    assert _dumps(summary_document(cfg, resumed.records)["results"]) == _dumps(
        summary_document(cfg, reference.records)["results"]
    )


@pytest.mark.ray
def test_formation_sweep_command(ray_local, tmp_path: Path, capsys) -> None:
    import yaml

    from training.cli import main

    path = tmp_path / "s.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "cli",
                "cells": [
                    {
                        "policy": "ppc",
                        "scenario": "default",
                        "seed": 0,
                        "episodes": 2,
                        "overrides": SHORT,
                    }
                ],
            }
        )
    )
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    assert "ppc" in text and "ran 1 cells" in text
    assert main(["sweep", "--config", str(path), "--out", str(tmp_path / "o")]) == 0
    assert "nothing recomputed" in capsys.readouterr().out
    doc = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert _dumps(doc["results"][0]) == _dumps(evaluate("ppc", "default", 2, 0, overrides=SHORT))


@pytest.mark.ray
def test_a_failing_cell_is_a_message_and_keeps_the_finished_cells(
    ray_local, tmp_path: Path, capsys
) -> None:
    import yaml

    from training.cli import main

    not_a_model = tmp_path / "empty_folder"
    not_a_model.mkdir()
    path = tmp_path / "s.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "bad",
                "cells": [
                    {"policy": "zero", "scenario": "default", "episodes": 1, "overrides": SHORT},
                    {
                        "policy": str(not_a_model),
                        "scenario": "default",
                        "episodes": 1,
                        "overrides": SHORT,
                    },
                ],
            }
        )
    )
    assert (
        main(["sweep", "--config", str(path), "--out", str(tmp_path / "o"), "--max-in-flight", "1"])
        == 1
    )
    err = capsys.readouterr().err
    assert "failed" in err and "RLlib checkpoint folder" in err and "run the same command" in err
    assert len(ResultsStore(tmp_path / "o" / RESULTS_FILE).load()) == 1  # the zero cell
