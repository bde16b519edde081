"""Recorded episodes are reproduced on any machine to the stated tolerance (tests/golden.py:
RTOL/ATOL per step, LONG_RTOL for whole episodes; docs/reproducibility.md). Nothing here
skips: a case that cannot be computed or compared fails, naming it."""

from __future__ import annotations

import golden  # tests/golden.py, beside this file
import numpy as np
import pytest

RECORD = golden.load()
# cases run again on the other engine: the numpy reference engine must land on the
# compiled engine's record (and the reverse) within the same tolerance
CROSS_ENGINE = (
    "faults-heavy/reference-ppc",
    "obstacles-simultaneous/residual-ppc",
    "default/residual-ppc-numpy",
)


@pytest.mark.parametrize("case", golden.cases(), ids=lambda c: c[0])
def test_episode_steps_match_the_record(case):
    label, preset, overrides, controller, actions, fast = case
    assert label in RECORD, f"{label}: not recorded (python tests/golden.py --write)"
    problems = golden.differences(
        golden.record(preset, overrides, controller, actions, fast), RECORD[label]
    )
    assert not problems, f"{label}: " + "; ".join(problems)


@pytest.mark.parametrize("preset", golden.long_presets())
def test_whole_episode_statistics_match_the_record(preset):
    label = f"long/{preset}"
    assert label in RECORD, f"{label}: not recorded (python tests/golden.py --write)"
    problems = golden.differences(golden.record_long(preset), RECORD[label], rtol=golden.LONG_RTOL)
    assert not problems, f"{label}: " + "; ".join(problems)


@pytest.mark.parametrize("label", CROSS_ENGINE)
def test_the_other_engine_lands_on_the_record(label):
    (case,) = [c for c in golden.cases() if c[0] == label]
    _, preset, overrides, controller, actions, fast = case
    got = golden.record(preset, overrides, controller, actions, not fast)
    problems = golden.differences(got, RECORD[label])
    assert not problems, f"{label} on the {'numpy' if fast else 'compiled'} engine: " + "; ".join(
        problems
    )


def test_every_recorded_case_is_still_computed():
    computed = [c[0] for c in golden.cases()] + [f"long/{p}" for p in golden.long_presets()]
    assert sorted(RECORD) == sorted(computed)


def test_the_comparison_fails_outside_the_tolerance():
    """The check can fail: a recorded float moved by 10x the tolerance, a flipped flag, a
    changed shape and a missing array are each reported, by name."""
    want = RECORD["default/residual-ppc"]
    got = {k: v.copy() for k, v in want.items()}
    assert golden.differences(got, want) == []
    got["distance_error"][5, 0, 1] += 10 * (
        golden.ATOL + golden.RTOL * abs(want["distance_error"][5, 0, 1])
    )
    got["collision"][3, 1, 0] = ~got["collision"][3, 1, 0]
    got["reward"] = got["reward"][:-1]
    del got["stats.peak_torque"]
    problems = golden.differences(got, want)
    assert len(problems) == 4, problems
    assert [p.split(":")[0] for p in problems] == [
        "stats.peak_torque",
        "collision",
        "distance_error",
        "reward",
    ]
    # inside the tolerance passes
    within = {k: v.copy() for k, v in want.items()}
    within["distance_error"] = within["distance_error"] * (1 + golden.RTOL / 10)
    assert golden.differences(within, want) == []


def test_recorded_episodes_are_not_trivial():
    """The record covers what it claims: steps of every case, events that happen, floats
    that move (a record of zeros would pass any comparison)."""
    for label, arrays in RECORD.items():
        if label.startswith("long/"):
            assert int(arrays["steps"]) >= 100, label
            continue
        assert arrays["distance_error"].shape[0] == golden.STEPS, label
        assert np.ptp(arrays["observation"]) > 0, label
    short = [a for k, a in RECORD.items() if not k.startswith("long/")]
    whole = [a for k, a in RECORD.items() if k.startswith("long/")]
    assert any(a["truncated"].any() and a["reset_observation"].any() for a in short)
    assert any(a["funnel_violation"].any() for a in short)
    assert any(a["stats.ever_collided"].any() for a in whole)
    assert any(a["stats.ever_obstacle_hit"].any() for a in whole)
