"""Validation helpers shared by every config dataclass (simulator and controllers).

Each raises ``ValueError("<field> must be <allowed>; got <value>")`` so a bad value is
reported with the field's name and its allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def check(cond: bool, name: str, allowed: str, value: Any) -> None:
    if not cond:
        raise ValueError(f"{name} must be {allowed}; got {value!r}")


def is_finite(x: Any) -> bool:
    """A finite real number (strings and bools are not numbers here)."""
    if isinstance(x, (str, bytes, bool)):
        return False
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def require_positive(name: str, value: Any) -> None:
    check(is_finite(value) and value > 0, name, "a finite number > 0", value)


def require_nonnegative(name: str, value: Any) -> None:
    check(is_finite(value) and value >= 0, name, "a finite number >= 0", value)


def require_bool(name: str, value: Any) -> None:
    check(isinstance(value, bool), name, "a bool", value)


def require_one_of(name: str, value: Any, options: Sequence[Any]) -> None:
    check(value in options, name, f"one of {tuple(options)}", value)


def require_list(name: str, value: Any) -> list[Any]:
    """A list (or tuple) of mappings, e.g. fault intervals or fixed obstacles."""
    check(isinstance(value, (list, tuple)), name, "a list of mappings", value)
    return list(value)
