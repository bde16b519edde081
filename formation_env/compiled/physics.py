"""The physics sub-steps between two controller ticks in one compiled call.

Between two inner-loop ticks the commanded torque is held, so the physics of those
sub-steps needs nothing from Python: faults (3)-(4) at each sub-step start, RK4 of every
follower (1)-(2) and of the kinematic leader, the divergence guard, the events after each
sub-step (robot-robot collisions, obstacle clearance, connectivity) and the per-step and
per-episode accumulators. :func:`advance` runs that block per environment, looping over
robots in compiled code instead of issuing ~150 small numpy operations per sub-step.

Its arguments travel in one named record, :class:`PhysicsArgs` (scalars of the scenario,
the robots' state, the episode's data, the env step's accumulators and the episode
statistics), every array written in place. Semantics are those of the numpy sub-step loop
of the simulator core (formation_env/substeps.py): the same formulas in the same order of
operations, so the two paths agree bit for bit or, where numpy's SIMD ``exp``/``sin`` and
libm differ in the last bit, to rounding (``tests/env/test_kernels.py`` holds them to 1e-9
and checks every flag). A change to one must be mirrored in the other.

Pairwise robot-robot checks are a compiled loop over the N(N-1)/2 pairs of each
environment; a pair's square root is taken only when its squared distance is within
rounding of R_m^2, so ``distance < R_m`` is decided exactly as in numpy.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from formation_env.compiled.dynamics import plant_matrix, rk4_follower, rk4_leader
from formation_env.compiled.events import clearance, collisions
from formation_env.compiled.faults import (
    DisturbanceArrays,
    FaultArrays,
    disturbance_arrays,
    fault_arrays,
    wheel_fault,
)
from formation_env.compiled.formation import FormationArrays, formation_arrays
from formation_env.compiled.jit import (
    JIT_OPTIONS,
    PARALLEL_MIN_ROBOTS,
    PI,
    as_tuple,
    contiguous,
    njit,
    run_runs,
    run_split,
    wrap,
)
from formation_env.compiled.leader import LeaderArrays, leader_arrays, leader_velocity

if TYPE_CHECKING:
    from formation_env.config import EnvConfig

_PI = PI


class EpisodeArrays(NamedTuple):
    """What the physics reads of an episode: the leader's trajectory, the faults, the
    disturbance, the plant coefficients (B, F, 10) and the obstacles (B, K, 3)."""

    leader: LeaderArrays
    faults: FaultArrays
    disturbance: DisturbanceArrays
    plant: np.ndarray
    obstacles: np.ndarray


class RobotState(NamedTuple):
    """The state the physics advances in place: time (B,) [s], physics ticks (B,) int64,
    leader pose (B, 3), followers (B, F, 5) [x, y, theta, v, omega], and the last applied
    and commanded torques (B, F, 2) [N m]."""

    time: np.ndarray
    ticks: np.ndarray
    leader_pose: np.ndarray
    followers: np.ndarray
    applied_torque: np.ndarray
    commanded_torque: np.ndarray


class StepAccumulators(NamedTuple):
    """One env step's events (B, F): any robot collision, any obstacle hit, connected at
    every sub-step, min clearance [m]; sums over sub-steps of the wheel mean of
    (tau / tau_max)^2 and of |delta tau| / tau_max; ``diverged`` (B,)."""

    collided: np.ndarray
    obstacle_hit: np.ndarray
    connected_all: np.ndarray
    min_clear: np.ndarray
    cmd_sq: np.ndarray
    cmd_var: np.ndarray
    diverged: np.ndarray


class StatsArrays(NamedTuple):
    """The episode statistics the physics accumulates (core.EpisodeStats' arrays)."""

    torque_sq_sum: np.ndarray
    torque_variation: np.ndarray
    peak_torque: np.ndarray
    substeps: np.ndarray
    steady_substeps: np.ndarray
    steady_distance_sq: np.ndarray
    steady_bearing_sq: np.ndarray


class PhysicsArgs(NamedTuple):
    """Everything :func:`advance` reads and writes. Scalars: physics step ``h`` [s], axle
    offset a [m], R_m and D [m], tau_max [N m], the start of the steady-state window [s],
    the divergence limit (|state| at or above it, or NaN, counts as a blow-up) and
    ``zero_persists`` (with an inner loop a diverged environment's command stays zero
    until the block ends); ``parents`` (F,) int64."""

    h: float
    axle_offset: float
    collision_radius: float
    comm_range: float
    tau_max: float
    steady_threshold: float
    divergence_limit: float
    zero_persists: bool
    parents: np.ndarray
    robots: RobotState
    episode: EpisodeArrays
    formation: FormationArrays
    step: StepAccumulators
    stats: StatsArrays


# --------------------------------------------------------------------------- the block
@njit(**JIT_OPTIONS)
def advance(b_lo: int, b_hi: int, n_sub: int, args: PhysicsArgs, command: np.ndarray) -> None:
    """Advance environments b_lo .. b_hi - 1 by ``n_sub`` physics sub-steps under the held
    ``command`` (B, F, 2) [N m] (after saturation, before faults); one iteration per
    sub-step mirrors the numpy sub-step loop.

    Divergence: when any follower state of an environment leaves |x| < the limit (or is
    NaN) after a sub-step, that environment keeps its previous follower states, applies
    zero torque, its command counts as zero for that sub-step (and, when
    ``zero_persists``, until the block ends) and ``diverged[b]`` is set."""
    h, a = args.h, args.axle_offset
    collision_radius, comm_range = args.collision_radius, args.comm_range
    tau_max, steady_threshold = args.tau_max, args.steady_threshold
    limit, zero_persists, parents = args.divergence_limit, args.zero_persists, args.parents
    time, ticks, leader_pose, followers, applied_torque, commanded_torque = args.robots
    lead, faults = args.episode.leader, args.episode.faults
    d_amp, d_freq, d_phase = args.episode.disturbance
    plant, obstacles = args.episode.plant, args.episode.obstacles
    dist0, bear0, dist1, bear1, has_switch, switch_time, switch_duration = args.formation
    collided, obstacle_hit, connected_all, min_clear, cmd_sq, cmd_var, diverged = args.step
    (
        torque_sq_sum,
        torque_variation,
        peak_torque,
        substeps,
        steady_substeps,
        steady_distance_sq,
        steady_bearing_sq,
    ) = args.stats
    nf = followers.shape[1]
    n_comp = d_amp.shape[3]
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
                    eff, zeta = wheel_fault(b, f, wheel, t, faults)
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
                rk4_follower(
                    new[f],
                    plant[b, f],
                    applied[f, 0],
                    applied[f, 1],
                    dist,
                    h,
                    a,
                    cos_h[f + 1],
                    sin_h[f + 1],
                )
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
                vw[s, 0], vw[s, 1] = leader_velocity(b, ts, lead)
            rk4_leader(leader_pose[b], vw, h, a, cos_h[0], sin_h[0])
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
            collisions(pos, collision_radius, hit)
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
                cl = clearance(pos[f + 1, 0], pos[f + 1, 1], obstacles, b, collision_radius)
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
                cmd_var[b, f] += (
                    (abs(c0 - commanded_torque[b, f, 0]) + abs(c1 - commanded_torque[b, f, 1]))
                    / 2.0
                ) / tau_max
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
                    e_p = wrap(wrap(pos[p, 2] - math.atan2(ey, ex)) - p_des)
                    steady_distance_sq[b, f] += e_d * e_d
                    steady_bearing_sq[b, f] += e_p * e_p
            substeps[b] += 1
            if in_window:
                steady_substeps[b] += 1


@njit(inline="always", **JIT_OPTIONS)
def physics_record(t: Any) -> PhysicsArgs:
    """:class:`PhysicsArgs` rebuilt from its plain-tuple form (``jit.as_tuple``), field by
    field in declaration order (``tests/env/test_kernels.py`` checks the round trip)."""
    ep = t[10]
    return PhysicsArgs(
        t[0],
        t[1],
        t[2],
        t[3],
        t[4],
        t[5],
        t[6],
        t[7],
        t[8],
        RobotState(*t[9]),
        EpisodeArrays(
            LeaderArrays(*ep[0]), FaultArrays(*ep[1]), DisturbanceArrays(*ep[2]), ep[3], ep[4]
        ),
        FormationArrays(*t[11]),
        StepAccumulators(*t[12]),
        StatsArrays(*t[13]),
    )


@njit(**JIT_OPTIONS)
def advance_tuple(b_lo: int, b_hi: int, n_sub: int, t: Any, command: np.ndarray) -> None:
    """:func:`advance` on the plain-tuple form of its record (the entry from Python)."""
    advance(b_lo, b_hi, n_sub, physics_record(t), command)


@njit(**JIT_OPTIONS)
def advance_runs(
    r_lo: int, r_hi: int, runs: np.ndarray, n_sub: int, t: Any, command: np.ndarray
) -> None:
    """:func:`advance` of the environments of the runs ``runs[r_lo:r_hi]`` ((K, 2) int64
    rows ``(lo, hi)``, ``jit.active_ranges``) on the plain-tuple form of its record: the
    environments of an active mask in one call."""
    args = physics_record(t)
    for i in range(r_lo, r_hi):
        advance(runs[i, 0], runs[i, 1], n_sub, args, command)


@njit(**JIT_OPTIONS)
def robot_arrays(
    lo: int,
    hi: int,
    time: np.ndarray,
    leader_pose: np.ndarray,
    followers: np.ndarray,
    lead: LeaderArrays,
    poses: np.ndarray,
    vel: np.ndarray,
) -> None:
    """Poses (B, N, 3) and velocities (B, N, 2) of all robots (0 = root leader) of
    environments lo .. hi - 1, from the leader pose (B, 3), its trajectory and the
    followers (B, F, 5)."""
    for b in range(lo, hi):
        v, w = leader_velocity(b, time[b], lead)
        for c in range(3):
            poses[b, 0, c] = leader_pose[b, c]
        vel[b, 0, 0], vel[b, 0, 1] = v, w
        for f in range(followers.shape[1]):
            for c in range(3):
                poses[b, f + 1, c] = followers[b, f, c]
            vel[b, f + 1, 0], vel[b, f + 1, 1] = followers[b, f, 3], followers[b, f, 4]


# --------------------------------------------------------------------------- Python side
def episode_arrays(episode: Any) -> EpisodeArrays:
    """:class:`EpisodeArrays` of a scenario.EpisodeBatch (copies; build once per reset)."""
    return EpisodeArrays(
        leader_arrays(episode.leader),
        fault_arrays(episode.faults),
        disturbance_arrays(episode.disturbance),
        plant_matrix(episode.plant),
        contiguous(episode.obstacles),
    )


def physics_args(
    config: EnvConfig,
    parents: np.ndarray,
    robots: RobotState,
    episode: EpisodeArrays,
    step: StepAccumulators,
    stats: StatsArrays,
    divergence_limit: float,
    zero_persists: bool,
) -> PhysicsArgs:
    """The :class:`PhysicsArgs` of one env step of a scenario."""
    return PhysicsArgs(
        float(config.sim.physics_dt),
        float(config.model.robot.axle_offset),
        float(config.sensing.collision_radius),
        float(config.sensing.comm_range),
        float(config.action.torque_limit),
        0.5 * config.sim.duration - 1e-9,
        float(divergence_limit),
        bool(zero_persists),
        contiguous(parents, np.int64),
        robots,
        episode,
        formation_arrays(config.formation),
        step,
        stats,
    )


def run_physics(
    args: PhysicsArgs,
    command: np.ndarray,
    n_sub: int,
    parallel: bool | None = None,
    ranges: list[tuple[int, int]] | None = None,
) -> None:
    """:func:`advance` of every environment by ``n_sub`` sub-steps under ``command``
    (B, F, 2) [N m], or only of the runs ``(lo, hi)`` in ``ranges`` (``jit.active_ranges``:
    the others are not touched); split over threads (None: when the environments advanced
    hold B * F >= PARALLEL_MIN_ROBOTS followers)."""
    b, f = args.robots.followers.shape[:2]
    if parallel is None:
        n = b if ranges is None else sum(hi - lo for lo, hi in ranges)
        parallel = n * f >= PARALLEL_MIN_ROBOTS
    tail = (int(n_sub), as_tuple(args), contiguous(command))
    if ranges is None:
        run_split(advance_tuple, b, tail, parallel)
    else:  # one compiled call over the runs (per thread), not one per run
        run_runs(advance_runs, ranges, tail, parallel)


__all__ = [
    "EpisodeArrays",
    "PhysicsArgs",
    "advance_runs",
    "advance_tuple",
    "physics_record",
    "RobotState",
    "StatsArrays",
    "StepAccumulators",
    "advance",
    "episode_arrays",
    "physics_args",
    "robot_arrays",
    "run_physics",
]
