"""Every shipped learned model, on its own task: the episodes recorded when it was shipped
(``training/models/shipped_checks.json``, written by ``python -m training.suite ship``) come
out the same. Success and each kind of collision exactly; the continuous metrics to a
relative 1e-4 (whole closed-loop episodes through a float32 network: a different CPU may
round the network differently, see docs/reproducibility.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import training  # noqa: E402
from formation_env.tasks import get_task  # noqa: E402
from training.evaluation.evaluate import evaluate  # noqa: E402
from training.suite.suite_report import CHECK_KEYS, SHIPPED_CHECKS  # noqa: E402

MODELS = (
    Path(training.__file__).resolve().parent / "models"
)  # the installed package (CI: the wheel)
RECORD = json.loads((MODELS / SHIPPED_CHECKS).read_text())
EXACT = ("seed", "success", "robot_collision", "obstacle_collision", "connected")


def test_every_shipped_model_has_a_record() -> None:
    assert {p.name for p in MODELS.glob("ppo_*.zip")} == set(RECORD["models"])


@pytest.mark.parametrize("name", sorted(RECORD["models"]))
def test_a_shipped_model_gives_its_recorded_episodes(name: str) -> None:
    entry = RECORD["models"][name]
    result = evaluate(
        str(MODELS / name), get_task(entry["task"]).config(), RECORD["episodes"], RECORD["seed"]
    )
    got = [{k: row[k] for k in CHECK_KEYS} for row in result["per_episode"]]
    want = entry["per_episode"]
    assert [{k: r[k] for k in EXACT} for r in got] == [{k: r[k] for k in EXACT} for r in want]
    for g, w in zip(got, want, strict=True):
        for key in set(CHECK_KEYS) - set(EXACT):
            assert g[key] == pytest.approx(w[key], rel=1e-4, abs=1e-9), (name, g["seed"], key)
