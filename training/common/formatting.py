"""Numbers as text: the one home of the formats the command line and the reports use.

A missing value (None, NaN) is written ``-`` everywhere. Each table keeps the format its
readers know, so there are four styles:

- :func:`fmt_metric`: the ``formation eval`` / ``demo`` table: ``digits`` decimals,
  scientific notation for very large or very small values, one decimal from 100 on.
- :func:`fmt_fixed`: ``digits`` decimals, always (``python -m training.evaluation.tables``).
- :func:`fmt_cell`: the study's markdown tables: ``digits`` decimals below 100, none from
  100, three significant digits from 1000, scientific from 10^6; integers as integers.
- :func:`fmt_rate`: the benchmark report (rates, times): three significant digits, none
  after the point from 100, scientific from 10^5; booleans as yes / no.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from training.common.jsonio import finite_or_none

MISSING = "-"


def fmt_metric(value: Any, digits: int = 3) -> str:
    """``formation eval``'s format (module docstring)."""
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return MISSING
        if value != 0 and (abs(value) >= 1e4 or abs(value) < 10**-digits):
            return f"{value:.{digits - 1}e}"
        return f"{value:.{digits}f}" if abs(value) < 100 else f"{value:.1f}"
    return str(value)


def fmt_fixed(x: Any, digits: int = 3) -> str:
    """``digits`` decimals; ``-`` for None and non-finite floats."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return MISSING
    return f"{x:.{digits}f}"


def fmt_cell(x: Any, digits: int = 3) -> str:
    """The study tables' format (module docstring); ``-`` for anything not a finite number."""
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = finite_or_none(x)
    if x is None:
        return MISSING
    if abs(x) >= 1000:
        return f"{x:.3g}" if abs(x) < 1e6 else f"{x:.1e}"
    if abs(x) >= 100:
        return f"{x:.0f}"
    return f"{x:.{digits}f}"


def fmt_rate(x: Any) -> str:
    """The benchmark report's format (module docstring)."""
    if x is None:
        return MISSING
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isnan(x):
            return MISSING
        if abs(x) >= 1e5:
            return f"{x:.2e}"
        if abs(x) >= 100:
            return f"{x:.0f}"
        return f"{x:.3g}"
    return str(x)


__all__ = ["MISSING", "fmt_cell", "fmt_fixed", "fmt_metric", "fmt_rate"]
