"""Statistics over training seeds (training/evaluation/seed_statistics.py) against values worked by
hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from training.evaluation.seed_statistics import (
    bootstrap_over_seeds,
    iqm,
    probability_of_improvement,
    seed_summary,
    t_interval,
    t_quantile,
)


def test_t_interval_by_hand():
    mean, (lo, hi) = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.776 * math.sqrt(2.5) / math.sqrt(5)  # sd = sqrt(2.5), t_{0.975, 4} = 2.776
    assert mean == 3.0
    assert lo == pytest.approx(3.0 - half) and hi == pytest.approx(3.0 + half)
    assert t_quantile(1) == 12.706 and t_quantile(1000) == pytest.approx(1.96, abs=1e-3)
    assert all(math.isnan(v) for v in t_interval([2.0])[1])


def test_iqm_drops_the_outer_quarters():
    assert iqm([1.0, 2.0, 3.0, 100.0]) == 2.5  # 1 and 100 dropped
    assert iqm([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 1e9]) == 3.5
    assert iqm([5.0, 1.0, 3.0]) == 3.0  # floor(3 / 4) = 0: the mean
    assert iqm([7.0]) == 7.0


def test_bootstrap_interval_brackets_the_statistic_and_is_reproducible():
    x = [0.10, 0.12, 0.11, 0.30, 0.09, 0.13]
    lo, hi = bootstrap_over_seeds(x)
    assert lo <= iqm(x) <= hi and lo < hi
    assert bootstrap_over_seeds(x) == [lo, hi]
    lo_m, hi_m = bootstrap_over_seeds(x, statistic=lambda v: float(np.mean(v)))
    assert lo_m <= float(np.mean(x)) <= hi_m


def test_probability_of_improvement():
    better, worse = [0.1, 0.2, 0.15], [0.5, 0.6, 0.55]
    assert probability_of_improvement(better, worse)[0] == 1.0
    assert probability_of_improvement(worse, better)[0] == 0.0
    assert probability_of_improvement(better, better)[0] == 0.5
    # larger is better (success rates): the same numbers read the other way
    assert probability_of_improvement(worse, better, lower_is_better=False)[0] == 1.0
    p, (lo, hi) = probability_of_improvement([0.1, 0.3], [0.2, 0.4])
    assert p == 0.75 and lo <= p <= hi  # pairs: (.1<.2) (.1<.4) (.3>.2) (.3<.4)


def test_non_finite_and_empty_scores_are_errors():
    with pytest.raises(ValueError, match="non-finite"):
        t_interval([0.1, float("nan")])
    with pytest.raises(ValueError, match="non-empty"):
        iqm([])


def test_seed_summary_keys():
    s = seed_summary([0.2, 0.1, 0.3, 0.25, 0.15])
    assert s["seeds"] == 5 and s["min"] == 0.1 and s["max"] == 0.3
    assert s["mean"] == pytest.approx(0.2)
    assert s["mean_ci95"][0] < 0.2 < s["mean_ci95"][1]
    assert s["iqm_ci95"][0] <= s["iqm"] <= s["iqm_ci95"][1]
