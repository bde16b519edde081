"""Results stay bit for bit what they were when tests/golden_digests.json was recorded
(see tests/golden.py: a refactoring must not change a single episode)."""

from __future__ import annotations

import json

import golden  # tests/golden.py, beside this file
import pytest

pytest.importorskip("numba")  # the digests cover the compiled paths

RECORD = json.loads(golden.PATH.read_text())


def _same_platform() -> bool:
    return golden.versions() == RECORD["versions"]


@pytest.mark.skipif(not _same_platform(), reason=(
    f"golden digests were recorded with {RECORD['versions']}; bit-for-bit results are "
    "only comparable under the same versions"))
@pytest.mark.parametrize("case", golden.cases(), ids=lambda c: c[0])
def test_episodes_are_bit_for_bit_the_recorded_ones(case):
    label, preset, overrides, controller, actions, fast = case
    assert label in RECORD["digests"], f"{label}: not recorded (python tests/golden.py --write)"
    assert golden.digest(preset, overrides, controller, actions, fast) == \
        RECORD["digests"][label], label


def test_every_recorded_case_is_still_computed():
    assert sorted(RECORD["digests"]) == sorted(c[0] for c in golden.cases())
