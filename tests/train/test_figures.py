"""The figures of a recorded episode: every file written, and the same bytes whether a
worker process draws some of them or this process draws them all."""

from __future__ import annotations

import pytest

from training.evaluation import figures
from training.evaluation.evaluate import evaluate


@pytest.fixture(scope="module")
def record():
    return evaluate(
        "ppc", "obstacles", episodes=1, seed=1, record=True, overrides={"sim.duration": 3.0}
    )["record"]


def test_figures_with_a_worker_are_the_files_drawn_alone(record, tmp_path):
    pytest.importorskip("PIL")
    alone = figures.write_figures(record, tmp_path / "alone")
    worker = figures.start_worker()
    if worker is None:  # one CPU: nothing to compare
        pytest.skip("no worker process on this machine")
    try:
        shared = figures.write_figures(record, tmp_path / "shared", worker=worker)
    finally:
        worker.shutdown()
    assert (
        list(alone)
        == list(shared)
        == ["trajectories", "errors", "torques", "estimates", "animation"]
    )
    for name in alone:
        for a, b in zip(alone[name], shared[name], strict=True):
            assert a.name == b.name and a.stat().st_size > 0
            assert a.read_bytes() == b.read_bytes(), name
