"""Optional compiled fast path for the physics sub-steps of :class:`~formation_env.core.FormationSim`.

Between two inner-loop controller ticks the commanded torque is held, so the physics of
those sub-steps needs nothing from Python: fault evaluation (3)-(4) at each sub-step
start, RK4 of every follower (1)-(2) and of the kinematic leader, the divergence guard,
the events after each sub-step (robot-robot collisions, obstacle clearance,
connectivity) and the per-step and per-episode accumulators. :class:`StepKernel` runs
that whole block in one numba-compiled call per controller tick (one call per env step
in ``torque`` mode), looping over (environment, robot) in compiled code instead of
issuing ~150 small numpy operations per sub-step.

Semantics are those of the numpy sub-step loop of :meth:`FormationSim.step`: the same
formulas in the same order of operations, so the two paths usually agree bit for bit;
where numpy's SIMD ``exp``/``sin`` and libm differ in the last bit, trajectories differ
by rounding (``tests/test_kernels.py`` holds them to 1e-9 and checks every flag). A
change to that loop in core.py must be mirrored in :func:`_advance`; the end-to-end test
(``fast=True`` vs ``fast=False``) fails otherwise.

Each environment is computed independently by the same code, so results never depend on
the batch size or on the number of threads. Large batches are split over
:data:`THREADS` Python threads (the compiled code releases the GIL), so there is only
one compiled function and no parallel-backend compile.

numba is an optional extra (``pip install formation-env[fast]``); without it (or with
``FORMATION_ENV_DISABLE_NUMBA=1``) :data:`AVAILABLE` is False and the simulator keeps its
numpy path. Compiled code is cached on disk (``cache=True``: in ``__pycache__`` next to
this file, or numba's user cache when that is read-only, or ``NUMBA_CACHE_DIR``), so only
the first use after an install pays the compile time (docs/performance.md).

Pairwise robot-robot checks are a compiled loop over the N(N-1)/2 pairs of each
environment (no (B, N, N) temporaries); a pair's square root is taken only when its
squared distance is within rounding of R_m^2, so ``distance < R_m`` is decided exactly
as in numpy.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from formation_env.config import FormationConfig
    from formation_env.core import FormationSim

_numba: Any
try:  # optional extra
    import numba as _numba
except ImportError:  # pragma: no cover - exercised on machines without numba
    _numba = None

AVAILABLE: bool = _numba is not None and os.environ.get("FORMATION_ENV_DISABLE_NUMBA", "") == ""
"""True when numba is importable (and ``FORMATION_ENV_DISABLE_NUMBA`` is not set)."""

PARALLEL_MIN_ROBOTS = 2048
"""Batches with at least this many followers (B * F) are split over :data:`THREADS`
threads (the kernel releases the GIL); smaller ones run on the calling thread."""

FUSED_PARALLEL_MIN_ROBOTS = 64
"""The fused env step (formation_env.fused: one thread dispatch per env step, not per
tick) is split over threads from this many followers (B * F) on. Measured on 2 free cores
(default scenario, wall per env step, 1 vs 2 threads): B = 8: 280 vs 328 us, 16: 380 vs
380, 32: 644 vs 508, 64: 1180 vs 790."""

THREADS = max(1, int(os.environ.get("FORMATION_ENV_THREADS", "0")) or (os.cpu_count() or 1))
"""Threads for large batches (environment variable ``FORMATION_ENV_THREADS``, default:
the number of CPUs)."""

TWO_PI = 2.0 * np.pi
_PI = float(np.pi)
_FIGURE_EIGHT = 2.0 * np.pi**2  # as in leader.leader_velocity


def _identity_jit(*args: Any, **kwargs: Any) -> Any:
    """Stand-in decorator when numba is missing (the kernels are then never called)."""
    if args and callable(args[0]):
        return args[0]
    return lambda fn: fn


_njit: Any = _numba.njit if _numba is not None else _identity_jit


# --------------------------------------------------------------------------- pieces
# error_model="numpy": a division by zero gives inf/nan as in the numpy path (no exception).
# The small helpers are inlined at numba level: called per robot and stage, an out-of-line
# call passing array structs cost as much as the arithmetic (measured: inlining them and
# the fault and disturbance loops halves the kernel's time for ~1 s more compile).
_KW = {"cache": True, "nogil": True, "error_model": "numpy"}


@_njit(inline="always", **_KW)
def _wrap(x: float) -> float:
    """geometry.wrap_angle: pi - mod(pi - x, 2 pi), numpy's floor-modulo semantics."""
    return _PI - (_PI - x) % TWO_PI  # numba's float % is Python's (and numpy's) floor modulo


