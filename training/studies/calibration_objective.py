"""The score ``formation calibrate`` ranks candidates by (:func:`objective`, smaller is
better): with a success metric in the evaluation rows the success rate first, then safety,
a torque-variation penalty when asked for, and the slot error; otherwise
:func:`training.evaluation.offset_policy.score`. :data:`OBJECTIVE` states each rule in words (the
policy file's ``calibration.objective_rule``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from training.evaluation import offset_policy
from training.studies.search import Score

OBJECTIVES = ("auto", "score")
"""``auto``: success first when the evaluation rows have it (:func:`objective`);
``score``: :func:`training.evaluation.offset_policy.score` always."""
OBJECTIVE = {
    "auto": "with a success metric in the rows: (-success rate, collision episodes, "
    "-connectivity rate, funnel-violation rate, slot-error RMS, distance-error RMS); "
    "otherwise the score = (collision episodes, -connectivity rate, "
    "funnel-violation rate, distance-error RMS) (training.evaluation.offset_policy.score)",
    "score": "(collision episodes, -connectivity rate, funnel-violation rate, "
    "distance-error RMS) (training.evaluation.offset_policy.score)",
}
TORQUE_NOTE = (
    "; torque variation above max_torque_ratio x the inner controller's alone on "
    "the same episodes is penalised after safety, before accuracy"
)


def _finite(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        return None
    return float(value) if np.isfinite(value) else None


def success_rate(result: Mapping[str, Any]) -> float | None:
    """The share of episodes that succeed, when the task defines success: the mean of the
    per-episode rows' ``success`` (0/1), else the result's ``success_rate``; None when
    neither is there."""
    rows = [
        r["success"]
        for r in result.get("per_episode") or ()
        if isinstance(r, Mapping) and r.get("success") is not None
    ]
    if rows:
        return float(np.mean([float(v) for v in rows]))
    return _finite(result.get("success_rate"))


def slot_error(result: Mapping[str, Any]) -> float:
    """The slot-error RMS [m] of a result (its own, else the mean of its rows'); inf when
    absent."""
    own = _finite(result.get("slot_error_rms"))
    if own is not None:
        return own
    vals = [
        v
        for v in (
            _finite(r.get("slot_error_rms"))
            for r in result.get("per_episode") or ()
            if isinstance(r, Mapping)
        )
        if v is not None
    ]
    return float(np.mean(vals)) if vals else float("inf")


def objective(
    result: Mapping[str, Any], torque_limit: float | None = None, kind: str = "auto"
) -> Score:
    """The calibration's score of an evaluation result (smaller is better, compared
    lexicographically; :data:`OBJECTIVE` of ``kind``). ``torque_limit`` [N m/s]: torque
    variation above it is penalised after safety and before accuracy.

    With a success metric the success rate comes first and the slot error replaces the
    distance error as the accuracy term, but the safety terms of the score stay before
    it: where no candidate succeeds (on ``obstacles-simultaneous`` none does on the
    training seeds), slot error alone preferred an offset that collided in every
    episode to one without a robot collision (measured)."""
    base = offset_policy.score(result)
    excess: tuple[float, ...] = ()
    if torque_limit is not None:
        tv = _finite(result.get("torque_variation"))
        excess = (float("inf") if tv is None else max(0.0, tv - torque_limit),)
    success = success_rate(result) if kind == "auto" else None
    if success is None:
        return (*base[:3], *excess, *base[3:])
    return (-success, *base[:3], *excess, slot_error(result), *base[3:])


__all__ = ["OBJECTIVE", "OBJECTIVES", "TORQUE_NOTE", "objective", "slot_error", "success_rate"]
