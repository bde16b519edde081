"""Repeated measurements of ``formation bench``: merging the rounds, and their spread as text.

``formation bench --repeats N`` runs the chosen sections N times, round after round (each
round runs every section once, so a burst of machine load hits one repeat of each number
rather than every repeat of one), and merges the rounds' results with
:func:`merge_rounds`: every number keeps its old key, which now holds the median over the
rounds, and a float gains a sibling ``<key>_repeats`` listing the value of each round in
order (units as the key's). The report shows ``median (min .. max)`` (:func:`spread`,
:func:`cell`) wherever a number was measured more than once.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from training.common.formatting import fmt_rate

SUFFIX = "_repeats"
"""The suffix of the per-round values of a number (a list, one value per round)."""


def is_number(x: Any) -> bool:
    """An int or a float (numpy's included), not a bool."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
        x, (bool, np.bool_)
    )


def _finite(values: list[Any]) -> list[float]:
    return [float(v) for v in values if is_number(v) and math.isfinite(float(v))]


def median(values: list[Any]) -> float | None:
    """The median of the finite numbers among ``values`` (None if there are none)."""
    good = _finite(values)
    return float(np.median(good)) if good else None


def _merge_numbers(values: list[Any]) -> tuple[Any, list[Any] | None]:
    """(the merged value, the per-round list or None): equal ints stay as they are; any
    other set of numbers becomes its median with the per-round list beside it."""
    if (
        all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values)
        and len(set(int(v) for v in values)) == 1
    ):
        return int(values[0]), None
    listed = [float(v) if is_number(v) else None for v in values]
    return median(values), listed


def merge_rounds(rounds: list[Any]) -> Any:
    """One result from the same structure measured in several rounds (rounds in order).

    Dicts are merged key by key (keys in order of first appearance; a key counts the
    rounds that have it), lists of dicts of equal length element by element. Numbers
    become their median over the rounds and a float adds ``<key>_repeats`` (one value per
    round that had the key); strings, booleans, None and lists of anything else keep the
    first round's value. Input keys ending in ``_repeats`` are recomputed, not merged.
    """
    present = [r for r in rounds if r is not None]
    if not present:
        return None
    first = present[0]
    if isinstance(first, dict) and all(isinstance(r, dict) for r in present):
        out: dict[str, Any] = {}
        keys = list(dict.fromkeys(k for r in present for k in r if not k.endswith(SUFFIX)))
        for key in keys:
            values = [r[key] for r in present if key in r]
            nums = [v for v in values if v is not None]
            if nums and all(is_number(v) for v in nums):
                out[key], listed = _merge_numbers(nums)
                if listed is not None:
                    out[key + SUFFIX] = listed
            else:
                out[key] = merge_rounds(values)
        return out
    if (
        isinstance(first, list)
        and all(isinstance(r, list) and len(r) == len(first) for r in present)
        and first
        and all(isinstance(x, dict) for r in present for x in r)
    ):
        return [merge_rounds([r[i] for r in present]) for i in range(len(first))]
    return first


def repeats_of(container: dict[str, Any] | None, key: str) -> list[float]:
    """The finite per-round values of ``container[key]`` ([] when it has none)."""
    if not container:
        return []
    return _finite(list(container.get(key + SUFFIX) or []))


def spread(container: dict[str, Any] | None, key: str, fmt: str | None = None) -> str:
    """``container[key]`` as text: ``median (min .. max)`` over the rounds when it was
    measured in two or more, the value alone otherwise; ``fmt`` is a format spec
    (``".2f"``), :func:`training.common.formatting.fmt_rate` by default; ``-`` when missing."""
    value = (container or {}).get(key)

    def text(x: Any) -> str:
        if fmt is None or not is_number(x) or not math.isfinite(float(x)):
            return fmt_rate(x)
        return format(x, fmt)

    reps = repeats_of(container, key)
    if len(reps) < 2:
        return text(value)
    return f"{text(value)} ({text(min(reps))} .. {text(max(reps))})"


def cell(container: dict[str, Any] | None, key: str) -> Any:
    """A table cell of :func:`training.benchmarks.common.table`: the raw value when it was
    measured once (the table formats it), :func:`spread` text otherwise."""
    if len(repeats_of(container, key)) < 2:
        return (container or {}).get(key)
    return spread(container, key)


def spread_note(results: dict[str, Any]) -> str:
    """The report's line on how the numbers were repeated (empty for a single round)."""
    n = int(results.get("repeats") or 1)
    if n < 2:
        return ""
    once = [s for s in results.get("measured_once", []) if s in results]
    tail = (
        f" Measured in the first round only (tables read as ratios within one run, or "
        f"load-independent): {', '.join(once)}."
        if once
        else ""
    )
    return (
        f"Each number is the median of {n} rounds (every round runs every section "
        f"once), with the smallest and largest round in brackets: median (min .. max)." + tail
    )


__all__ = [
    "SUFFIX",
    "cell",
    "is_number",
    "median",
    "merge_rounds",
    "repeats_of",
    "spread",
    "spread_note",
]