@_njit(inline="always", **_KW)
def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip of a scalar (NaN stays NaN)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@_njit(inline="always", **_KW)
def _leader_vw(b: int, t: float, kind: np.ndarray, speed: np.ndarray, ramp: np.ndarray,
               turn: np.ndarray, period: np.ndarray, phase: np.ndarray, turn_time: np.ndarray,
               r_amp: np.ndarray, r_freq: np.ndarray, r_phase: np.ndarray) -> tuple[float, float]:
    """leader.leader_velocity (v, omega) of environment b at time t."""
    v = speed[b] * (1.0 - math.exp(-max(t, 0.0) / ramp[b]))
    k = kind[b]
    w = 0.0
    if k == 1:  # circle
        w = turn[b]
    elif k == 2:  # sinusoid
        w = turn[b] * math.sin(2.0 * _PI * t / period[b] + phase[b])
    elif k == 3:  # figure_eight
        w = (_FIGURE_EIGHT / period[b]) * math.sin(2.0 * _PI * t / period[b])
    elif k == 4:  # random
        s = 0.0
        for c in range(r_amp.shape[1]):
            s += r_amp[b, c] * math.sin(r_freq[b, c] * t + r_phase[b, c])
        w = s
    elif k == 5:  # straight_turn
        w = turn[b] * (1.0 - math.exp(-max(t - turn_time[b], 0.0)))
    return v, w


@_njit(inline="always", **_KW)
def _follower_rhs(th: float, v: float, w: float, u_sum: float, u_diff: float, a: float,
                  k: np.ndarray) -> tuple[float, float, float, float, float]:
    """dynamics.follower_derivative of one follower; ``k`` = the 10 coefficients of (2)
    in COEFFICIENT_NAMES order, ``u_sum``/``u_diff`` = u_r +/- u_l."""
    return _follower_rhs_trig(math.cos(th), math.sin(th), v, w, u_sum, u_diff, a, k)


@_njit(inline="always", **_KW)
def _follower_rhs_trig(cs: float, sn: float, v: float, w: float, u_sum: float, u_diff: float,
                       a: float, k: np.ndarray) -> tuple[float, float, float, float, float]:
    """:func:`_follower_rhs` with cos and sin of the heading already evaluated."""
    return (v * cs - a * w * sn, v * sn + a * w * cs, w,
            (k[2] * w * w - k[4] * v - k[5] * w + k[8] * u_sum) / k[0],
            (-k[3] * w * v - k[6] * v - k[7] * w + k[9] * u_diff) / k[1])


@_njit(inline="always", **_KW)
def _rk4_follower(x: np.ndarray, k: np.ndarray, tq0: float, tq1: float, d: np.ndarray,
                  h: float, a: float, cs0: float, sn0: float) -> None:
    """dynamics.rk4_followers of one follower state ``x`` (5,) in place; ``d`` (3, 2) is the
    disturbance at t, t + h/2 and t + h; ``cs0``, ``sn0`` = cos, sin of the heading x[2]."""
    half_h = 0.5 * h
    x0, y0, th0, v0, w0 = x[0], x[1], x[2], x[3], x[4]
    u0, u1 = tq0 + d[0, 0], tq1 + d[0, 1]
    k1x, k1y, k1t, k1v, k1w = _follower_rhs_trig(cs0, sn0, v0, w0, u0 + u1, u0 - u1, a, k)
    u0, u1 = tq0 + d[1, 0], tq1 + d[1, 1]
    k2x, k2y, k2t, k2v, k2w = _follower_rhs(th0 + half_h * k1t, v0 + half_h * k1v,
                                            w0 + half_h * k1w, u0 + u1, u0 - u1, a, k)
    k3x, k3y, k3t, k3v, k3w = _follower_rhs(th0 + half_h * k2t, v0 + half_h * k2v,
                                            w0 + half_h * k2w, u0 + u1, u0 - u1, a, k)
    u0, u1 = tq0 + d[2, 0], tq1 + d[2, 1]
    k4x, k4y, k4t, k4v, k4w = _follower_rhs(th0 + h * k3t, v0 + h * k3v, w0 + h * k3w,
                                            u0 + u1, u0 - u1, a, k)
    sixth_h = h / 6.0
    x[0] = x0 + sixth_h * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    x[1] = y0 + sixth_h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
    x[2] = th0 + sixth_h * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
    x[3] = v0 + sixth_h * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    x[4] = w0 + sixth_h * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)


