"""Prescribed-performance funnels and error transforms, eqs. (9)-(10) of the paper.

Everything is batched: widths and errors are arrays of any common broadcast shape,
typically ``(B, F)``. Units follow the error they bound (m for distance, rad for angles,
m/s and rad/s for the velocity errors).

- :class:`Funnel` is the exponential performance function (10),
  ``rho(t) = (rho(0) - rho(inf)) exp(-rate t) + rho(inf)``, with its analytic derivative.
- :func:`normalize_asymmetric` / :func:`normalize_symmetric` are the normalisations (9);
  :func:`normalize_centred` is an option beyond the paper (the same funnel, z1 = 0 at e1 = 0).
- :func:`start_blend` is the smooth start profile of the PPC's optional reference blend.
- :func:`transform` is ``eps = ln((1 + z) / (1 - z))`` saturated numerically, and
  :func:`transform_gain` its derivative ``d eps / d z = 2 / (1 - z^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from formation_env.geometry import wrap_angle as _wrap

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]

Z_LIMIT = 1.0 - 1e-9
"""|z| is clipped to this value before the log of (9); beyond it the funnel is violated."""


def wrap_angle(angle: ArrayLike) -> Array:
    """Wrap angles [rad] to (-pi, pi]; any shape (the project's one wrap, as an array)."""
    return _wrap(np.asarray(angle, dtype=float))


@dataclass
class Funnel:
    """Batched exponential performance function, eq. (10).

    Attributes:
        start: rho(0), any shape (broadcast with ``end`` and ``rate``), > 0.
        end: rho(inf) > 0.
        rate: lambda >= 0 [1/s].

    ``start`` may be smaller than ``end`` (a widening funnel); the paper's condition (11)
    wants ``0 < end < start``, which callers choose to respect.
    """

    start: Array
    end: Array
    rate: Array

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, dtype=float)
        self.end = np.asarray(self.end, dtype=float)
        self.rate = np.asarray(self.rate, dtype=float)
        if np.any(self.start <= 0) or np.any(self.end <= 0):
            raise ValueError("Funnel.start and Funnel.end must be > 0")
        if np.any(self.rate < 0):
            raise ValueError("Funnel.rate must be >= 0")

    def value(self, t: ArrayLike) -> Array:
        """rho(t), eq. (10); ``t`` [s] broadcasts against the funnel's shape."""
        t = np.asarray(t, dtype=float)
        return (self.start - self.end) * np.exp(-self.rate * t) + self.end

    def derivative(self, t: ArrayLike) -> Array:
        """d rho / dt at ``t`` (analytic): ``-rate (rho(0) - rho(inf)) exp(-rate t)``."""
        t = np.asarray(t, dtype=float)
        return -self.rate * (self.start - self.end) * np.exp(-self.rate * t)


def exp_funnel(
    start: ArrayLike, end: ArrayLike, rate: ArrayLike, t: ArrayLike
) -> tuple[Array, Array]:
    """(rho(t), d rho/dt) of eq. (10) without building a :class:`Funnel`; no validation."""
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    decay = np.exp(-np.asarray(rate, dtype=float) * np.asarray(t, dtype=float))
    value = (start - end) * decay + end
    deriv = -np.asarray(rate, dtype=float) * (start - end) * decay
    return value, deriv


def normalize_asymmetric(error: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> Array:
    """z1 of eq. (9): ``(2 e + rho^L - rho^U) / (rho^L + rho^U)``.

    ``z`` in (-1, 1) exactly when ``-rho^L < e < rho^U``.
    """
    e = np.asarray(error, dtype=float)
    lo = np.asarray(lower, dtype=float)
    up = np.asarray(upper, dtype=float)
    return (2.0 * e + lo - up) / (lo + up)


def normalize_centred(error: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> Array:
    """z1 with the same funnel as (9) but zero at e = 0 (beyond the paper).

    Inside the funnel, ``z = e (rho^L + rho^U) / (2 rho^L rho^U + e (rho^U - rho^L))``: smooth,
    increasing, -1 at e = -rho^L, 0 at e = 0, +1 at e = rho^U, so ``|z| < 1`` exactly when
    ``-rho^L < e < rho^U`` as with (9). Outside it, (9) itself (continuous at the edges; the
    fraction would reach a pole there). (9) is zero at the funnel's midpoint
    ``e = (rho^U - rho^L) / 2`` instead: with the paper's start widths (1.5 m below, 2 m above
    d_des) the law first drives the follower 0.25 m beyond its slot, a target that moves
    back to the slot as the funnel closes.
    """
    e = np.asarray(error, dtype=float)
    lo = np.asarray(lower, dtype=float)
    up = np.asarray(upper, dtype=float)
    inside = (e > -lo) & (e < up)
    centred = e * (lo + up) / (2.0 * lo * up + e * (up - lo))
    return np.where(inside, centred, (2.0 * e + lo - up) / (lo + up))


def start_blend(elapsed: ArrayLike, duration: ArrayLike) -> Array:
    """Weight of the initial offset in a smooth start of the reference: 1 at t = 0, 0 from
    ``duration`` [s] (> 0, broadcast with ``elapsed``) on, the quintic
    ``1 - x^3 (10 - 15 x + 6 x^2)``, x = t / duration (zero slope and curvature at both
    ends)."""
    x = np.clip(np.asarray(elapsed, dtype=float) / np.asarray(duration, dtype=float), 0.0, 1.0)
    return 1.0 - x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)


def normalize_symmetric(error: ArrayLike, width: ArrayLike) -> Array:
    """z_n = e_n / rho_n of eq. (9), n = 2..5."""
    return np.asarray(error, dtype=float) / np.asarray(width, dtype=float)


def saturate(z: ArrayLike) -> Array:
    """z clipped to [-Z_LIMIT, Z_LIMIT] so that the transform stays finite."""
    return np.clip(np.asarray(z, dtype=float), -Z_LIMIT, Z_LIMIT)


def transform(z: ArrayLike) -> Array:
    """eps = ln((1 + z) / (1 - z)) (after (11)), with |z| saturated at Z_LIMIT.

    Finite for every finite input (about +-21.4 at the clip); NaN in, NaN out.
    """
    zs = saturate(z)
    return np.log1p(zs) - np.log1p(-zs)


def transform_gain(z: ArrayLike) -> Array:
    """d eps / d z = 2 / (1 - z^2), evaluated at the saturated z (finite, >= 2)."""
    zs = saturate(z)
    return 2.0 / ((1.0 - zs) * (1.0 + zs))


def violated(z: ArrayLike) -> npt.NDArray[np.bool_]:
    """True where |z| >= 1 (or z is not finite): the funnel is left."""
    z = np.asarray(z, dtype=float)
    return ~(np.abs(z) < 1.0)
