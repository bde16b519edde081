"""Counter-based random numbers for in-episode randomness (sensing noise, message loss).

A value depends only on (episode seed, tick, index), never on the batch it runs in or
on how many draws came before, so episodes stay bit-identical across batch sizes, and
no per-environment generator objects are needed in the hot path.
"""

from __future__ import annotations

import numpy as np

# Streams of the sensing draws. A normal of stream s consumes the uniform streams 2 s and
# 2 s + 1 (Box-Muller), so the normal streams 1..5 use uniform streams 2..11 and the
# message-loss draw takes uniform stream 12 (it used to take 6, the heading noise's).
NORMAL_STREAMS = {"distance": 1, "bearing": 2, "heading": 3, "speed": 4, "turn_rate": 5}
MESSAGE_LOSS_STREAM = 12
"""Uniform stream of the message-loss draw (see :data:`NORMAL_STREAMS`)."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def uniform(
    seeds: np.ndarray, tick: np.ndarray | int, stream: int, shape_tail: tuple[int, ...]
) -> np.ndarray:
    """Uniform [0, 1) of shape (B, *shape_tail) for episode ``seeds`` (B,) at ``tick``
    (scalar or (B,), e.g. each episode's own sub-step counter)."""
    n = int(np.prod(shape_tail)) if shape_tail else 1
    idx = np.arange(n, dtype=np.uint64).reshape(shape_tail) if shape_tail else np.uint64(0)
    with np.errstate(over="ignore"):
        base = _splitmix64(
            seeds.astype(np.uint64) * np.uint64(0x100000001B3)
            + np.uint64(stream) * np.uint64(0xD1B54A32D192ED03)
        )
        key = _splitmix64(base + np.asarray(tick).astype(np.uint64))
        bits = _splitmix64(key.reshape((-1,) + (1,) * len(shape_tail)) + idx)
    return (bits >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def normal(
    seeds: np.ndarray, tick: np.ndarray | int, stream: int, shape_tail: tuple[int, ...]
) -> np.ndarray:
    """Standard normal (Box-Muller) of shape (B, *shape_tail)."""
    u1 = uniform(seeds, tick, 2 * stream, shape_tail)
    u2 = uniform(seeds, tick, 2 * stream + 1, shape_tail)
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)