@_njit(inline="always", **_KW)
def _leader_rhs(th: float, v: float, w: float, a: float) -> tuple[float, float, float]:
    cs, sn = math.cos(th), math.sin(th)
    return v * cs - a * w * sn, v * sn + a * w * cs, w


@_njit(inline="always", **_KW)
def _rk4_leader(p: np.ndarray, vw: np.ndarray, h: float, a: float, cs0: float,
                sn0: float) -> None:
    """dynamics.rk4_leader of one pose ``p`` (3,) in place; ``vw`` (3, 2) = (v, omega)
    at t, t + h/2 and t + h; ``cs0``, ``sn0`` = cos, sin of the heading p[2]."""
    half_h = 0.5 * h
    x0, y0, th0 = p[0], p[1], p[2]
    v0, w0 = vw[0, 0], vw[0, 1]
    k1x, k1y, k1t = v0 * cs0 - a * w0 * sn0, v0 * sn0 + a * w0 * cs0, w0
    k2x, k2y, k2t = _leader_rhs(th0 + half_h * k1t, vw[1, 0], vw[1, 1], a)
    k3x, k3y, k3t = _leader_rhs(th0 + half_h * k2t, vw[1, 0], vw[1, 1], a)
    k4x, k4y, k4t = _leader_rhs(th0 + h * k3t, vw[2, 0], vw[2, 1], a)
    sixth_h = h / 6.0
    p[0] = x0 + sixth_h * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
    p[1] = y0 + sixth_h * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
    p[2] = th0 + sixth_h * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)


@_njit(**_KW)
def _collisions(pos: np.ndarray, collision_radius: float, hit: np.ndarray) -> None:
    """events.pair_distances < R_m, any over the others, for the N robots ``pos`` (N, 3)."""
    n = pos.shape[0]
    r2_hi = collision_radius * collision_radius * (1.0 + 1e-12)
    for i in range(n):
        hit[i] = False
    for i in range(n):
        xi, yi = pos[i, 0], pos[i, 1]
        for j in range(i + 1, n):
            dx = xi - pos[j, 0]
            dy = yi - pos[j, 1]
            s2 = dx * dx + dy * dy
            # sqrt only near the threshold: the comparison is exactly sqrt(s2) < R_m
            if s2 < r2_hi and math.sqrt(s2) < collision_radius:
                hit[i] = True
                hit[j] = True


@_njit(inline="always", **_KW)
def _clearance(x: float, y: float, obstacles: np.ndarray, b: int, collision_radius: float) -> float:
    """events.compute_events clearance of one robot (+inf without obstacles)."""
    if obstacles.shape[1] == 0:
        return np.inf
    best = np.inf
    for k in range(obstacles.shape[1]):
        dx = obstacles[b, k, 0] - x
        dy = obstacles[b, k, 1] - y
        surface = math.sqrt(dx * dx + dy * dy) - obstacles[b, k, 2]
        if surface < best or surface != surface:
            best = surface
    return best - collision_radius


