"""A batched collision-avoidance safety filter around any inner-loop controller.

Beyond the paper. The paper's funnels protect only the tree edges
(leader-follower pairs): two followers of the same leader, or a follower and a robot of
another branch, are not kept apart (docs/paper_mapping.md). :class:`SafetyFilteredController`
wraps any :class:`~formation_env.controller.InnerController` and uses only the follower's
:class:`~formation_env.sensing.Sensing` record (``neighbor_*``: the nearest other robots
within range D, own v and omega, the relative pose to its leader) and the nominal
:class:`~formation_env.controller.ControllerContext`. Two mechanisms (``mode``):

``"bearing"`` - reference modification (:func:`bearing_clamp`; the default of
``ppc-safe``). The desired bearing handed to the inner controller is clamped so that the
follower never aims at, or through, a sensed neighbour lying near its slot circle (the
circle of radius d_des about its leader's rear-axle point). The distance reference is not
touched, so the PPC keeps its distance funnel (connectivity) and, since its bearing
filter (8) smooths the clamped reference like it smooths eq. (6), its bearing funnel.

``"torque"`` - a discrete-time control-barrier-function (CBF) quadratic program on the
wheel torques, solved in closed form, with a disturbance observer:

- Barrier, per sensed neighbour k: ``h_k = n_k - d_s`` with ``n_k`` the sensed
  centre-of-mass distance and ``d_s = R_m + margin`` (optionally obstacles too:
  ``h_k = surface distance - d_s``).
- The follower's centre of mass moves in its body frame with ``u = (v, a omega)``
  (kinematics (1): the CoM output is fully actuated at velocity level because a > 0), so
  its share of ``h_k'`` is ``-s_k`` with the approach speed ``s_k = e_k . u``,
  ``e_k = (cos beta_k, sin beta_k)`` the sensed direction of the neighbour.
- CBF condition on the follower's own share: ``s_k <= kappa h_k``. When both robots of a
  pair run the filter (every follower does) the closing speed is at most
  ``2 kappa h_k``, so ``h_k(t) >= h_k(0) exp(-2 kappa t) > 0`` while the condition holds.
  The root leader is kinematic and does not yield; nothing is assumed about any other
  robot's velocity (it is not sensed).
- Velocity response through the nominal model of (2) (r, b, m, I of the context, as in
  the classical baseline): ``eta' = M tau + f``,
  ``M = [[r/(2 h1), r/(2 h1)], [r/(2 b h2), -r/(2 b h2)]]``; the unknown rest ``f``
  (damping, Coriolis, faults, disturbance, model error) is estimated from the measured
  velocity increments and the torque output one period earlier (first-order low-pass,
  ``observer_time``).
- Constraint on the velocity predicted ``horizon`` seconds ahead with the torque held:
  ``e_k . P (eta + T (M tau + f_hat)) <= kappa h_k``, ``P = diag(1, a)``: one linear
  inequality ``c_k . tau <= b_k`` per neighbour.
- QP ``min |tau - tau_0|^2`` s.t. all inequalities, ``tau_0`` the inner torque; exact in
  two dimensions by enumeration (:func:`solve_halfplane_qp`). Equals ``tau_0`` exactly
  whenever every constraint is slack.

``"both"`` applies the bearing clamp and then the torque CBF (``classical-safe``).

Measured (docs/results.md): the torque CBF removes robot-robot collisions, but with the
PPC inside it holds a velocity away from the PPC's virtual control, the PPC's velocity
errors leave their funnels and its torques then run away (hundreds of N m); so the PPC
family uses the bearing clamp, which keeps every funnel. The classical tracker has no
funnels and takes both.

Loops run over the (at most a few) constraint / neighbour slots, never over robots or
environments. The inner controller's state evolves as if its own torque had been
applied; its ``funnel_violation`` flag is forwarded unchanged.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from baselines.obstacle_strategy import modified_bearing
from formation_env.controller import ControllerContext, InnerController
from formation_env.reference import shaped_bearing, shaped_distance
from formation_env.sensing import Sensing
from formation_env.validation import require_nonnegative, require_positive

Array = npt.NDArray[np.float64]

MODES = ("torque", "bearing", "both")


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Parameters of the safety filter.

    Attributes:
        enabled: False passes the inner torque through unchanged.
        mode: ``"torque"`` (the CBF-QP on the wheel torques), ``"bearing"`` (the
            reference modification: the desired bearing handed to the inner controller is
            rotated away from close neighbours, the torque is not touched) or ``"both"``.
        margin: d_s = R_m + margin, the protected centre distance [m], >= 0.
        decay: kappa of ``s <= kappa h`` [1/s], > 0.
        horizon: T, the prediction horizon of the torque constraint [s], > 0 (larger is
            gentler; the controller period is the smallest sensible value).
        observer_time: time constant of the disturbance observer's low-pass [s], > 0.
        neighbors: constrain the approach to sensed robots (``neighbor_*``).
        obstacles: also constrain the approach to sensed obstacles (surface distance
            minus R_m + margin); off by default (the obstacle strategy (6) handles them).
        feasibility_tol: slack [N m-equivalent units of the constraint, m/s] within which
            a candidate counts as feasible, > 0.
        bearing_buffer: the bearing clamp keeps the desired slot point
            ``D_b = R_m + margin + bearing_buffer`` from every sensed neighbour [m], > 0
            (see :func:`bearing_clamp`).
        bearing_fade: arc half-width [rad] at which a neighbour's clamp is fully applied;
            narrower arcs (neighbours nearly out of the band) blend it in with a C1 ramp,
            so the reference stays continuous when a clamp releases, > 0.
        obstacle_first: with a PPC inner controller (one with ``config.obstacle`` and
            ``avoid_range``), compute its obstacle strategy (6) here, clamp the result and
            hand the inner controller the clamped bearing with no obstacles listed; False
            (default) clamps the nominal bearing and leaves (6) to the inner controller,
            where near an obstacle (activation lambda) only (1 - lambda) of the clamp
            survives: the follower that is avoiding an obstacle keeps priority and its
            neighbour, whose clamp is at full strength, yields. Measured (docs/results.md):
            True removes the remaining robot-robot collisions but holds followers against
            obstacles (far more obstacle collisions), so it is off.
    """

    enabled: bool = True
    mode: str = "bearing"
    margin: float = 0.2
    decay: float = 1.0
    horizon: float = 0.05
    observer_time: float = 0.05
    neighbors: bool = True
    obstacles: bool = False
    feasibility_tol: float = 1e-9
    bearing_buffer: float = 0.5
    bearing_fade: float = 0.3
    obstacle_first: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in (
            "decay",
            "horizon",
            "observer_time",
            "feasibility_tol",
            "bearing_buffer",
            "bearing_fade",
        ):
            require_positive(name, getattr(self, name))
        require_nonnegative("margin", self.margin)


