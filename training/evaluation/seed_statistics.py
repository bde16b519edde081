"""Statistics over training seeds: the unit of replication of a learned policy.

An evaluation's intervals (:mod:`training.evaluation.statistics`) are over episodes of one trained
model. Training the same configuration again with another seed gives another model, and
the spread between such models is usually larger than the spread between episodes of
one of them; pooling seeds x episodes hides it. The headline of a learned result is
therefore a statistic over **per-seed scores** (each one model's mean over its
evaluation episodes), as "Deep RL at the Edge of the Statistical Precipice" (Agarwal et
al., NeurIPS 2021) recommends:

- :func:`t_interval`: mean of the seed scores and its 95 % Student-t interval;
- :func:`iqm`: the interquartile mean (the mean of the middle half, robust to one
  outlying seed); :func:`bootstrap_over_seeds`: a percentile bootstrap interval of a
  statistic (IQM or mean) resampling the seeds with replacement;
- :func:`probability_of_improvement`: P(X > Y) + P(X = Y) / 2 for a random seed of
  configuration X against one of Y (the Mann-Whitney statistic), with a bootstrap
  interval; 0.5 means no difference;
- :func:`seed_summary`: all of them for one metric.

Every function takes plain sequences of floats (one per seed) and drops no value
silently: a non-finite seed score raises (a diverged model has no honest finite score).
The bootstrap uses a fixed generator seed, so intervals are reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Scores = Sequence[float] | np.ndarray
"""Per-seed scores: a sequence of floats or a 1-d array."""
RESAMPLES = 2000
GENERATOR_SEED = 0
# two-sided 95 % quantiles of Student's t for 1..30 degrees of freedom (t_{0.975, df})
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def _scores(values: Scores, name: str = "values") -> np.ndarray:
    x = np.asarray(list(values), dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"{name} must be a non-empty sequence of per-seed scores; got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} has non-finite per-seed scores: {x.tolist()}")
    return x


def t_quantile(df: int) -> float:
    """t_{0.975, df}: the two-sided 95 % quantile of Student's t (normal beyond 30 df)."""
    if df < 1:
        raise ValueError(f"df must be >= 1; got {df}")
    return _T975[df - 1] if df <= len(_T975) else 1.959963984540054


def t_interval(values: Scores) -> tuple[float, list[float]]:
    """(mean, [lo, hi]): the mean of the per-seed scores and its 95 % t-interval
    (a single seed has no interval: [nan, nan])."""
    x = _scores(values)
    mean = float(x.mean())
    if x.size < 2:
        return mean, [math.nan, math.nan]
    half = t_quantile(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return mean, [mean - half, mean + half]


def iqm(values: Scores) -> float:
    """Interquartile mean: the mean of the sorted scores without the lowest and the highest
    ``floor(n / 4)`` (``scipy.stats.trim_mean(x, 0.25)``, the definition rliable uses)."""
    x = np.sort(_scores(values))
    k = x.size // 4
    return float(x[k : x.size - k].mean())


def bootstrap_over_seeds(
    values: Scores, statistic: Callable[[np.ndarray], float] = iqm
) -> list[float]:
    """95 % percentile-bootstrap interval of ``statistic`` over per-seed scores, resampling
    seeds with replacement (``RESAMPLES`` times, generator seed ``GENERATOR_SEED``)."""
    x = _scores(values)
    if x.size < 2:
        return [math.nan, math.nan]
    rng = np.random.default_rng(GENERATOR_SEED)
    idx = rng.integers(0, x.size, size=(RESAMPLES, x.size))
    stats = np.array([statistic(x[i]) for i in idx])
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return [float(lo), float(hi)]


def probability_of_improvement(
    x: Scores, y: Scores, lower_is_better: bool = True
) -> tuple[float, list[float]]:
    """(P(X better than Y), 95 % bootstrap interval) over pairs of seeds, ties counting
    one half; "better" is smaller when ``lower_is_better`` (errors), larger otherwise
    (success rates). Each side's seeds are resampled independently."""
    a, b = _scores(x, "x"), _scores(y, "y")
    sign = -1.0 if lower_is_better else 1.0

    def poi(u: np.ndarray, v: np.ndarray) -> float:
        d = sign * (u[:, None] - v[None, :])
        return float(((d > 0) + 0.5 * (d == 0)).mean())

    point = poi(a, b)
    if a.size < 2 and b.size < 2:
        return point, [math.nan, math.nan]
    rng = np.random.default_rng(GENERATOR_SEED)
    boot = [
        poi(a[rng.integers(0, a.size, a.size)], b[rng.integers(0, b.size, b.size)])
        for _ in range(RESAMPLES)
    ]
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return point, [float(lo), float(hi)]


def seed_summary(values: Scores) -> dict[str, Any]:
    """The over-seeds statistics of one metric: ``seeds``, ``mean`` with ``mean_ci95``
    (t-interval), ``iqm`` with ``iqm_ci95`` (bootstrap over seeds), ``min``, ``max``."""
    x = _scores(values)
    mean, ci = t_interval(x)
    return {
        "seeds": int(x.size),
        "mean": mean,
        "mean_ci95": ci,
        "iqm": iqm(x),
        "iqm_ci95": bootstrap_over_seeds(x),
        "min": float(x.min()),
        "max": float(x.max()),
    }


__all__ = [
    "GENERATOR_SEED",
    "RESAMPLES",
    "bootstrap_over_seeds",
    "iqm",
    "probability_of_improvement",
    "seed_summary",
    "t_interval",
    "t_quantile",
]
