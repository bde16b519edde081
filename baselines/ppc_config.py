"""The configuration of the paper's PPC law (:class:`baselines.ppc.PPCController`):
gains, funnels, the filter and the adaptation of eqs. (8)-(23), and the options beyond the
paper, validated on construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from baselines.obstacle_strategy import ObstacleStrategyConfig
from formation_env.validation import require_nonnegative, require_positive

VARIANTS = ("printed", "regularised")
NORMALISATIONS = ("paper", "centred")


@dataclass(frozen=True)
class PPCConfig:
    """Gains, funnels and options of the PPC law. Units in brackets.

    Gains (12)-(22): ``k_distance`` k1 [m/s], ``k_bearing`` k2 [m/s], ``k_heading`` k3
    [rad/s], ``k_linear`` k4 and ``k_angular`` k5 [N m], ``sigma_linear`` sigma1 and
    ``sigma_angular`` sigma2 (smoothing widths of (21)-(22), weights of (15)-(16), (19)-(20)),
    ``bias_leak_right``/``bias_leak_left`` lambda1, lambda2 [1/s] of (17)-(18),
    ``regularisation`` delta of 1/x -> x/(x^2+delta) (regularised variant only).

    Funnels (10), (11): distance ``distance_start_lower``/``_upper`` (None: d_des - R_m and
    D - d_des at reset, so z1 in (-1,1) iff R_m < d < D), ``distance_end`` [m],
    ``distance_rate`` [1/s]; bearing ``bearing_start`` [rad] (paper: pi), ``bearing_end``,
    ``bearing_rate``; e3, e4, e5 ``*_end`` and ``*_rate``, with start widths set at reset
    to ``max(start_margin |e(0)| + *_floor, *_end)``.

    Filter and adaptation: ``bearing_filter_time`` gamma1 [s]; ``adaptive`` False freezes
    zeta_hat = 0 and rho_hat = 1 (the ``ppc-nonadaptive`` baseline);
    ``effectiveness_min`` rho_min of the projection; ``bias_max`` [N m] bound of zeta_hat
    (regularised variant only).

    Beyond the paper (defaults: off): ``distance_normalisation`` ``"paper"`` (9) or
    ``"centred"`` (:func:`baselines.funnel.normalize_centred`: the same funnel, z1 = 0 at
    e1 = 0); ``start_blend_time`` [s] > 0 starts the distance and bearing references at
    the measured d(0), psi(0) and blends them into the desired ones over that time
    (:func:`baselines.funnel.start_blend`), with the distance funnel's start widths
    ``min(d(0), d_des) - R_m`` and ``D - max(d(0), d_des)`` so that ``|z1| < 1`` still
    implies ``R_m < d < D``; ``start_blend_per_level`` [s] lengthens the blend of a follower
    at tree depth k to ``start_blend_time + start_blend_per_level (k - 1)``;
    ``depth_relax`` kappa >= 0 divides the bearing funnel's rate of a follower at tree depth
    k by ``1 + kappa (k - 1)``.
    """

    variant: str = "regularised"
    adaptive: bool = True
    k_distance: float = 1.0
    k_bearing: float = 1.0
    k_heading: float = 2.0
    k_linear: float = 20.0
    k_angular: float = 20.0
    sigma_linear: float = 5.0
    sigma_angular: float = 5.0
    bias_leak_right: float = 0.05
    bias_leak_left: float = 0.05
    regularisation: float = 0.05
    printed_eps_floor: float = 1e-6
    effectiveness_min: float = 0.2
    bias_max: float = 60.0
    bearing_filter_time: float = 1.0
    distance_start_lower: float | None = None
    distance_start_upper: float | None = None
    distance_end: float = 0.1
    distance_rate: float = 0.5
    bearing_start: float = float(np.pi)
    bearing_end: float = 0.1
    bearing_rate: float = 0.3
    heading_end: float = 0.5
    heading_floor: float = 1.0
    heading_rate: float = 0.5
    linear_end: float = 1.0
    linear_floor: float = 0.5
    linear_rate: float = 0.25
    angular_end: float = 1.0
    angular_floor: float = 0.5
    angular_rate: float = 0.25
    start_margin: float = 4.0
    obstacle: ObstacleStrategyConfig = field(default_factory=ObstacleStrategyConfig)
    distance_normalisation: str = "paper"
    start_blend_time: float = 0.0
    start_blend_per_level: float = 0.0
    depth_relax: float = 0.0

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.distance_normalisation not in NORMALISATIONS:
            raise ValueError(
                f"distance_normalisation must be one of {NORMALISATIONS}, "
                f"got {self.distance_normalisation!r}"
            )
        for name in (
            "k_distance", "k_bearing", "k_heading", "k_linear", "k_angular",
            "sigma_linear", "sigma_angular", "regularisation", "printed_eps_floor",
            "bias_max", "bearing_filter_time", "distance_end", "bearing_start", "bearing_end",
            "heading_end", "heading_floor", "linear_end", "linear_floor", "angular_end",
            "angular_floor", "start_margin",
        ):  # fmt: skip
            require_positive(name, getattr(self, name))
        for name in ("bias_leak_right", "bias_leak_left", "distance_rate", "bearing_rate",
                     "heading_rate", "linear_rate", "angular_rate", "start_blend_time",
                     "start_blend_per_level", "depth_relax"):  # fmt: skip
            require_nonnegative(name, getattr(self, name))
        if not 0 < self.effectiveness_min <= 1:
            raise ValueError(f"effectiveness_min must be in (0, 1], got {self.effectiveness_min}")
        if self.start_blend_per_level > 0 and not self.start_blend_time > 0:
            raise ValueError(
                "start_blend_per_level > 0 needs start_blend_time > 0, got "
                f"start_blend_time={self.start_blend_time}"
            )
        if self.bearing_start > np.pi:
            raise ValueError(f"bearing_start must be in (0, pi], got {self.bearing_start}")
        for name in ("distance_start_lower", "distance_start_upper"):
            value = getattr(self, name)
            if value is not None:
                require_positive(name, value)
        if not isinstance(self.obstacle, ObstacleStrategyConfig):
            raise ValueError("obstacle must be an ObstacleStrategyConfig")