def input_matrix(context: ControllerContext) -> Array:
    """Nominal M (2, 2): [v', omega'] per [tau_r, tau_l] [1/(kg m) units], eq. (2) as
    printed with the wheel inertia neglected (h1 = r^2 m/2, h2 = h1 + r^2 I/(2 b^2))."""
    r, b = context.wheel_radius, context.half_track
    h1 = 0.5 * r**2 * context.nominal_mass
    h2 = h1 + r**2 * context.nominal_inertia / (2.0 * b**2)
    gv, gw = 0.5 * r / h1, r / (2.0 * b * h2)
    return np.array([[gv, gv], [gw, -gw]])


def solve_halfplane_qp(
    tau0: Array, c: Array, b: Array, active: npt.NDArray[np.bool_], tol: float = 1e-9
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """Exact ``argmin |tau - tau0|^2 s.t. c_k . tau <= b_k`` (k active), batched.

    Args:
        tau0: (..., 2) nominal point.
        c: (..., K, 2) constraint normals; b: (..., K) bounds; active: (..., K) bool
            (inactive rows are ignored).
        tol: feasibility slack.

    Returns:
        (tau (..., 2), feasible (...) bool). Where the half-planes have no common point,
        the candidate with the smallest worst violation is returned and ``feasible`` is
        False.
    """
    tau0 = np.asarray(tau0, dtype=float)
    c = np.asarray(c, dtype=float)
    b = np.where(active, np.asarray(b, dtype=float), np.inf)
    k = c.shape[-2]
    cands = [tau0]
    cc = np.sum(c * c, axis=-1)  # (..., K)
    for i in range(k):  # projections onto each line
        viol = np.sum(c[..., i, :] * tau0, axis=-1) - b[..., i]
        step = np.where(
            active[..., i] & (cc[..., i] > 0), viol / np.maximum(cc[..., i], 1e-300), 0.0
        )
        cands.append(tau0 - step[..., None] * c[..., i, :])
    for i in range(k):  # pairwise intersections
        for j in range(i + 1, k):
            a11, a12 = c[..., i, 0], c[..., i, 1]
            a21, a22 = c[..., j, 0], c[..., j, 1]
            det = a11 * a22 - a12 * a21
            ok = (
                active[..., i]
                & active[..., j]
                & (np.abs(det) > 1e-12 * (cc[..., i] * cc[..., j]) ** 0.5)
            )
            bi = np.where(ok, b[..., i], 0.0)
            bj = np.where(ok, b[..., j], 0.0)
            safe = np.where(ok, det, 1.0)
            x = (bi * a22 - a12 * bj) / safe
            y = (a11 * bj - a21 * bi) / safe
            pt = np.stack([x, y], axis=-1)
            cands.append(np.where(ok[..., None], pt, tau0))
    cand = np.stack(cands, axis=-2)  # (..., C, 2)
    lhs = np.einsum("...kd,...cd->...ck", c, cand)  # (..., C, K)
    worst = np.max(np.where(active[..., None, :], lhs - b[..., None, :], -np.inf), axis=-1)
    worst = np.where(np.isfinite(worst), worst, -np.inf)  # no active constraint: -inf
    feasible = worst <= tol  # (..., C)
    cost = np.sum((cand - tau0[..., None, :]) ** 2, axis=-1)
    any_feasible = feasible.any(axis=-1)
    pick_feasible = np.argmin(np.where(feasible, cost, np.inf), axis=-1)
    pick_least_bad = np.argmin(worst, axis=-1)
    pick = np.where(any_feasible, pick_feasible, pick_least_bad)
    tau = np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    return tau, np.asarray(any_feasible)


def _wrap(x: Array) -> Array:
    """Wrap to [-pi, pi]; unlike formation_env.geometry.wrap_angle it returns an angle
    already in range bit for bit, which the clamp's "a safe reference passes unchanged"
    guarantee relies on (tests/controllers/test_safety_filter.py)."""
    return np.angle(np.exp(1j * x))


def _smoothstep(x: Array) -> Array:
    """0 for x <= 0, 1 for x >= 1, 3x^2 - 2x^3 between (C1)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def bearing_clamp(
    sensing: Sensing, collision_radius: float, config: SafetyFilterConfig
) -> tuple[Array, Array]:
    """Reference modification: (modified desired bearing (B, F) [rad], number of
    neighbours whose clamp changed it (B, F)).

    Seen from the follower's leader (rear-axle point at the origin, x forward, y left) the
    follower is at ``p = d (-cos psi, sin psi)``, and a neighbour sensed at centre distance
    n and body-frame bearing beta at ``q = p + n R(-theta_ij) (cos beta, sin beta)``, i.e.
    at radius ``r = |q|`` and bearing ``psi_k = atan2(q_y, -q_x)`` (the psi convention).
    A slot point at bearing psi' on the circle of radius ``d_des`` is at least ``D_b`` from
    the neighbour iff ``|wrap(psi' - psi_k)| >= Delta_k``,
    ``Delta_k = arccos(clip((d_des^2 + r^2 - D_b^2) / (2 d_des r), -1, 1))``
    (``Delta_k = 0`` when the neighbour is farther than ``D_b`` from the whole circle), with
    ``D_b = R_m + margin + bearing_buffer``. The desired bearing is clamped so that it
    never lies in that arc and the short way from the follower's bearing to it (the way
    the PPC's bearing filter turns) never passes the neighbour: with
    ``a = wrap(psi - psi_k)`` (the follower's side) and ``b = wrap(psi_d - psi_k)``, if the
    short way from a to b crosses 0 (opposite signs, ``|a| + |b| < pi``) or
    ``|b| < Delta_k``, the reference is moved to ``psi_k + sign(a) Delta_k`` (``sign(b)`` when
    b is inside the arc on the far side of the circle), blended in with the weight
    ``smoothstep(Delta_k / bearing_fade)`` so that it stays continuous as a neighbour
    leaves the band (``Delta_k -> 0``). A follower therefore never aims
    through a neighbour on its circle; two followers of one leader whose slots would
    cross (or whose obstacle detours converge) stop about ``D_b`` apart instead. The
    reference is exactly ``psi_d`` otherwise. Neighbours are applied farthest first, so
    the nearest one has the last word. (The clamp switches sides only where the follower
    is exactly at a neighbour's bearing, i.e. already in contact.)
    """
    cfg = config
    d_b = collision_radius + cfg.margin + cfg.bearing_buffer
    n = np.asarray(sensing.neighbor_distance, float)
    beta = np.asarray(sensing.neighbor_bearing, float)
    mask = np.asarray(sensing.neighbor_mask, bool)
    d = np.asarray(sensing.distance, float)
    psi = np.asarray(sensing.bearing, float)
    theta_ij = np.asarray(sensing.heading_diff, float)
    d_des = np.maximum(np.asarray(sensing.desired_distance, float), 1e-6)
    ref = np.asarray(sensing.desired_bearing, float).copy()
    changed = np.zeros(ref.shape)
    px, py = -d * np.cos(psi), d * np.sin(psi)
    for k in reversed(range(n.shape[-1])):
        ang = beta[..., k] - theta_ij
        qx = px + n[..., k] * np.cos(ang)
        qy = py + n[..., k] * np.sin(ang)
        r = np.hypot(qx, qy)
        psi_k = np.arctan2(qy, -qx)
        cos_arg = (d_des**2 + r**2 - d_b**2) / np.maximum(2.0 * d_des * r, 1e-9)
        delta = np.arccos(np.clip(cos_arg, -1.0, 1.0))
        a = _wrap(psi - psi_k)  # where the follower is, relative to the neighbour
        b = _wrap(ref - psi_k)  # where it is asked to go
        sa = np.where(a >= 0.0, 1.0, -1.0)
        sb = np.where(b >= 0.0, 1.0, -1.0)
        # the short way from a to b (the way the bearing filter turns) passes the neighbour
        cross = (sa != sb) & (np.abs(a) + np.abs(b) < np.pi)
        inside = np.abs(b) < delta
        clamp = mask[..., k] & (delta > 0.0) & (cross | inside)
        side = np.where(cross | (sa == sb), sa, sb)
        # fade the clamp in with the arc's width, so that the reference is continuous when
        # a neighbour leaves the band (Delta_k -> 0) and the clamp releases
        weight = np.where(clamp, _smoothstep(delta / cfg.bearing_fade), 0.0)
        ref = _wrap(ref + weight * _wrap(psi_k + side * delta - ref))
        changed += clamp
    return ref, changed


class SafetyFilteredController:
    """``inner`` plus the collision-avoidance torque filter (module docstring).

    Implements the :class:`~formation_env.controller.InnerController` protocol;
    ``funnel_violation`` is the inner controller's flag. When the inner controller has
    ``diagnostics()``, so does this wrapper (the inner's keys plus ``safety_*``).

    Args:
        inner: the wrapped controller (its torque is the QP's nominal point).
        context: nominal design-time knowledge (uses r, b, m, I, a, R_m).
        config: :class:`SafetyFilterConfig`.
    """

    def __init__(
        self,
        inner: InnerController,
        context: ControllerContext,
        config: SafetyFilterConfig | None = None,
    ) -> None:
        if not context.axle_offset > 0:
            raise ValueError(f"context.axle_offset must be > 0, got {context.axle_offset}")
        self.inner = inner
        self.context = context
        self.config = SafetyFilterConfig() if config is None else config
        self.input_matrix = input_matrix(context)
        self._allocate((0, context.num_followers))

    def _obstacle_strategy(self) -> tuple[np.ndarray, Any] | None:
        """(R_a (B, F), ObstacleStrategyConfig) of a PPC inner controller whose obstacle
        strategy is enabled, else None."""
        inner = self.inner
        ocfg = getattr(getattr(inner, "config", None), "obstacle", None)
        if ocfg is None or not getattr(ocfg, "enabled", False) or not hasattr(inner, "avoid_range"):
            return None
        return inner.avoid_range, ocfg

    def _allocate(self, shape: tuple[int, int]) -> None:
        self.disturbance = np.zeros(shape + (2,))  # f_hat [v', omega'] (m/s^2, rad/s^2)
        self.last_velocity = np.zeros(shape + (2,))
        self.last_torque = np.zeros(shape + (2,))
        self.observer_ready = np.zeros(shape, dtype=bool)
        self.active_time = np.zeros(shape)  # [s] the filter changed the torque
        self.min_barrier = np.full(shape, np.inf)  # min sensed h over neighbours [m]
        self.max_correction = np.zeros(shape)  # max |tau - tau_0| [N m]
        self.infeasible_time = np.zeros(shape)
        self.bearing_active_time = np.zeros(shape)  # [s] some neighbour within the band
        self.max_bearing_offset = np.zeros(shape)  # [rad]
        self._last: dict[str, np.ndarray] = {}

    @property
    def funnel_violation(self) -> np.ndarray:
        return self.inner.funnel_violation

    def __getattr__(self, name: str) -> Any:
        # Only ``diagnostics``, ``features`` and ``feature_size`` are forwarded, and only
        # when the inner controller has them (evaluation reads funnel statistics when
        # ``diagnostics`` exists; observation.controller_state reads ``features``).
        inner = self.__dict__.get("inner")
        if name == "diagnostics" and callable(getattr(inner, "diagnostics", None)):
            return self._diagnostics
        if name in ("features", "feature_size") and hasattr(inner, "features"):
            return getattr(inner, name)
        raise AttributeError(name)

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        """Reset the inner controller and the observer for the masked environments."""
        mask = np.asarray(mask, dtype=bool)
        shape = sensing.distance.shape
        if self.disturbance.shape[:2] != shape:
            if not mask.all():
                raise ValueError(f"batch shape changed to {shape} on a partial reset")
            self._allocate(shape)
        self.inner.reset(mask, sensing)
        vel = np.stack([np.asarray(sensing.v, float), np.asarray(sensing.omega, float)], axis=-1)
        self.disturbance[mask] = 0.0
        self.last_velocity[mask] = vel[mask]
        self.last_torque[mask] = 0.0
        self.observer_ready[mask] = False
        self.active_time[mask] = 0.0
        self.min_barrier[mask] = np.inf
        self.max_correction[mask] = 0.0
        self.infeasible_time[mask] = 0.0
        self.bearing_active_time[mask] = 0.0
        self.max_bearing_offset[mask] = 0.0

    def constraints(self, sensing: Sensing) -> tuple[Array, Array, npt.NDArray[np.bool_], Array]:
        """(c (B,F,K,2), b (B,F,K), active (B,F,K), h (B,F,K)) of ``c . tau <= b``."""
        cfg, ctx = self.config, self.context
        a = ctx.axle_offset
        d_safe = ctx.collision_radius + cfg.margin
        dist, bear, mask = [], [], []
        if cfg.neighbors:
            dist.append(np.asarray(sensing.neighbor_distance, float) - d_safe)
            bear.append(np.asarray(sensing.neighbor_bearing, float))
            mask.append(np.asarray(sensing.neighbor_mask, bool))
        if cfg.obstacles:
            dist.append(np.asarray(sensing.obstacle_distance, float) - d_safe)
            bear.append(np.asarray(sensing.obstacle_bearing, float))
            mask.append(np.asarray(sensing.obstacle_mask, bool))
        shape = sensing.distance.shape
        if not dist:
            z = np.zeros(shape + (0,))
            return np.zeros(shape + (0, 2)), z, z.astype(bool), z
        h = np.concatenate(dist, axis=-1)
        beta = np.concatenate(bear, axis=-1)
        active = np.concatenate(mask, axis=-1)
        e = np.stack([np.cos(beta), a * np.sin(beta)], axis=-1)  # e . P, (B,F,K,2)
        vel = np.stack([np.asarray(sensing.v, float), np.asarray(sensing.omega, float)], axis=-1)
        pred = vel + cfg.horizon * self.disturbance  # eta + T f_hat, (B,F,2)
        c = cfg.horizon * np.einsum("...kd,de->...ke", e, self.input_matrix)
        b = cfg.decay * h - np.einsum("...kd,...d->...k", e, pred)
        return c, b, active, np.where(active, h, np.inf)

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Inner torque, filtered; (B, F, 2) [N m], [right, left]."""
        cfg = self.config
        if not cfg.enabled:
            return np.asarray(self.inner.step(sensing, dt), dtype=float)
        if self.disturbance.shape[:2] != sensing.distance.shape:
            raise ValueError("step() before reset() for this batch shape")
        offset = np.zeros(sensing.distance.shape)
        weight = np.zeros(sensing.distance.shape)
        inner_sensing = sensing
        if cfg.mode in ("bearing", "both"):
            # The clamp acts on the reference as the policy shaped it (reference mode: the
            # offsets are folded in here, and the inner controller gets no bearing offset
            # of its own, so the clamp keeps the last word); the distance offset stays.
            distance_ref = shaped_distance(sensing)
            bearing_ref = np.asarray(sensing.desired_bearing, float)
            hide: dict[str, np.ndarray] = {}
            strategy = self._obstacle_strategy() if cfg.obstacle_first else None
            if strategy is not None:
                # the paper's (6) first, with the inner PPC's own settings and R_a; the
                # clamp then acts on its output, and the inner sees no obstacle (its (6)
                # would otherwise blend the clamp away near an obstacle)
                avoid_range, ocfg = strategy
                geo = modified_bearing(
                    sensing,
                    avoid_range,
                    ocfg,
                    self.context.axle_offset,
                    desired_distance=distance_ref,
                )
                bearing_ref = geo.bearing_ref
                hide = {
                    "obstacle_mask": np.zeros_like(sensing.obstacle_mask),
                    "leader_obstacle_mask": np.zeros_like(sensing.leader_obstacle_mask),
                }
            base = dataclasses.replace(
                sensing,
                desired_distance=distance_ref,
                desired_bearing=shaped_bearing(bearing_ref, sensing),
            )
            shifted, weight = bearing_clamp(base, self.context.collision_radius, cfg)
            offset = _wrap(shifted - np.asarray(base.desired_bearing, float))
            zero = np.zeros(sensing.distance.shape)
            inner_sensing = dataclasses.replace(
                sensing,
                desired_bearing=shifted,
                bearing_offset=zero,
                bearing_offset_rate=zero,
                **hide,
            )
            self.bearing_active_time += np.where(weight > 0, dt, 0.0)
            self.max_bearing_offset = np.maximum(self.max_bearing_offset, np.abs(offset))
        tau0 = np.asarray(self.inner.step(inner_sensing, dt), dtype=float)
        if cfg.mode == "bearing":
            self._last = {"safety_bearing_offset": offset, "safety_bearing_weight": weight}
            return tau0
        vel = np.stack([np.asarray(sensing.v, float), np.asarray(sensing.omega, float)], axis=-1)
        # disturbance observer: f = measured acceleration - M tau(previous period)
        raw = (vel - self.last_velocity) / dt - np.einsum(
            "de,...e->...d", self.input_matrix, self.last_torque
        )
        gain = 1.0 - np.exp(-dt / cfg.observer_time)
        upd = self.disturbance + gain * (raw - self.disturbance)
        self.disturbance = np.where(self.observer_ready[..., None], upd, 0.0)
        self.disturbance = np.nan_to_num(self.disturbance, nan=0.0, posinf=0.0, neginf=0.0)
        c, b, active, h = self.constraints(sensing)
        if c.shape[-2] > 0:
            tau, feasible = solve_halfplane_qp(tau0, c, b, active, cfg.feasibility_tol)
        else:
            tau, feasible = tau0.copy(), np.ones(tau0.shape[:-1], bool)
        tau = np.nan_to_num(tau, nan=0.0, posinf=1e12, neginf=-1e12)
        corr = np.linalg.norm(tau - tau0, axis=-1)
        changed = corr > 1e-9
        self.active_time += np.where(changed, dt, 0.0)
        self.infeasible_time += np.where(feasible, 0.0, dt)
        hmin = h.min(axis=-1) if h.shape[-1] else np.full(tau0.shape[:-1], np.inf)
        self.min_barrier = np.minimum(self.min_barrier, hmin)
        self.max_correction = np.maximum(self.max_correction, corr)
        self.last_velocity = vel
        self.last_torque = tau
        self.observer_ready[:] = True
        self._last = {
            "safety_active": changed,
            "safety_correction": corr,
            "safety_min_barrier": hmin,
            "safety_feasible": feasible,
            "safety_inner_torque": tau0,
            "safety_bearing_offset": offset,
            "safety_bearing_weight": weight,
        }
        return tau

    def _diagnostics(self) -> dict[str, np.ndarray]:
        out = dict(self.inner.diagnostics())  # type: ignore[attr-defined]
        out.update({k: np.array(v, copy=True) for k, v in self._last.items()})
        out.update(
            safety_active_time=self.active_time.copy(),
            safety_min_barrier_ever=self.min_barrier.copy(),
            safety_max_correction=self.max_correction.copy(),
            safety_infeasible_time=self.infeasible_time.copy(),
            safety_bearing_active_time=self.bearing_active_time.copy(),
            safety_max_bearing_offset=self.max_bearing_offset.copy(),
            safety_disturbance=self.disturbance.copy(),
        )
        return out

    def summary(self) -> dict[str, np.ndarray]:
        """Running statistics since reset, (B, F): active/infeasible time [s], min h [m],
        max correction [N m]."""
        return {
            "active_time": self.active_time.copy(),
            "infeasible_time": self.infeasible_time.copy(),
            "min_barrier": self.min_barrier.copy(),
            "max_correction": self.max_correction.copy(),
            "bearing_active_time": self.bearing_active_time.copy(),
            "max_bearing_offset": self.max_bearing_offset.copy(),
        }


__all__ = [
    "MODES",
    "SafetyFilterConfig",
    "SafetyFilteredController",
    "bearing_clamp",
    "input_matrix",
    "solve_halfplane_qp",
]