# --------------------------------------------------------------------------- the block
@_njit(**_KW)
def _advance(
    b_lo: int, b_hi: int, n_sub: int, h: float, a: float, collision_radius: float,
    comm_range: float, tau_max: float, steady_threshold: float, parents: np.ndarray,
    time: np.ndarray, ticks: np.ndarray, leader_pose: np.ndarray, followers: np.ndarray,
    command: np.ndarray, leader: tuple, faults: tuple, disturbance: tuple,
    plant: np.ndarray, obstacles: np.ndarray, formation: tuple, step_acc: tuple, stats: tuple,
    applied_torque: np.ndarray, commanded_torque: np.ndarray, limit: float,
    zero_persists: bool,
) -> None:
    """Advance environments b_lo .. b_hi - 1 by ``n_sub`` physics sub-steps under the held
    command; one iteration per sub-step mirrors the sub-step loop of FormationSim.step.
    ``plant`` (B, F, 10) holds the coefficients of (2) in COEFFICIENT_NAMES order.

    Divergence (core.DIVERGENCE_LIMIT): when any follower state of an environment leaves
    |x| < ``limit`` (or is NaN) after a sub-step, that environment keeps its previous
    follower states, applies zero torque, its command counts as zero for that sub-step
    (and, when ``zero_persists``, i.e. with an inner loop, until the block ends) and
    ``diverged[b]`` is set."""
    l_kind, l_speed, l_ramp, l_turn, l_period, l_phase, l_turn_time, l_ramp_amp, l_rfreq, \
        l_rphase = leader
    f_start, f_end, f_eff, f_bias, f_bamp, f_bfreq = faults
    d_amp, d_freq, d_phase = disturbance
    dist0, bear0, dist1, bear1, has_switch, switch_time, switch_duration = formation
    collided, obstacle_hit, connected_all, min_clear, cmd_sq, cmd_var, diverged = step_acc
    torque_sq_sum, torque_variation, peak_torque, substeps, steady_substeps, \
        steady_distance_sq, steady_bearing_sq = stats
    nf = followers.shape[1]
    n_comp = d_amp.shape[3]
    n_int = f_start.shape[3]
    n = nf + 1
    half_h = 0.5 * h
    pos = np.empty((n, 3))  # all robots after the sub-step (0 = root leader)
    hit = np.zeros(n, dtype=np.bool_)
    applied = np.empty((nf, 2))
    new = np.empty((nf, 5))
    dist = np.empty((3, 2))
    vw = np.empty((3, 2))
    # Values a sub-step shares with the next one (the same floats, so bit-identical): the
    # disturbance at t + h is the next sub-step's w(t); cos/sin of every robot's heading
    # after the sub-step serve its events (rear-axle points) and the next RK4 first stage.
    dist_next = np.empty((nf, 2))
    cos_h = np.empty(n)
    sin_h = np.empty(n)
    for b in range(b_lo, b_hi):
        cmd_zero = False  # command zeroed after a divergence (until the block ends)
        cos_h[0] = math.cos(leader_pose[b, 2])
        sin_h[0] = math.sin(leader_pose[b, 2])
        for f in range(nf):
            cos_h[f + 1] = math.cos(followers[b, f, 2])
            sin_h[f + 1] = math.sin(followers[b, f, 2])
        for sub in range(n_sub):
            t = time[b]
            t_mid = t + half_h
            t_end = t + h
            # ---- faults (3)-(4) at the sub-step start, the disturbance at the RK4 stage
            # times (faults.Disturbance), RK4 of every follower (1)-(2)
            for f in range(nf):
                for wheel in range(2):
                    loss = 0.0
                    zeta = 0.0
                    for m in range(n_int):  # faults.FaultSchedule.evaluate
                        if t >= f_start[b, f, wheel, m] and t < f_end[b, f, wheel, m]:
                            loss += 1.0 - f_eff[b, f, wheel, m]
                            zeta += f_bias[b, f, wheel, m] + f_bamp[b, f, wheel, m] * math.sin(
                                f_bfreq[b, f, wheel, m] * t)
                    eff = 1.0 - loss
                    applied[f, wheel] = eff * (0.0 if cmd_zero else command[b, f, wheel]) + zeta
                    s0 = 0.0
                    s1 = 0.0
                    s2 = 0.0
                    for c in range(n_comp):  # faults.Disturbance
                        amp_c = d_amp[b, f, wheel, c]
                        frq_c = d_freq[b, f, wheel, c]
                        phs_c = d_phase[b, f, wheel, c]
                        if sub == 0:
                            s0 += amp_c * math.sin(frq_c * t + phs_c)
                        s1 += amp_c * math.sin(frq_c * t_mid + phs_c)
                        s2 += amp_c * math.sin(frq_c * t_end + phs_c)
                    dist[0, wheel] = s0 if sub == 0 else dist_next[f, wheel]
                    dist[1, wheel] = s1
                    dist[2, wheel] = s2
                    dist_next[f, wheel] = s2
                for j in range(5):
                    new[f, j] = followers[b, f, j]
                _rk4_follower(new[f], plant[b, f], applied[f, 0], applied[f, 1], dist, h, a,
                              cos_h[f + 1], sin_h[f + 1])
            blown = False
            for f in range(nf):
                for j in range(5):
                    if not abs(new[f, j]) < limit:
                        blown = True
            if blown:  # keep the last finite state, zero torque
                diverged[b] = True
                for f in range(nf):
                    applied[f, 0] = 0.0
                    applied[f, 1] = 0.0
            else:
                for f in range(nf):
                    for j in range(5):
                        followers[b, f, j] = new[f, j]
            zero_now = cmd_zero or blown
            if blown and zero_persists:
                cmd_zero = True
            # ---- RK4 of the kinematic leader
            for s in range(3):  # (v, omega) at t is the last sub-step's at t + h
                if s == 0 and sub > 0:
                    vw[0, 0], vw[0, 1] = vw[2, 0], vw[2, 1]
                    continue
                ts = t if s == 0 else (t_mid if s == 1 else t_end)
                vw[s, 0], vw[s, 1] = _leader_vw(b, ts, l_kind, l_speed, l_ramp, l_turn,
                                                l_period, l_phase, l_turn_time, l_ramp_amp,
                                                l_rfreq, l_rphase)
            _rk4_leader(leader_pose[b], vw, h, a, cos_h[0], sin_h[0])
            t = t_end
            time[b] = t
            ticks[b] += 1
            # ---- events after the sub-step (events.compute_events)
            for j in range(3):
                pos[0, j] = leader_pose[b, j]
                for f in range(nf):
                    pos[f + 1, j] = followers[b, f, j]
            for r in range(n):
                cos_h[r] = math.cos(pos[r, 2])
                sin_h[r] = math.sin(pos[r, 2])
            _collisions(pos, collision_radius, hit)
            in_window = t > steady_threshold
            s_blend = 0.0
            if in_window and has_switch:
                u = min(max((t - switch_time) / switch_duration, 0.0), 1.0)
                s_blend = 0.5 - 0.5 * math.cos(_PI * u)
            started = substeps[b] > 0  # no torque-variation jump from the rest state
            for f in range(nf):
                p = parents[f]
                xb = pos[p, 0] - a * cos_h[p]
                yb = pos[p, 1] - a * sin_h[p]
                ex = xb - pos[f + 1, 0]
                ey = yb - pos[f + 1, 1]
                edge = math.hypot(ex, ey)
                if hit[f + 1]:
                    collided[b, f] = True
                cl = _clearance(pos[f + 1, 0], pos[f + 1, 1], obstacles, b, collision_radius)
                if cl < 0.0:
                    obstacle_hit[b, f] = True
                if not edge < comm_range:
                    connected_all[b, f] = False
                if cl < min_clear[b, f] or cl != cl:
                    min_clear[b, f] = cl
                # ---- torque statistics at the physics rate
                ap0, ap1 = applied[f, 0], applied[f, 1]
                c0, c1 = command[b, f, 0], command[b, f, 1]
                if zero_now:
                    c0, c1 = 0.0, 0.0
                torque_sq_sum[b, f, 0] += ap0 * ap0
                torque_sq_sum[b, f, 1] += ap1 * ap1
                if started:
                    torque_variation[b, f, 0] += abs(ap0 - applied_torque[b, f, 0])
                    torque_variation[b, f, 1] += abs(ap1 - applied_torque[b, f, 1])
                m_abs = abs(ap0)
                m1 = abs(ap1)
                if m1 > m_abs or m1 != m1:
                    m_abs = m1
                if m_abs > peak_torque[b, f] or m_abs != m_abs:
                    peak_torque[b, f] = m_abs
                q0, q1 = c0 / tau_max, c1 / tau_max
                cmd_sq[b, f] += (q0 * q0 + q1 * q1) / 2.0
                cmd_var[b, f] += ((abs(c0 - commanded_torque[b, f, 0])
                                   + abs(c1 - commanded_torque[b, f, 1])) / 2.0) / tau_max
                applied_torque[b, f, 0] = ap0
                applied_torque[b, f, 1] = ap1
                commanded_torque[b, f, 0] = c0
                commanded_torque[b, f, 1] = c1
                if in_window:
                    d_des, p_des = dist0[f], bear0[f]
                    if has_switch:
                        d_des = dist0[f] + (dist1[f] - dist0[f]) * s_blend
                        p_des = bear0[f] + (bear1[f] - bear0[f]) * s_blend
                    e_d = edge - d_des
                    e_p = _wrap(_wrap(pos[p, 2] - math.atan2(ey, ex)) - p_des)
                    steady_distance_sq[b, f] += e_d * e_d
                    steady_bearing_sq[b, f] += e_p * e_p
            substeps[b] += 1
            if in_window:
                steady_substeps[b] += 1


