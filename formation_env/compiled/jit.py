"""numba options, scalar helpers and thread splitting shared by every compiled kernel.

numba is a dependency, but the numpy reference paths do not need it: where it cannot be
imported (or with ``FORMATION_ENV_DISABLE_NUMBA=1``) :data:`AVAILABLE` is False,
:func:`njit` returns the plain Python function (never called on the hot path) and the
simulator keeps its numpy reference paths. Compiled code is cached on disk
(``cache=True``: in ``__pycache__`` next to the source file, or numba's user cache when
that is read-only, or ``NUMBA_CACHE_DIR``), so only the first use after an install pays
the compile time.

Every kernel computes each environment alone with the same code, so results never depend
on the batch size or the number of threads; large batches are split over :data:`THREADS`
Python threads (the compiled code releases the GIL), one compiled function, no
parallel-backend compile.
"""

from __future__ import annotations

import concurrent.futures
import os
import typing
from typing import Any

import numpy as np

_numba: Any
try:  # a dependency; the numpy paths run without it
    import numba as _numba
except ImportError:  # pragma: no cover - exercised on machines without numba
    _numba = None

AVAILABLE: bool = _numba is not None and os.environ.get("FORMATION_ENV_DISABLE_NUMBA", "") == ""
"""True when numba is importable (and ``FORMATION_ENV_DISABLE_NUMBA`` is not set)."""

JIT_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy"}
"""Options of every kernel: cached on disk, GIL released (thread splitting), and
``error_model="numpy"`` so a division by zero gives inf/nan as in the numpy path."""

PARALLEL_MIN_ROBOTS = 2048
"""Batches with at least this many followers (B * F) are split over :data:`THREADS`
threads; smaller ones run on the calling thread."""

FUSED_PARALLEL_MIN_ROBOTS = 64
"""The fused env step (one thread dispatch per env step, not per tick) is split over
threads from this many followers (B * F) on. Measured on 2 free cores (default scenario,
wall per env step, 1 vs 2 threads): B = 8: 280 vs 328 us, 16: 380 vs 380, 32: 644 vs
508, 64: 1180 vs 790."""

THREADS = max(1, int(os.environ.get("FORMATION_ENV_THREADS", "0")) or (os.cpu_count() or 1))
"""Threads for large batches (environment variable ``FORMATION_ENV_THREADS``, default:
the number of CPUs)."""

PI = float(np.pi)
TWO_PI = 2.0 * np.pi


def _identity_jit(*args: Any, **kwargs: Any) -> Any:
    """Stand-in decorator when numba is missing (the kernels are then never called)."""
    if args and callable(args[0]):
        return args[0]
    return lambda fn: fn


njit: Any = _numba.njit if _numba is not None else _identity_jit
"""``numba.njit`` (a no-op decorator without numba). Use with ``**JIT_OPTIONS``; small
helpers called per robot take ``inline="always"`` (an out-of-line call passing array
structs costs as much as their arithmetic)."""


@njit(inline="always", **JIT_OPTIONS)
def wrap(x: float) -> float:
    """geometry.wrap_angle of a scalar: pi - mod(pi - x, 2 pi) with numpy's floor modulo
    (numba's float ``%`` is Python's), so both give the same bits."""
    return PI - (PI - x) % TWO_PI


@njit(inline="always", **JIT_OPTIONS)
def clip(x: float, lo: float, hi: float) -> float:
    """np.clip of a scalar (NaN stays NaN)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def contiguous(x: Any, dtype: Any = np.float64) -> np.ndarray:
    """``x`` as a C-contiguous array of ``dtype`` (the layout the kernels take)."""
    return np.ascontiguousarray(x, dtype=dtype)


_NESTED: dict[type, tuple[int, ...]] = {}
"""Per record type, the positions of its fields that are records themselves (from the
type hints, found once per type)."""


def _nested_fields(kind: type) -> tuple[int, ...]:
    """Positions of the fields of the ``typing.NamedTuple`` ``kind`` annotated with a tuple
    type (a nested record)."""
    hints = typing.get_type_hints(kind)
    return tuple(
        i
        for i, name in enumerate(kind._fields)  # type: ignore[attr-defined]
        if isinstance(hints.get(name), type) and issubclass(hints[name], tuple)
    )


def as_tuple(record: Any) -> Any:
    """A record (a ``typing.NamedTuple``, nested) as plain tuples, for the call into compiled
    code: numba types an exact tuple from a cached fingerprint in C, a named one in Python
    (~1 ms for the env-step record against ~10 us). The entry kernels rebuild the records
    by name (``physics.physics_record``, ``env_step.env_step_record``). A field is
    converted when its annotation is a tuple type (a nested record); a plain tuple is
    converted element by element. This runs on every env step (~110 leaves of ~20
    records, ~5 us)."""
    if not isinstance(record, tuple):
        return record
    kind = type(record)
    if kind is tuple:
        return tuple(as_tuple(x) for x in record)
    nested = _NESTED.get(kind)
    if nested is None:
        nested = _NESTED[kind] = _nested_fields(kind)
    if not nested:
        return tuple(record)
    plain = list(record)
    for i in nested:
        plain[i] = as_tuple(plain[i])
    return tuple(plain)


_POOL: tuple[int, concurrent.futures.ThreadPoolExecutor] | None = None


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    """The worker threads of this process (a forked child makes its own)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (
            os.getpid(),
            concurrent.futures.ThreadPoolExecutor(
                max_workers=max(1, THREADS - 1), thread_name_prefix="formation_env"
            ),
        )
    return _POOL[1]


