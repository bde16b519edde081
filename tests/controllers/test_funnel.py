"""Funnels (10), normalisations (9), the transform and angle wrapping: closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.funnel import (
    Z_LIMIT,
    Funnel,
    exp_funnel,
    normalize_asymmetric,
    normalize_symmetric,
    transform,
    transform_gain,
    violated,
    wrap_angle,
)


def test_wrap_angle_interval_and_values():
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)  # (-pi, pi]: -pi maps to +pi
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)
    assert wrap_angle(2 * np.pi + 0.1) == pytest.approx(0.1)
    assert wrap_angle(-2 * np.pi - 0.1) == pytest.approx(-0.1)
    x = np.linspace(-20, 20, 2001)
    w = wrap_angle(x)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    assert np.allclose(np.sin(w), np.sin(x)) and np.allclose(np.cos(w), np.cos(x))


def test_funnel_closed_form_and_derivative():
    start = np.array([[2.0, np.pi], [1.5, 0.7]])
    fun = Funnel(start=start, end=0.1, rate=0.5)
    assert np.allclose(fun.value(0.0), start)
    assert np.allclose(fun.value(1e6), 0.1)
    t = 1.7
    assert np.allclose(fun.value(t), (start - 0.1) * np.exp(-0.5 * t) + 0.1)
    assert np.allclose(fun.derivative(t), -0.5 * (start - 0.1) * np.exp(-0.5 * t))
    h = 1e-6
    fd = (fun.value(t + h) - fun.value(t - h)) / (2 * h)
    assert np.allclose(fun.derivative(t), fd, atol=1e-8)
    v, dv = exp_funnel(start, 0.1, 0.5, t)
    assert np.allclose(v, fun.value(t)) and np.allclose(dv, fun.derivative(t))


def test_funnel_batched_time():
    fun = Funnel(start=np.full((3, 2), 2.0), end=0.5, rate=1.0)
    t = np.array([0.0, 1.0, 2.0])[:, None]
    expected = 1.5 * np.exp(-t) + 0.5
    assert np.allclose(fun.value(t), np.broadcast_to(expected, (3, 2)))


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(start=0.0, end=0.1, rate=1.0),
        dict(start=1.0, end=-0.1, rate=1.0),
        dict(start=1.0, end=0.1, rate=-1.0),
    ],
)
def test_funnel_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        Funnel(**kwargs)


def test_asymmetric_normalisation_edges():
    lo, up = 1.5, 2.0
    assert normalize_asymmetric(-lo, lo, up) == pytest.approx(-1.0)
    assert normalize_asymmetric(up, lo, up) == pytest.approx(1.0)
    assert normalize_asymmetric(0.5 * (up - lo), lo, up) == pytest.approx(0.0)
    # z1 in (-1, 1) exactly when R_m < d < D with rho^L = d_des - R_m, rho^U = D - d_des.
    d_des, r_m, big_d = 3.0, 1.5, 5.0
    d = np.array([1.49, 1.51, 3.0, 4.99, 5.01])
    z = normalize_asymmetric(d - d_des, d_des - r_m, big_d - d_des)
    assert list(np.abs(z) < 1) == [False, True, True, True, False]


def test_symmetric_normalisation():
    assert np.allclose(normalize_symmetric([0.5, -1.0], [1.0, 2.0]), [0.5, -0.5])


def test_transform_closed_form_and_gain():
    z = np.linspace(-0.99, 0.99, 199)
    assert np.allclose(transform(z), np.log((1 + z) / (1 - z)))
    assert np.allclose(transform(z), 2 * np.arctanh(z))
    assert np.allclose(transform_gain(z), 2 / (1 - z**2))
    h = 1e-7
    fd = (transform(z + h) - transform(z - h)) / (2 * h)
    assert np.allclose(transform_gain(z), fd, rtol=1e-5)
    assert transform(0.0) == 0.0


def test_transform_saturates_without_nan():
    z = np.array([1.0, 1.5, -1.0, -7.0, np.inf, -np.inf])
    eps = transform(z)
    assert np.all(np.isfinite(eps))
    assert np.allclose(np.abs(eps), transform(Z_LIMIT))
    assert np.all(np.sign(eps) == np.sign(z))
    assert np.all(np.isfinite(transform_gain(z)))
    assert list(violated(np.array([0.999, 1.0, -1.0, 0.0, np.nan]))) == [
        False,
        True,
        True,
        False,
        True,
    ]