# --------------------------------------------------------------------------- Python side
@_njit(**_KW)
def _robot_arrays(lo: int, hi: int, time: np.ndarray, leader_pose: np.ndarray,
                  followers: np.ndarray,
                  kind: np.ndarray, speed: np.ndarray, ramp: np.ndarray, turn: np.ndarray,
                  period: np.ndarray, phase: np.ndarray, turn_time: np.ndarray,
                  r_amp: np.ndarray, r_freq: np.ndarray, r_phase: np.ndarray,
                  poses: np.ndarray, vel: np.ndarray) -> None:
    """FormationSim.robot_arrays of environments lo .. hi - 1 into ``poses`` (B, N, 3) and
    ``vel`` (B, N, 2)."""
    for b in range(lo, hi):
        v, w = _leader_vw(b, time[b], kind, speed, ramp, turn, period, phase, turn_time,
                          r_amp, r_freq, r_phase)
        for c in range(3):
            poses[b, 0, c] = leader_pose[b, c]
        vel[b, 0, 0], vel[b, 0, 1] = v, w
        for f in range(followers.shape[1]):
            for c in range(3):
                poses[b, f + 1, c] = followers[b, f, c]
            vel[b, f + 1, 0], vel[b, f + 1, 1] = followers[b, f, 3], followers[b, f, 4]


