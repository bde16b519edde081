"""Optional compiled step of the PPC law: :meth:`PPCController.step` in one numba call.

The numpy step of :mod:`baselines.ppc` issues ~100 small array operations per tick (plus
~60 in the obstacle strategy), which at batch 1 is all interpreter overhead: ~0.2 ms per
tick, 5 ticks per env step. :func:`ppc_step` computes the same law per (environment,
follower) in compiled loops: the obstacle strategy (6)-(7), errors and funnels (8)-(11),
virtual controls (12)-(14), torques (15)-(22) and the adaptive laws (17)-(20), with the
same formulas in the same order of operations as the numpy code (the two agree to
rounding; ``tests/controllers/test_ppc_kernel.py`` holds them to 1e-9 and checks the flags).
A change to the numpy law in ``ppc.py`` or ``obstacle_strategy.py`` must be mirrored here;
that test fails otherwise.

It reads only the controller's inputs (the :class:`~formation_env.sensing.Sensing`
arrays) and its own state, like the numpy step. numba is the optional ``fast`` extra; the
kernel is compiled on first use and cached on disk (see :mod:`formation_env.compiled`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from formation_env.compiled import sensing as pk
from formation_env.compiled.env_step import register_tick
from formation_env.compiled.jit import JIT_OPTIONS, PARALLEL_MIN_ROBOTS, clip, njit, run_split, wrap
from formation_env.compiled.sensing_records import SensingBuffers

if TYPE_CHECKING:
    from baselines.ppc_config import PPCConfig

# ---------------------------------------------------------------- parameter layout
(
    P_K1,
    P_K2,
    P_K3,
    P_K4,
    P_K5,
    P_SIG_LIN,
    P_SIG_ANG,
    P_LEAK_R,
    P_LEAK_L,
    P_DELTA,
    P_EPS_FLOOR,
    P_RHO_MIN,
    P_BIAS_MAX,
    P_FILTER_TIME,
    P_D_END,
    P_D_RATE,
    P_END,
    P_RATE,
    P_AXLE,
    P_SIDE_SMOOTH,
    P_MATCH_TOL,
    N_PARAMS,
) = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 21, 26, 27, 28, 29)
"""Indices into the float parameter vector; ``P_END`` and ``P_RATE`` start the five
funnel end widths and rates (e1..e5; index 0 unused: the distance funnel has its own)."""

F_PRINTED, F_ADAPTIVE, F_AVOID, F_OWN_SIDE, F_RELAY, F_CENTRED, F_BLEND, F_DEPTH, N_FLAGS = (
    0,
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
)
"""Indices into the integer flag vector."""

# diagnostics buffer (B, F, N_DIAG): what PPCController.diagnostics() reports of a step
(
    D_Z,
    D_EPS,
    D_WIDTH,
    D_LOWER,
    D_UPPER,
    D_BEARING_REF,
    D_V_VIRTUAL,
    D_W_VIRTUAL,
    D_ACTIVATION,
    D_ACTIVE,
    N_DIAG,
) = 0, 5, 10, 15, 16, 17, 18, 19, 20, 21, 22

Z_LIMIT = 1.0 - 1e-9  # baselines.funnel.Z_LIMIT


class PPCState(NamedTuple):
    """A PPCController's state as the kernels take it (the controller's attributes of the
    same names; arrays (B, F, ...)), updated in place by a compiled step."""

    params: np.ndarray  # (N_PARAMS,) float, indexed by P_*
    flags: np.ndarray  # (N_FLAGS,) int64, indexed by F_*
    elapsed: np.ndarray  # (B, F) [s]
    bearing_filtered: np.ndarray  # (B, F) psi_f [rad]
    heading_error: np.ndarray  # (B, F) e3 [rad]
    rho_hat: np.ndarray  # (B, F, 2)
    zeta_hat: np.ndarray  # (B, F, 2) [N m]
    start_width: np.ndarray  # (B, F, 5)
    distance_start: np.ndarray  # (B, F, 2)
    avoid_range: np.ndarray  # (B, F) [m]
    start_offset: np.ndarray  # (B, F, 2) [m, rad] initial offsets of the start blend
    depth_scale: np.ndarray  # (F,) bearing-rate divisor (depth_relax)
    blend_time: np.ndarray  # (F,) duration of the start blend [s]
    max_abs_z: np.ndarray  # (B, F, 5)
    violation: np.ndarray  # (B, F) bool
    diag: np.ndarray  # (B, F, N_DIAG), layout D_*


class PPCInputs(NamedTuple):
    """What a PPC tick reads of the sensing record (:class:`~formation_env.sensing.Sensing`
    fields of the same names; (B, F) float [m, rad, m/s, rad/s], the obstacle slots
    (B, F, K)): the reference offsets of reference mode are zero otherwise; ``obstacle_*``
    and ``leader_obstacle_*`` the surface distance [m], bearing [rad], radius [m] and mask
    of the own and the relayed obstacle slots."""

    distance: np.ndarray
    bearing: np.ndarray
    heading_diff: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    desired_distance: np.ndarray
    desired_bearing: np.ndarray
    distance_offset: np.ndarray
    bearing_offset: np.ndarray
    obstacle_distance: np.ndarray
    obstacle_bearing: np.ndarray
    obstacle_radius: np.ndarray
    obstacle_mask: np.ndarray  # bool
    leader_obstacle_distance: np.ndarray
    leader_obstacle_bearing: np.ndarray
    leader_obstacle_radius: np.ndarray
    leader_obstacle_mask: np.ndarray  # bool


_DBL_MAX = float(np.finfo(np.float64).max)


def parameters(config: PPCConfig, axle_offset: float) -> tuple[np.ndarray, np.ndarray]:
    """The float parameter vector (N_PARAMS,) and flag vector (N_FLAGS,) of ``config``."""
    c, o = config, config.obstacle
    p = np.zeros(N_PARAMS)
    p[[P_K1, P_K2, P_K3, P_K4, P_K5]] = (
        c.k_distance,
        c.k_bearing,
        c.k_heading,
        c.k_linear,
        c.k_angular,
    )
    p[[P_SIG_LIN, P_SIG_ANG, P_LEAK_R, P_LEAK_L, P_DELTA, P_EPS_FLOOR]] = (
        c.sigma_linear,
        c.sigma_angular,
        c.bias_leak_right,
        c.bias_leak_left,
        c.regularisation,
        c.printed_eps_floor,
    )
    p[[P_RHO_MIN, P_BIAS_MAX, P_FILTER_TIME, P_D_END, P_D_RATE]] = (
        c.effectiveness_min,
        c.bias_max,
        c.bearing_filter_time,
        c.distance_end,
        c.distance_rate,
    )
    p[P_END : P_END + 5] = c.distance_end, c.bearing_end, c.heading_end, c.linear_end, c.angular_end
    p[P_RATE : P_RATE + 5] = (
        c.distance_rate,
        c.bearing_rate,
        c.heading_rate,
        c.linear_rate,
        c.angular_rate,
    )
    p[[P_AXLE, P_SIDE_SMOOTH, P_MATCH_TOL]] = axle_offset, o.side_smoothing, o.match_tolerance
    flags = np.zeros(N_FLAGS, dtype=np.int64)
    flags[:] = (
        c.variant == "printed",
        c.adaptive,
        o.enabled,
        o.avoid_side == "own",
        o.use_leader_relay,
        c.distance_normalisation == "centred",
        c.start_blend_time > 0,
        c.depth_relax > 0,
    )
    return p, flags


@njit(inline="always", **JIT_OPTIONS)
def _transform(z: float) -> tuple[float, float]:
    """(eps, d eps / dz) of funnel.transform / transform_gain at the saturated z."""
    zs = clip(z, -Z_LIMIT, Z_LIMIT)
    return math.log1p(zs) - math.log1p(-zs), 2.0 / ((1.0 - zs) * (1.0 + zs))


@njit(inline="always", **JIT_OPTIONS)
def _inverse(x: float, printed: bool, floor: float, delta: float) -> float:
    """PPCController._inverse: 1/x as printed (|x| floored) or x / (x^2 + delta)."""
    if printed:
        sign = 1.0 if x >= 0 else -1.0
        ax = abs(x)
        return sign / (ax if ax > floor or ax != ax else floor)
    return x / (x * x + delta)


@njit(inline="always", **JIT_OPTIONS)
def _nan_to_num(x: float, nan: float, big: float) -> float:
    """np.nan_to_num(x, nan=nan, posinf=big, neginf=-big)."""
    if x != x:
        return nan
    if x == math.inf:
        return big
    if x == -math.inf:
        return -big
    return x


@njit(inline="always", **JIT_OPTIONS)
def _bearing_ref(
    b: int,
    f: int,
    p: np.ndarray,
    flags: np.ndarray,
    distance: np.ndarray,
    bearing: np.ndarray,
    heading_diff: np.ndarray,
    dd: float,
    desired_bearing: np.ndarray,
    o_dist: np.ndarray,
    o_bear: np.ndarray,
    o_rad: np.ndarray,
    o_mask: np.ndarray,
    l_dist: np.ndarray,
    l_bear: np.ndarray,
    l_rad: np.ndarray,
    l_mask: np.ndarray,
    avoid_range: np.ndarray,
) -> tuple[float, float, bool]:
    """obstacle_strategy.modified_bearing of one follower: (psi_bar_d, activation, active).
    ``dd``: the distance reference [m]; ``o_*`` / ``l_*`` (B, F, K): the own / relayed
    obstacle slots (surface distance, bearing, radius, mask)."""
    psi_d = desired_bearing[b, f]
    n_k = o_mask.shape[2]
    if flags[F_AVOID] == 0 or n_k == 0:
        return psi_d, 0.0, False
    k = 0  # nearest obstacle (np.argmin over the masked distances: first minimum)
    best = math.inf
    for j in range(n_k):
        dj = o_dist[b, f, j] if o_mask[b, f, j] else math.inf
        if dj < best:
            best, k = dj, j
    has = o_mask[b, f, k]
    if not has:
        return psi_d, 0.0, False
    d_jb = o_dist[b, f, k]
    ra = avoid_range[b, f]
    if not d_jb <= ra:  # outside the initiation range: psi_bar_d = psi_d
        return psi_d, 0.0, False
    bear = o_bear[b, f, k]
    r_o = o_rad[b, f, k]
    d_jb_c = d_jb + r_o
    cx, cy = d_jb_c * math.cos(bear), d_jb_c * math.sin(bear)
    d, psi, th = distance[b, f], bearing[b, f], heading_diff[b, f]
    phi = wrap(psi - th)
    px, py = d * math.cos(phi), -d * math.sin(phi)
    gx, gy = px - cx, py - cy
    lc = math.hypot(gx, gy)  # (7)
    varpi = wrap(th - math.atan2(gy, gx))
    n_l = l_mask.shape[2]
    if flags[F_RELAY] != 0 and n_l > 0:
        a = p[P_AXLE]
        c, s = math.cos(th), math.sin(th)
        gap_m = math.inf
        qx_m = qy_m = 0.0
        for j in range(n_l):
            ldc = l_dist[b, f, j] + l_rad[b, f, j]
            qx = ldc * math.cos(l_bear[b, f, j]) + a
            qy = ldc * math.sin(l_bear[b, f, j])
            if j == 0:
                qx_m, qy_m = qx, qy
            if l_mask[b, f, j]:
                fx = px + c * qx - s * qy
                fy = py + s * qx + c * qy
                gap = math.hypot(fx - cx, fy - cy)
                if gap < gap_m:
                    gap_m, qx_m, qy_m = gap, qx, qy
        if gap_m <= p[P_MATCH_TOL]:
            lc = math.hypot(qx_m, qy_m)
            varpi = wrap(-math.atan2(-qy_m, -qx_m))
    rc = ra + r_o
    lc_safe = lc if lc > 1e-9 or lc != lc else 1e-9
    cos1 = (dd * dd + rc * rc - lc_safe * lc_safe) / (2.0 * dd * rc)
    cos2 = (lc_safe * lc_safe + rc * rc - dd * dd) / (2.0 * lc_safe * rc)
    beta = math.acos(clip(cos1, -1.0, 1.0)) + math.acos(clip(cos2, -1.0, 1.0)) - math.pi
    if flags[F_OWN_SIDE] == 0:
        full = varpi + beta * math.tanh(varpi / p[P_SIDE_SMOOTH])  # (6) as printed
    else:
        full = varpi - beta * math.tanh(wrap(psi - varpi) / p[P_SIDE_SMOOTH])
    vartheta = wrap(full - psi_d)
    activation = math.tanh(ra - d_jb)
    return wrap(psi_d + vartheta * activation), activation, True


@njit(**JIT_OPTIONS)
def ppc_step(
    lo: int,
    hi: int,
    dt: float,
    sensed: PPCInputs,
    state: PPCState,
    torque: np.ndarray,
) -> None:
    """One tick of PPCController.step for environments lo..hi, state updated in place.

    ``sensed``: the tick's inputs (:class:`PPCInputs`); ``state``: the controller's state
    (:class:`PPCState`; ``params``, ``flags``, ``start_offset``, ``depth_scale`` and
    ``blend_time`` are read only, ``diag`` (B, F, N_DIAG) is written, layout D_*).
    Output: ``torque`` (B, F, 2) [N m].
    """
    p, flags, diag = state.params, state.flags, state.diag
    distance = sensed.distance
    bearing = sensed.bearing
    heading_diff = sensed.heading_diff
    v = sensed.v
    omega = sensed.omega
    desired_distance = sensed.desired_distance
    desired_bearing = sensed.desired_bearing
    distance_offset = sensed.distance_offset
    bearing_offset = sensed.bearing_offset
    o_dist = sensed.obstacle_distance
    o_bear = sensed.obstacle_bearing
    o_rad = sensed.obstacle_radius
    o_mask = sensed.obstacle_mask
    l_dist = sensed.leader_obstacle_distance
    l_bear = sensed.leader_obstacle_bearing
    l_rad = sensed.leader_obstacle_radius
    l_mask = sensed.leader_obstacle_mask
    elapsed = state.elapsed
    bearing_filtered = state.bearing_filtered
    heading_error = state.heading_error
    rho_hat = state.rho_hat
    zeta_hat = state.zeta_hat
    start_width = state.start_width
    distance_start = state.distance_start
    avoid_range = state.avoid_range
    start_offset = state.start_offset
    depth_scale = state.depth_scale
    blend_time = state.blend_time
    max_abs_z = state.max_abs_z
    violation = state.violation
    printed = flags[F_PRINTED] != 0
    k1, k2, k3, k4, k5 = p[P_K1], p[P_K2], p[P_K3], p[P_K4], p[P_K5]
    sig_l, sig_w = p[P_SIG_LIN], p[P_SIG_ANG]
    floor, delta = p[P_EPS_FLOOR], p[P_DELTA]
    a = p[P_AXLE]
    gain_filter = 1.0 - math.exp(-dt / p[P_FILTER_TIME])
    w = np.empty(5)
    e = np.empty(5)
    blend_on = flags[F_BLEND] != 0
    for b in range(lo, hi):
        for f in range(distance.shape[1]):
            t = elapsed[b, f]
            dd_ref = desired_distance[b, f] + distance_offset[b, f]  # reference.shaped_distance
            blend = 0.0
            if blend_on:  # funnel.start_blend: the smooth start of the reference
                x = min(max(t / blend_time[f], 0.0), 1.0)
                blend = 1.0 - x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
                dd_ref = dd_ref + start_offset[b, f, 0] * blend
            psi_bar, activation, active = _bearing_ref(
                b,
                f,
                p,
                flags,
                distance,
                bearing,
                heading_diff,
                dd_ref,
                desired_bearing,
                o_dist,
                o_bear,
                o_rad,
                o_mask,
                l_dist,
                l_bear,
                l_rad,
                l_mask,
                avoid_range,
            )
            off = bearing_offset[b, f]  # reference.shaped_bearing: after (6)
            if blend_on:
                off = off + start_offset[b, f, 1] * blend
            if off != 0.0:
                psi_bar = wrap(psi_bar + off)
            # funnels (10) at the controller clock
            decay = math.exp(-p[P_D_RATE] * t)
            lower = (distance_start[b, f, 0] - p[P_D_END]) * decay + p[P_D_END]
            upper = (distance_start[b, f, 1] - p[P_D_END]) * decay + p[P_D_END]
            for n in range(1, 5):
                end = p[P_END + n]
                rate = p[P_RATE + n]
                if n == 1 and flags[F_DEPTH] != 0:
                    rate = rate / depth_scale[f]
                w[n] = (start_width[b, f, n] - end) * math.exp(-rate * t) + end
            w[0] = 0.5 * (lower + upper)
            # errors (8), normalisation (9), virtual controls (12)-(13)
            psi = bearing[b, f]
            phi = wrap(psi - heading_diff[b, f])
            e[0] = distance[b, f] - dd_ref
            e[1] = wrap(psi - bearing_filtered[b, f])
            if flags[F_CENTRED] != 0 and e[0] > -lower and e[0] < upper:
                z1 = e[0] * (lower + upper) / (2.0 * lower * upper + e[0] * (upper - lower))
            else:
                z1 = (2.0 * e[0] + lower - upper) / (lower + upper)
            z2 = e[1] / w[1]
            eps1, gain1 = _transform(z1)
            eps2, gain2 = _transform(z2)
            cphi, sphi = math.cos(phi), math.sin(phi)
            v_virtual = k1 * eps1 * cphi - k2 * eps2 * sphi  # (12)
            w_virtual = -(k1 * eps1 * sphi + k2 * eps2 * cphi) / a  # (13)
            e[2] = heading_error[b, f]
            e[3] = v[b, f] - v_virtual
            e[4] = omega[b, f] - w_virtual
            bad = False
            eps3 = eps4 = eps5 = gain4 = gain5 = 0.0
            for n in range(5):
                if n == 0:
                    z, eps_n, gain_n = z1, eps1, gain1
                elif n == 1:
                    z, eps_n, gain_n = z2, eps2, gain2
                else:
                    z = e[n] / w[n]
                    eps_n, gain_n = _transform(z)
                bad |= not abs(z) < 1.0
                az = abs(z) if math.isfinite(z) else math.inf
                if az > max_abs_z[b, f, n]:
                    max_abs_z[b, f, n] = az
                diag[b, f, D_Z + n] = z
                diag[b, f, D_EPS + n] = eps_n
                diag[b, f, D_WIDTH + n] = w[n]
                if n == 2:
                    eps3 = eps_n
                elif n == 3:
                    eps4, gain4 = eps_n, gain_n
                elif n == 4:
                    eps5, gain5 = eps_n, gain_n
            if bad:
                violation[b, f] = True
            # torques (15)-(22)
            xi4 = gain4 * eps4 / w[3]
            xi5 = gain5 * eps5 / w[4]
            xi_plus, xi_minus = xi4 + xi5, xi4 - xi5
            rho_r, rho_l = rho_hat[b, f, 0], rho_hat[b, f, 1]
            zeta_r, zeta_l = zeta_hat[b, f, 0], zeta_hat[b, f, 1]
            t4 = sig_l * (2.0 / gain4) * w[3] / 4.0 * _inverse(eps4, printed, floor, delta)
            t5 = sig_w * (2.0 / gain5) * w[4] / 4.0 * _inverse(eps5, printed, floor, delta)
            half4, half5 = 0.5 * k4 * eps4, 0.5 * k5 * eps5
            alpha_r = half4 + half5 + zeta_r + (t4 + t5) * rho_r  # (15)
            rho_l_16 = rho_r if printed else rho_l
            alpha_l = half4 - half5 + zeta_l + t4 * rho_l_16 - t5 * rho_l  # (16)
            g_r, g_l = 1.0 / rho_r, 1.0 / rho_l
            x_r = xi_plus * g_r * alpha_r
            x_l = xi_minus * g_l * alpha_l
            torque[b, f, 0] = _nan_to_num(
                -x_r * g_r * alpha_r / math.hypot(x_r, sig_l), 0.0, 1e12
            )  # (21)
            torque[b, f, 1] = _nan_to_num(
                -x_l * g_l * alpha_l / math.hypot(x_l, sig_w), 0.0, 1e12
            )  # (22)
            # state updates (explicit Euler over dt, exact for the linear filter)
            psi_f = bearing_filtered[b, f]
            bearing_filtered[b, f] = wrap(psi_f + gain_filter * wrap(psi_bar - psi_f))
            theta_a_dot_rel = -k3 * eps3 + w_virtual  # (14)
            heading_error[b, f] = wrap(heading_error[b, f] + dt * (theta_a_dot_rel - omega[b, f]))
            if flags[F_ADAPTIVE] != 0:
                xi_left = xi_plus if printed else xi_minus  # (20)
                zd_r = _nan_to_num(xi_plus - p[P_LEAK_R] * zeta_r, 0.0, _DBL_MAX)  # (17)
                zd_l = _nan_to_num(xi_minus - p[P_LEAK_L] * zeta_l, 0.0, _DBL_MAX)  # (18)
                rd_r = _nan_to_num(
                    sig_l * (1.0 - rho_r) - xi_plus * alpha_r / rho_r, 0.0, _DBL_MAX
                )  # (19)
                rd_l = _nan_to_num(
                    sig_w * (1.0 - rho_l) - xi_left * alpha_l / rho_l, 0.0, _DBL_MAX
                )  # (20)
                zn_r, zn_l = zeta_r + dt * zd_r, zeta_l + dt * zd_l
                if not printed:  # projection of zeta_hat (not in the printed law)
                    zn_r = clip(zn_r, -p[P_BIAS_MAX], p[P_BIAS_MAX])
                    zn_l = clip(zn_l, -p[P_BIAS_MAX], p[P_BIAS_MAX])
                zeta_hat[b, f, 0], zeta_hat[b, f, 1] = zn_r, zn_l
                rho_hat[b, f, 0] = clip(rho_r + dt * rd_r, p[P_RHO_MIN], 1.0)
                rho_hat[b, f, 1] = clip(rho_l + dt * rd_l, p[P_RHO_MIN], 1.0)
            elapsed[b, f] = t + dt
            diag[b, f, D_LOWER] = lower
            diag[b, f, D_UPPER] = upper
            diag[b, f, D_BEARING_REF] = psi_bar
            diag[b, f, D_V_VIRTUAL] = v_virtual
            diag[b, f, D_W_VIRTUAL] = w_virtual
            diag[b, f, D_ACTIVATION] = activation
            diag[b, f, D_ACTIVE] = 1.0 if active else 0.0


@njit(**JIT_OPTIONS)
def ppc_tick(
    lo: int, hi: int, dt: float, buffers: SensingBuffers, state: PPCState, torque: np.ndarray
) -> None:
    """:func:`ppc_step` on the sensing buffers of :mod:`formation_env.compiled.sensing`:
    the controller tick of a fused env step."""
    out_float, out_obstacle, out_mask = buffers.floats, buffers.obstacles, buffers.obstacle_masks
    sensed = PPCInputs(
        out_float[pk.FLOAT_DISTANCE],
        out_float[pk.FLOAT_BEARING],
        out_float[pk.FLOAT_HEADING_DIFF],
        out_float[pk.FLOAT_V],
        out_float[pk.FLOAT_OMEGA],
        out_float[pk.FLOAT_DESIRED_DISTANCE],
        out_float[pk.FLOAT_DESIRED_BEARING],
        out_float[pk.FLOAT_DISTANCE_OFFSET],
        out_float[pk.FLOAT_BEARING_OFFSET],
        out_obstacle[pk.OBSTACLE_DISTANCE],
        out_obstacle[pk.OBSTACLE_BEARING],
        out_obstacle[pk.OBSTACLE_RADIUS],
        out_mask[pk.OBSTACLE_MASK],
        out_obstacle[pk.OBSTACLE_LEADER_DISTANCE],
        out_obstacle[pk.OBSTACLE_LEADER_BEARING],
        out_obstacle[pk.OBSTACLE_LEADER_RADIUS],
        out_mask[pk.OBSTACLE_MASK_LEADER],
    )
    ppc_step(lo, hi, dt, sensed, state, torque)


ENV_STEP = register_tick(PPCState, ppc_tick)
"""The fused env step of the PPC: the engine's loop
(:func:`formation_env.compiled.env_step.env_step_loop`) compiled with :func:`ppc_tick`."""


def run(args: tuple[Any, ...], batch: int, followers: int) -> None:
    """:func:`ppc_step` over the whole batch (``args`` from ``dt`` on), split over the
    simulator's worker threads from B * F >= PARALLEL_MIN_ROBOTS."""
    run_split(ppc_step, batch, args, batch * followers >= PARALLEL_MIN_ROBOTS)
