"""The one action rule of every adapter (PettingZoo parallel and AEC, Gymnasium single and
vector, the SB3 VecEnv).

An action is two normalised wheel torques per follower, ``[right, left]``, in the box
[-1, 1]:

- finite values outside the box are **clipped** to it (a policy's Gaussian sample may
  leave the box; SB3 and RLlib clip the same way);
- NaN, +-inf and non-numeric values (strings, ``None``, objects, complex numbers) are
  **rejected** with a ``ValueError`` that names the agent (and the environment of a
  batch); nothing of the environment changes then. Booleans count as 0 and 1, as they do
  in numpy;
- a wrong shape is rejected the same way.

Valid input takes one stacked conversion, one finiteness check and one clip; only bad
input goes through the per-agent checks that find the agent to name.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

NUMERIC_KINDS = "biuf"
"""numpy dtype kinds accepted as actions: booleans, signed and unsigned integers, floats."""


def _numeric(value: Any) -> np.ndarray | None:
    """``value`` as a float64 array, or None when it is not a numeric array."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        return None
    if arr.dtype.kind not in NUMERIC_KINDS:
        return None
    return arr.astype(np.float64)


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_agent_action(name: str, value: Any, shape: tuple[int, ...] = (2,)) -> np.ndarray:
    """One agent's action: a float64 array of ``shape`` clipped to [-1, 1]; ValueError
    naming ``name`` if it is not numeric, not finite or of another shape."""
    arr = _numeric(value)
    if arr is None:
        raise ValueError(
            f"action of {name} must be numeric (two wheel torques in [-1, 1]); "
            f"got {_describe(value)}"
        )
    if arr.shape != shape:
        raise ValueError(f"action of {name} must have shape {shape}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"action of {name} must be finite (no NaN or inf); got {arr}")
    return np.clip(arr, -1.0, 1.0)


def check_action_dict(actions: Any, live: Sequence[str], order: Sequence[str]) -> np.ndarray:
    """A dict agent -> action of every live agent -> (1, F, 2) float64, agents in ``order``."""
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict agent -> action; got {type(actions).__name__}")
    unknown = actions.keys() - set(live)
    if unknown:
        raise ValueError(
            f"actions for unknown or finished agents {sorted(map(str, unknown))}; "
            f"live agents are {list(live)}"
        )
    missing = [a for a in live if a not in actions]
    if missing:
        raise ValueError(f"actions missing for agents {missing}")
    arr = _numeric([actions[a] for a in order])  # a fresh array
    if arr is not None and arr.shape == (len(order), 2):
        peak = float(np.abs(arr).max()) if arr.size else 0.0  # NaN when any value is NaN
        if peak <= 1.0:  # the common case: in the box, nothing to clip
            return arr.reshape(1, len(order), 2)
        if np.all(np.isfinite(arr)):
            return np.clip(arr, -1.0, 1.0).reshape(1, len(order), 2)
    out = np.zeros((1, len(order), 2))
    for k, a in enumerate(order):  # bad input only: find the first bad agent
        out[0, k] = check_agent_action(a, actions[a])
    return out


def check_action_array(
    actions: Any, shape: tuple[int, ...], name_of: Callable[[int], str]
) -> np.ndarray:
    """An array action of ``shape`` whose last axis holds agents' (right, left) pairs
    flattened (``(..., F * 2)`` or ``(..., 2)``): float64, clipped; ``name_of(i)`` names
    pair i (in C order) in an error."""
    arr = _numeric(actions)
    if arr is None:
        raise ValueError(
            f"actions must be numeric (wheel torques in [-1, 1]) of shape {shape}; "
            f"got {_describe(actions)}"
        )
    if arr.shape != shape:
        raise ValueError(f"actions must have shape {shape}; got {arr.shape}")
    finite = np.isfinite(arr)
    if not finite.all():
        pairs = finite.reshape(-1, 2).all(axis=1)
        i = int(np.flatnonzero(~pairs)[0])
        raise ValueError(
            f"action of {name_of(i)} must be finite (no NaN or inf); got {arr.reshape(-1, 2)[i]}"
        )
    return np.clip(arr, -1.0, 1.0)


__all__ = ["NUMERIC_KINDS", "check_action_array", "check_action_dict", "check_agent_action"]