@_njit(**_KW)
def _fault_state(time: np.ndarray, start: np.ndarray, end: np.ndarray, eff: np.ndarray,
                 bias: np.ndarray, amp: np.ndarray, freq: np.ndarray, out_eff: np.ndarray,
                 out_bias: np.ndarray) -> None:
    """faults.FaultSchedule.evaluate into ``out_eff``, ``out_bias`` (B, F, 2), as the
    sub-step loop of :func:`_advance` evaluates it."""
    for b in range(start.shape[0]):
        t = time[b]
        for f in range(start.shape[1]):
            for wheel in range(2):
                loss = 0.0
                zeta = 0.0
                for m in range(start.shape[3]):
                    if t >= start[b, f, wheel, m] and t < end[b, f, wheel, m]:
                        loss += 1.0 - eff[b, f, wheel, m]
                        zeta += bias[b, f, wheel, m] + amp[b, f, wheel, m] * math.sin(
                            freq[b, f, wheel, m] * t)
                out_eff[b, f, wheel] = 1.0 - loss
                out_bias[b, f, wheel] = zeta


def fault_state(sim: "FormationSim") -> tuple[np.ndarray, np.ndarray]:
    """Compiled ``sim.state.episode.faults.evaluate(sim.state.time)``: (effectiveness,
    bias), each (B, F, 2)."""
    st = sim.state
    assert st is not None
    faults = _episode_arrays(sim)[1]
    shape = st.followers.shape[:2] + (2,)
    eff, bias = np.empty(shape), np.empty(shape)
    _fault_state(_c(st.time), *faults, eff, bias)
    return eff, bias


def _leader_arrays(lead: Any) -> tuple[np.ndarray, ...]:
    """The leader trajectory parameters (leader.LeaderParams) as the kernels take them."""
    return (_c(lead.kind, np.int64), _c(lead.speed), _c(lead.ramp_time), _c(lead.turn_rate),
            _c(lead.period), _c(lead.phase), _c(lead.turn_time), _c(lead.random_amplitude),
            _c(lead.random_frequency), _c(lead.random_phase))


