"""Connectivity-preserving obstacle avoidance by bearing modification, eqs. (6), (7), (23).

The follower keeps its distance to the leader and changes only the desired bearing:
``psi_bar_d = psi_d + vartheta * tanh(R_a - d_jb)`` while the follower is within the
initiation range ``R_a`` of an obstacle (6). At full activation (tanh factor 1) the
desired follower point lies ``d_des`` from the leader's rear-axle point and ``R_a`` from
the obstacle, on the side chosen by the side rule.

Readings made here (the paper leaves them open, see docs/paper_mapping.md):

- ``d_jb`` (activation) is the follower's distance from its centre of mass to the
  obstacle SURFACE, as sensed (objective (3) is ``d_b > R_m`` on that distance).
- The triangle of Fig. 3 is solved with centre distances: leader rear-axle point to
  obstacle centre ``L_c = d_ib + r_o`` and ``R_a + r_o``, so that the desired point is
  exactly ``R_a`` from the obstacle's surface.
- ``theta_ib`` is the direction of the vector from the obstacle centre to the leader's
  rear-axle point; ``varpi_i = wrap(theta_i - theta_ib)`` is therefore the bearing (in the
  psi convention: 0 = behind the leader) at which the obstacle is seen from the leader.
- Only the NEAREST obstacle (smallest sensed surface distance) in the follower's range is
  used. Its position relative to the leader comes from the leader's relayed sensing when
  that lists the same obstacle (matched by position within ``match_tolerance``),
  otherwise from the follower's own measurement via (7). Without noise both agree.
- The leader's relayed sensing is taken to be measured from the leader's centre of mass
  in its body frame (the same convention as the follower's own sensing), with the
  leader's axle offset equal to the nominal ``a``.

Shapes: inputs from :class:`~formation_env.sensing.Sensing`, ``(B, F)`` and ``(B, F, K)``;
outputs ``(B, F)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from baselines.funnel import wrap_angle
from formation_env.sensing import Sensing

Array = npt.NDArray[np.float64]

AVOID_SIDES = ("paper", "own")


@dataclass(frozen=True)
class ObstacleStrategyConfig:
    """Parameters of the bearing modification (6).

    Attributes:
        enabled: apply (6); when False ``psi_bar_d = psi_d``.
        avoid_range: R_a [m], > 0; None computes it from (23) (see
            :func:`avoidance_range`) with the steady-state funnel widths.
        avoid_margin: gamma_b of (23) [m], >= 0.
        side_smoothing: gamma_2 of (6) [rad], > 0 (width of the tanh side switch).
        avoid_side: "paper" = side by sign(varpi_i) as printed; "own" (beyond the paper)
            = the side of the obstacle on which the follower currently is, seen from the
            leader (sign of wrap(psi_ij - varpi_i)).
        match_tolerance: max distance [m] between the follower's and the leader's
            estimate of an obstacle centre for them to count as the same obstacle, > 0.
        use_leader_relay: use the leader's relayed sensing when it lists the obstacle
            (the paper's default); False always uses (7).
    """

    enabled: bool = True
    avoid_range: float | None = None
    avoid_margin: float = 0.2
    side_smoothing: float = 0.1
    avoid_side: str = "paper"
    match_tolerance: float = 0.5
    use_leader_relay: bool = True

    def __post_init__(self) -> None:
        if self.avoid_range is not None and not self.avoid_range > 0:
            raise ValueError(f"avoid_range must be > 0 or None, got {self.avoid_range}")
        if not self.avoid_margin >= 0:
            raise ValueError(f"avoid_margin must be >= 0, got {self.avoid_margin}")
        if not self.side_smoothing > 0:
            raise ValueError(f"side_smoothing must be > 0, got {self.side_smoothing}")
        if self.avoid_side not in AVOID_SIDES:
            raise ValueError(f"avoid_side must be one of {AVOID_SIDES}, got {self.avoid_side!r}")
        if not self.match_tolerance > 0:
            raise ValueError(f"match_tolerance must be > 0, got {self.match_tolerance}")


def avoidance_range(
    desired_distance: npt.ArrayLike,
    lower_width: npt.ArrayLike,
    upper_width: npt.ArrayLike,
    bearing_width: npt.ArrayLike,
    collision_radius: float,
    margin: float,
) -> Array:
    """R_a = d_a + R_m with d_a from (23), as printed.

    ``d_a = sqrt(d_d^2 + (d_d + rho^U)^2 - 2 d_d (d_d - rho^L) cos(rho_2)) + gamma_b``.
    The printed formula mixes ``d_d + rho^U`` and ``d_d - rho^L`` (not a clean law of
    cosines); it is kept as printed. Callers choose the funnel values (the PPC uses the
    steady-state widths; with the start widths, rho_2(0) = pi gives R_a beyond D).
    """
    dd = np.asarray(desired_distance, dtype=float)
    up = np.asarray(upper_width, dtype=float)
    lo = np.asarray(lower_width, dtype=float)
    arg = (
        dd**2
        + (dd + up) ** 2
        - 2.0 * dd * (dd - lo) * np.cos(np.asarray(bearing_width, dtype=float))
    )
    return np.sqrt(np.maximum(arg, 0.0)) + margin + collision_radius


def _take(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """a[..., idx] along the last axis, idx of shape a.shape[:-1]."""
    return np.take_along_axis(a, idx[..., None], axis=-1)[..., 0]


@dataclass(frozen=True)
class ObstacleGeometry:
    """What the strategy computed, for diagnostics and tests; all (B, F)."""

    bearing_ref: Array
    """psi_bar_d (6) [rad]."""
    active: npt.NDArray[np.bool_]
    """d_jb <= R_a for the nearest obstacle."""
    activation: Array
    """tanh(R_a - d_jb) where active, else 0."""
    full_bearing: Array
    """the bearing of the fully activated desired point, psi_d + vartheta [rad]."""
    obstacle_bearing_from_leader: Array
    """varpi_i [rad]."""
    leader_obstacle_distance: Array
    """d_ib: leader rear-axle point to the obstacle surface [m] (inf when none)."""
    follower_obstacle_distance: Array
    """d_jb: follower CoM to the obstacle surface [m] (inf when none)."""
    from_relay: npt.NDArray[np.bool_]
    """the leader's relayed sensing (not (7)) supplied d_ib and varpi_i."""


def modified_bearing(
    sensing: Sensing,
    avoid_range: npt.ArrayLike,
    config: ObstacleStrategyConfig,
    axle_offset: float,
    desired_distance: npt.ArrayLike | None = None,
) -> ObstacleGeometry:
    """psi_bar_d of (6)-(7) for every (env, follower).

    Args:
        sensing: the batched measurement record.
        avoid_range: R_a [m], scalar or (B, F).
        config: strategy parameters.
        axle_offset: nominal a [m] (used for the leader's rear-axle point).
        desired_distance: d_ij,d [m] (B, F); defaults to ``sensing.desired_distance``.

    Returns:
        :class:`ObstacleGeometry`; ``bearing_ref`` equals ``sensing.desired_bearing`` where no
        obstacle is within ``R_a`` or the strategy is disabled.
    """
    psi_d = np.asarray(sensing.desired_bearing, dtype=float)
    dd = np.asarray(
        sensing.desired_distance if desired_distance is None else desired_distance, dtype=float
    )
    dd = np.broadcast_to(dd, psi_d.shape)
    ra = np.broadcast_to(np.asarray(avoid_range, dtype=float), psi_d.shape)
    shape = psi_d.shape
    inf = np.full(shape, np.inf)
    none = np.zeros(shape, dtype=bool)

    mask = np.asarray(sensing.obstacle_mask, dtype=bool)
    if not config.enabled or mask.shape[-1] == 0 or not mask.any():
        return ObstacleGeometry(
            psi_d.copy(), none, np.zeros(shape), psi_d.copy(), np.zeros(shape), inf, inf, none
        )

    has, d_jb, r_o, cx, cy = _nearest_obstacle(sensing, mask)

    # Leader rear-axle point in the follower frame: direction theta_ij - psi = -phi.
    d = np.asarray(sensing.distance, dtype=float)
    psi = np.asarray(sensing.bearing, dtype=float)
    th_ij = np.asarray(sensing.heading_diff, dtype=float)
    phi = wrap_angle(psi - th_ij)
    px, py = d * np.cos(phi), -d * np.sin(phi)

    # (7): vector from the obstacle centre to the leader's rear-axle point.
    gx, gy = px - cx, py - cy
    lc_own = np.hypot(gx, gy)
    varpi_own = wrap_angle(th_ij - np.arctan2(gy, gx))
    lc, varpi, from_relay = lc_own, varpi_own, none
    lmask = np.asarray(sensing.leader_obstacle_mask, dtype=bool)
    if config.use_leader_relay and lmask.shape[-1] > 0 and lmask.any():
        matched, lc_rel, varpi_rel = _relayed(
            sensing, lmask, axle_offset, config, th_ij, px, py, cx, cy, has
        )
        lc = np.where(matched, lc_rel, lc_own)
        varpi = np.where(matched, varpi_rel, varpi_own)
        from_relay = matched
    beta = _triangle_angle(dd, ra + r_o, lc)  # beta_ij <= 0

    if config.avoid_side == "paper":
        full = varpi + beta * np.tanh(varpi / config.side_smoothing)  # (6) as printed
    else:  # "own": toward the follower's own side of the obstacle
        full = varpi - beta * np.tanh(wrap_angle(psi - varpi) / config.side_smoothing)
    vartheta = wrap_angle(full - psi_d)  # (6), wrapped so the blend takes the short way
    active = has & (d_jb <= ra)
    activation = np.where(active, np.tanh(np.where(active, ra - d_jb, 0.0)), 0.0)
    psi_bar = wrap_angle(psi_d + vartheta * activation)
    return ObstacleGeometry(
        bearing_ref=np.where(active, psi_bar, psi_d),
        active=active,
        activation=activation,
        full_bearing=np.where(has, wrap_angle(psi_d + vartheta), psi_d),
        obstacle_bearing_from_leader=np.where(has, varpi, 0.0),
        leader_obstacle_distance=np.where(has, lc - r_o, np.inf),
        follower_obstacle_distance=d_jb,
        from_relay=from_relay,
    )


def _nearest_obstacle(sensing: Sensing, mask: np.ndarray) -> tuple[np.ndarray, ...]:
    """The follower's nearest sensed obstacle (surface distance from its CoM), each (B, F):
    (has one, surface distance d_jb [m] (inf without), radius [m] (0 without), centre x, y
    in the follower frame [m])."""
    dist_all = np.where(mask, sensing.obstacle_distance, np.inf)
    k = np.argmin(dist_all, axis=-1)
    has = np.take_along_axis(mask, k[..., None], axis=-1)[..., 0]
    d_jb = np.where(has, _take(np.asarray(sensing.obstacle_distance, dtype=float), k), np.inf)
    bear = _take(np.asarray(sensing.obstacle_bearing, dtype=float), k)
    r_o = np.where(has, _take(np.asarray(sensing.obstacle_radius, dtype=float), k), 0.0)
    d_jb_c = np.where(has, d_jb, 0.0) + r_o
    return has, d_jb, r_o, d_jb_c * np.cos(bear), d_jb_c * np.sin(bear)


def _relayed(
    sensing: Sensing,
    lmask: np.ndarray,
    axle_offset: float,
    config: ObstacleStrategyConfig,
    th_ij: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    has: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """The leader's relayed measurement of the follower's nearest obstacle, each (B, F):
    (matched within ``match_tolerance``, l_c [m] and varpi [rad] of (7) from the leader's
    own measurement). ``px, py``: the leader's rear-axle point, ``cx, cy``: the obstacle
    centre, both in the follower frame."""
    # Leader's obstacles relative to its rear-axle point, leader frame (CoM = P + a e_x).
    ldc = np.asarray(sensing.leader_obstacle_distance, dtype=float) + np.asarray(
        sensing.leader_obstacle_radius, dtype=float
    )
    lb = np.asarray(sensing.leader_obstacle_bearing, dtype=float)
    qx, qy = ldc * np.cos(lb) + axle_offset, ldc * np.sin(lb)
    # The same points in the follower frame: rotate by theta_ij, shift by P.
    c, s = np.cos(th_ij)[..., None], np.sin(th_ij)[..., None]
    fx = px[..., None] + c * qx - s * qy
    fy = py[..., None] + s * qx + c * qy
    gap = np.where(lmask, np.hypot(fx - cx[..., None], fy - cy[..., None]), np.inf)
    m = np.argmin(gap, axis=-1)
    matched = has & (_take(gap, m) <= config.match_tolerance)
    qxm, qym = _take(qx, m), _take(qy, m)
    return matched, np.hypot(qxm, qym), wrap_angle(-np.arctan2(-qym, -qxm))


def _triangle_angle(dd: np.ndarray, rc: np.ndarray, lc: np.ndarray) -> np.ndarray:
    """beta_ij <= 0 of the triangle of Fig. 3 (sides d_ij,d, R_a + r_o, l_c; centre
    distances), arccos arguments clipped."""
    lc_safe = np.maximum(lc, 1e-9)
    cos1 = (dd**2 + rc**2 - lc_safe**2) / (2.0 * dd * rc)
    cos2 = (lc_safe**2 + rc**2 - dd**2) / (2.0 * lc_safe * rc)
    return np.arccos(np.clip(cos1, -1.0, 1.0)) + np.arccos(np.clip(cos2, -1.0, 1.0)) - np.pi