def active_ranges(active: np.ndarray) -> list[tuple[int, int]]:
    """The runs ``(lo, hi)`` of consecutive True entries of a bool array (B,), in order:
    the environments a kernel computes when only some are stepped (``run_split``)."""
    edges = np.diff(np.concatenate(([0], np.asarray(active, dtype=np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()
    return list(zip(starts, ends, strict=True))


def _split_ranges(ranges: list[tuple[int, int]], parts: int) -> list[list[tuple[int, int]]]:
    """``ranges`` cut into ``parts`` lists holding about as many environments each."""
    total = sum(hi - lo for lo, hi in ranges)
    cuts = [k * total // parts for k in range(1, parts)] + [total]
    out: list[list[tuple[int, int]]] = [[] for _ in range(parts)]
    part, seen = 0, 0  # environments in the parts before ``part``
    for lo, hi in ranges:
        while lo < hi:
            take = min(hi - lo, cuts[part] - seen)
            if take > 0:
                out[part].append((lo, lo + take))
                lo, seen = lo + take, seen + take
            if seen >= cuts[part] and part < parts - 1:
                part += 1
    return [p for p in out if p]


def _run_ranges(fn: Any, ranges: list[tuple[int, int]], args: tuple[Any, ...]) -> None:
    for lo, hi in ranges:
        fn(lo, hi, *args)


def run_runs(fn: Any, ranges: list[tuple[int, int]], args: tuple[Any, ...], parallel: bool) -> None:
    """``fn(r_lo, r_hi, runs, *args)`` over the runs ``(lo, hi)`` of environments in
    ``ranges`` (:func:`active_ranges`), ``runs`` their (K, 2) int64 array and
    ``r_lo .. r_hi - 1`` the rows of it one call computes: a compiled driver looping over
    them calls its kernel per run without a dispatch each. When ``parallel``, the runs are
    cut into :data:`THREADS` parts of about as many environments (a run may be split)."""
    total = sum(hi - lo for lo, hi in ranges)
    threads = min(total, THREADS)
    if parallel and threads > 1 and getattr(fn, "overloads", None):
        parts = _split_ranges(ranges, threads)
    else:
        parts = [ranges]
    runs = np.array([r for part in parts for r in part], dtype=np.int64).reshape(-1, 2)
    bounds = np.cumsum([0] + [len(part) for part in parts]).tolist()
    if len(parts) == 1:
        fn(0, bounds[1], runs, *args)
        return
    pool = _pool()
    done = [pool.submit(fn, bounds[k], bounds[k + 1], runs, *args) for k in range(1, len(parts))]
    fn(0, bounds[1], runs, *args)
    for fut in done:
        fut.result()


def run_split(
    fn: Any,
    batch: int,
    args: tuple[Any, ...],
    parallel: bool,
    ranges: list[tuple[int, int]] | None = None,
) -> None:
    """``fn(lo, hi, *args)`` over environments 0 .. batch - 1; when ``parallel``, split in
    :data:`THREADS` chunks, the calling thread taking the first. Each environment is
    computed alone, so the split never changes a result. Only compiled functions are split
    (a first call compiles, serially). ``ranges``: only these runs ``(lo, hi)`` of
    environments (:func:`active_ranges`), one call per run (per part of a run split
    between threads); the other environments are never touched."""
    if ranges is not None:
        total = sum(hi - lo for lo, hi in ranges)
        threads = min(total, THREADS)
        if parallel and threads > 1 and getattr(fn, "overloads", None):
            parts = _split_ranges(ranges, threads)
            pool = _pool()
            futures = [pool.submit(_run_ranges, fn, part, args) for part in parts[1:]]
            _run_ranges(fn, parts[0], args)
            for fut in futures:
                fut.result()
        else:
            _run_ranges(fn, ranges, args)
        return
    threads = min(batch, THREADS)
    if parallel and threads > 1 and getattr(fn, "overloads", None):
        chunks = [(k * batch // threads, (k + 1) * batch // threads) for k in range(threads)]
        pool = _pool()
        done = [pool.submit(fn, lo, hi, *args) for lo, hi in chunks[1:]]
        fn(*chunks[0], *args)
        for fut in done:
            fut.result()
    else:
        fn(0, batch, *args)


__all__ = [
    "AVAILABLE",
    "FUSED_PARALLEL_MIN_ROBOTS",
    "JIT_OPTIONS",
    "PARALLEL_MIN_ROBOTS",
    "PI",
    "THREADS",
    "TWO_PI",
    "active_ranges",
    "as_tuple",
    "clip",
    "contiguous",
    "njit",
    "run_runs",
    "run_split",
    "wrap",
]