def robot_arrays(sim: "FormationSim") -> tuple[np.ndarray, np.ndarray]:
    """Compiled :meth:`FormationSim.robot_arrays`: poses (B, N, 3), velocities (B, N, 2)."""
    st = sim.state
    assert st is not None
    b, f = st.followers.shape[:2]
    poses, vel = np.empty((b, f + 1, 3)), np.empty((b, f + 1, 2))
    _robot_arrays(0, b, _c(st.time), _c(st.leader_pose), _c(st.followers),
                  *_leader_arrays(st.episode.leader), poses, vel)
    return poses, vel


_PLANT_FIELDS = ("h_v", "h_w", "c_v", "c_w", "d_vv", "d_vw", "d_wv", "d_ww", "b_v", "b_w")


@functools.lru_cache(maxsize=64)
def _formation_arrays(formation: "FormationConfig") -> tuple[Any, ...]:
    """formation.desired's data: desired distance/bearing before and after an optional
    switch, the switch flag, time and duration."""
    d0 = np.asarray(formation.distance, dtype=np.float64)
    p0 = np.asarray(formation.bearing, dtype=np.float64)
    if formation.switch_time is None:
        return d0, p0, d0, p0, False, 0.0, 1.0
    d1 = np.asarray(formation.switch_distance, dtype=np.float64)
    p1 = np.asarray(formation.switch_bearing, dtype=np.float64)
    return d0, p0, d1, p1, True, float(formation.switch_time), float(formation.switch_duration)


def _c(x: np.ndarray, dtype: Any = np.float64) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=dtype)


def _own(obj: Any, name: str, dtype: Any = np.float64, copy: bool = False) -> np.ndarray:
    """``obj.name`` as a C-contiguous array of ``dtype`` that the kernel may write in place
    (a fresh copy when ``copy``, or when the array is not already of that kind)."""
    arr = getattr(obj, name)
    if copy or arr.dtype != dtype or not arr.flags.c_contiguous or not arr.flags.writeable:
        arr = np.array(arr, dtype=dtype, order="C", copy=True)
        setattr(obj, name, arr)
    return arr


