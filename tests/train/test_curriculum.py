"""The training curriculum (training/learning/curriculum.py): its config checks, the stage a run is
in, the episodes each stage samples, and a run cut at a stage boundary that resumes bit
for bit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from resume_cut import assert_same_final_policy, train_whole_and_cut  # noqa: E402  (tests/resume_cut.py)

import formation_env.core as core  # noqa: E402
import training  # noqa: E402
from training.learning import train as train_mod  # noqa: E402
from training.learning.curriculum import check_curriculum, stage_index, stage_overrides  # noqa: E402
from training.learning.ppo import load_run_config, resolve_run_config  # noqa: E402

TINY = Path(training.__file__).resolve().parent / "configs" / "tiny.yaml"
STAGES = [
    {"until": 0.25, "overrides": {"obstacles.stagger": 8.0}},
    {"until": 0.5, "overrides": {"obstacles.stagger": 4.0}},
]


def test_the_stage_follows_the_fraction_of_the_budget():
    assert [stage_index(STAGES, t, 1000) for t in (0, 249, 250, 499, 500, 1000)] == [
        0,
        0,
        1,
        1,
        2,
        2,
    ]
    assert stage_overrides(STAGES, 260, 1000) == {"obstacles.stagger": 4.0}
    assert stage_overrides(STAGES, 500, 1000) == {}
    assert stage_overrides([], 0, 1000) == {}


@pytest.mark.parametrize(
    ("stages", "message"),
    [
        ({"until": 0.5}, "curriculum.stages must be a list"),
        ([{"until": 0.5}], r"curriculum.stages\[0\] must be a mapping of until and overrides"),
        ([{"until": 0.0, "overrides": {}}], r"stages\[0\].until must be a number in \(0, 1\]"),
        ([{"until": 1.5, "overrides": {}}], r"stages\[0\].until"),
        ([{"until": True, "overrides": {}}], r"stages\[0\].until"),
        (
            [{"until": 0.5, "overrides": {}}, {"until": 0.5, "overrides": {}}],
            r"stages\[1\].until must be a number in \(0.5, 1\]",
        ),
        (
            [{"until": 0.5, "overrides": {"sim.duration": 1.0}}],
            r"stages\[0\].overrides: .*'sim.duration' is not read by the sampling alone",
        ),
        (
            [{"until": 0.5, "overrides": {"obstacles.stagger": -2.0}}],
            r"stages\[0\].overrides: .*obstacles.stagger",
        ),
    ],
)
def test_bad_curricula_name_the_field(stages, message):
    with pytest.raises(ValueError, match=message):
        resolve_run_config({"curriculum": {"stages": stages}})


def test_a_checked_curriculum_is_plain_data():
    assert check_curriculum({"stages": STAGES}) == STAGES
    assert resolve_run_config({})["curriculum"] == {"stages": []}


def _config(tmp_path: Path, stages) -> Path:
    """tiny.yaml on obstacles-simultaneous (2 s episodes: resets at env steps 40, 80 and
    120 of the 128 the 4 rollouts take) with ``stages``."""
    cfg = load_run_config(TINY)
    cfg["env"]["scenario"] = "obstacles-simultaneous"
    cfg["env"]["scenario_overrides"] = {"sim.duration": 2.0, "termination.on_collision": False}
    cfg["curriculum"] = {"stages": stages}
    path = tmp_path / "cur.yaml"
    path.write_text(json.dumps(cfg))  # JSON is YAML
    return path


def test_each_stage_samples_its_episodes(tmp_path, monkeypatch):
    sampled = []
    real = core.sample_batch

    def record(config, seeds):
        sampled.append((config.obstacles.stagger, len(seeds)))
        return real(config, seeds)

    monkeypatch.setattr(core, "sample_batch", record)
    out = tmp_path / "run"
    args = ["--config", str(_config(tmp_path, STAGES)), "--out", str(out), "--no-progress"]
    assert train_mod.main(args) == 0
    # rollouts start at 0, 384, 768 and 1152 timesteps (env steps 0, 32, 64, 96): the first
    # episodes in stage 0, the resets at step 40 in stage 1, those at 80 and 120 the task's
    assert sampled == [(8.0, 4), (4.0, 4), (0.0, 4), (0.0, 4)]
    assert json.loads((out / "final_model.json").read_text())["scenario_overrides"] == {
        "sim.duration": 2.0,
        "termination.on_collision": False,
    }  # evaluation runs the task, not a stage


def test_a_run_cut_at_a_stage_boundary_resumes_bit_for_bit(tmp_path, monkeypatch):
    config = _config(tmp_path, [{"until": 0.5, "overrides": {"obstacles.stagger": 8.0}}])
    # cut after the checkpoint at 768 timesteps, where stage 0 ends
    whole, cut = train_whole_and_cut(config, tmp_path, monkeypatch, checkpoints=2)
    assert_same_final_policy(whole, cut)