def _episode_arrays(sim: "FormationSim") -> tuple[Any, ...]:
    """The episode data the kernel reads (leader, faults, disturbance, plant (B, F, 10),
    obstacles), built once per reset: a partial reset writes new episodes into the same
    arrays, but the stacked plant coefficients are a copy, so the cache is keyed on the
    simulator's reset count and the identity of every source array."""
    st = sim.state
    assert st is not None
    ep = st.episode
    key = (getattr(sim, "resets", 0), id(ep), id(ep.leader), id(ep.faults), id(ep.disturbance),
           id(ep.plant), id(ep.obstacles))
    cached = getattr(sim, "_kernel_episode", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    lead, flt, dist = ep.leader, ep.faults, ep.disturbance
    arrays = (
        _leader_arrays(lead),
        (_c(flt.start), _c(flt.end), _c(flt.effectiveness), _c(flt.bias),
         _c(flt.bias_amplitude), _c(flt.bias_frequency)),
        (_c(dist.amplitude), _c(dist.frequency), _c(dist.phase)),
        np.stack([np.asarray(getattr(ep.plant, name), dtype=np.float64)
                  for name in _PLANT_FIELDS], axis=-1),
        _c(ep.obstacles))
    sim._kernel_episode = (key, arrays)
    return arrays


class StepKernel:
    """The compiled physics of one env step of ``sim``: built once per env step, then
    called once per block of sub-steps with a held command.

    Construction gives ``sim.state`` fresh copies of the arrays the numpy path rebinds
    every sub-step (so arrays a caller kept from an earlier step are never written in
    place) and binds the env step's accumulators (B, F): ``collided``, ``obstacle_hit``,
    ``connected_all`` (bool), ``min_clear`` [m], ``cmd_sq`` (sum over sub-steps of the
    wheel mean of (tau / tau_max)^2) and ``cmd_var`` (sum of the wheel mean of
    |delta tau| / tau_max), all updated in place, and ``diverged`` (B,) bool (see
    :func:`_advance`; a private array when None).

    Args:
        parallel: split the environments over :data:`THREADS` threads (None: when
            B * F >= :data:`PARALLEL_MIN_ROBOTS`); results are identical either way (each
            environment is computed by the same code, independently).
    """

    def __init__(self, sim: "FormationSim", collided: np.ndarray, obstacle_hit: np.ndarray,
                 connected_all: np.ndarray, min_clear: np.ndarray, cmd_sq: np.ndarray,
                 cmd_var: np.ndarray, diverged: np.ndarray | None = None,
                 parallel: bool | None = None) -> None:
        if not AVAILABLE:
            raise RuntimeError("formation_env.kernels needs numba: pip install formation-env[fast]")
        st = sim.state
        if st is None:
            raise RuntimeError("call reset() before step()")
        cfg = sim.config
        stats = st.stats
        for name in ("time", "leader_pose", "followers", "applied_torque", "commanded_torque"):
            _own(st, name, copy=True)  # the numpy path rebinds these every sub-step
        _own(stats, "peak_torque", copy=True)
        for name in ("torque_sq_sum", "torque_variation", "steady_distance_sq",
                     "steady_bearing_sq"):
            _own(stats, name)  # updated in place by the numpy path too
        _own(st, "ticks", np.int64)
        _own(stats, "substeps", np.int64)
        _own(stats, "steady_substeps", np.int64)
        b, f = st.followers.shape[:2]
        if diverged is None:
            diverged = np.zeros(b, dtype=bool)
        from formation_env import core  # the numpy path's divergence threshold

        limit = float(getattr(core, "DIVERGENCE_LIMIT", np.inf))
        self.parallel = b * f >= PARALLEL_MIN_ROBOTS if parallel is None else bool(parallel)
        self.head = (float(cfg.sim.physics_dt), float(cfg.model.robot.axle_offset),
                     float(cfg.sensing.collision_radius), float(cfg.sensing.comm_range),
                     float(cfg.action.torque_limit), 0.5 * cfg.sim.duration - 1e-9,
                     _c(sim.parents, np.int64), st.time, st.ticks,
                     st.leader_pose, st.followers)
        self.tail = (
            *_episode_arrays(sim), _formation_arrays(cfg.formation),
            (collided, obstacle_hit, connected_all, min_clear, cmd_sq, cmd_var, diverged),
            (stats.torque_sq_sum, stats.torque_variation, stats.peak_torque, stats.substeps,
             stats.steady_substeps, stats.steady_distance_sq, stats.steady_bearing_sq),
            st.applied_torque, st.commanded_torque, limit, bool(sim.uses_controller))

    def __call__(self, command: np.ndarray, n_sub: int) -> None:
        """Run ``n_sub`` physics sub-steps of every environment under the commanded torque
        ``command`` (B, F, 2) [N m] (after saturation, before faults)."""
        h, a, r_m, d_range, tau_max, steady, parents, time, ticks, leader_pose, followers = \
            self.head
        cmd = _c(command)
        args: tuple[Any, ...] = (int(n_sub), h, a, r_m, d_range, tau_max, steady, parents,
                                 time, ticks, leader_pose, followers, cmd, *self.tail)
        run_split(_advance, time.shape[0], args, self.parallel)


_POOL: tuple[int, concurrent.futures.ThreadPoolExecutor] | None = None


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    """The worker threads of this process (a forked child makes its own)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), concurrent.futures.ThreadPoolExecutor(
            max_workers=max(1, THREADS - 1), thread_name_prefix="formation_env"))
    return _POOL[1]


def run_split(fn: Any, batch: int, args: tuple[Any, ...], parallel: bool) -> None:
    """``fn(lo, hi, *args)`` over environments 0 .. batch - 1; when ``parallel``, split in
    :data:`THREADS` chunks, the calling thread taking the first (the compiled functions
    release the GIL). Each environment is computed alone, so the split never changes a
    result. Only compiled functions are split (a first call compiles, serially)."""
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


def warm_up() -> float:
    """Compile (or load from the on-disk cache) the kernel on a tiny batch; returns the
    wall time [s] (0.0 without numba)."""
    if not AVAILABLE:
        return 0.0
    import time as _time

    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    t0 = _time.perf_counter()
    sim = FormationSim(get_preset("obstacles"), batch_size=1)
    sim.reset(0)
    shape = (1, sim.num_followers)
    kernel = StepKernel(sim, np.zeros(shape, bool), np.zeros(shape, bool), np.ones(shape, bool),
                        np.full(shape, np.inf), np.zeros(shape), np.zeros(shape))
    kernel(np.zeros(shape + (2,)), 1)
    return _time.perf_counter() - t0
