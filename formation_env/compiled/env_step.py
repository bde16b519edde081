"""One compiled call per env step: sensing, a compiled inner controller and the physics.

With an inner loop the simulator alternates, every controller tick, sensing, the
controller and a block of physics sub-steps. Each is one compiled call, but at small and
medium batch the Python between them (wrappers, records, ~15 calls per env step) costs as
much as the arithmetic. A controller may offer ``compiled_env_step()`` (see
:class:`formation_env.controller.InnerController`): a compiled function
``env_step(lo, hi, args, state)`` that runs the whole env step of environments lo .. hi - 1
from the pieces here, given one record :class:`EnvStepArgs` (as a plain tuple: it starts
with ``args = env_step_record(args)``) and its own state record (likewise). The
simulator then makes that one call per env step instead of its tick loop, splitting large
batches over threads with one dispatch per step (:func:`run`). It must write no row of
any other environment: a step over an active mask (``FormationSim.step(..., active=)``)
calls it once per run of active environments and relies on the rows of the others
(robots, held measurement, sensing buffers, its own state) staying as they were.

The loop such a function writes, per group of :func:`group_size` environments (all ticks
of a group before the next, so its working set stays in cache)::

    for k in range(args.n_ticks):
        buffers = args.prev if k == 0 else args.cur   # tick 0: the record of the last step
        if k > 0:                                     # neighbors: the tick reads them
            sense_into(lo, hi, args.robot, args.sense, args.held, args.cur, neighbors)
        reference_into(lo, hi, k, args.n_ticks, args.dt, args.reference, buffers)
        <the controller's tick on buffers and its state, into args.inner>
        command_into(lo, hi, args.residual, args.inner, args.command, args.saturate,
                     args.tau_max, (k + 1) / args.n_ticks)  # inner torque + residual
        advance(lo, hi, args.block, args.physics, args.command)
    sense_into(lo, hi, args.robot, args.sense, args.held, args.cur, True)  # final record
    reference_into(lo, hi, args.n_ticks, args.n_ticks, args.dt, args.reference, args.cur)

Records of intermediate ticks may skip the neighbour fields when the tick never reads
them. Pass the tick index as the loop variable ``k`` (also at ``k == 0``), not a constant:
numba compiles a called function once per *literal* argument it sees (``0`` and a
variable ``k`` would compile ``reference_into`` twice, seconds of a cold start). The loop
is written in the controller's own module, naming its tick directly: numba caches a
function on disk only when it calls other compiled functions by name (one that
receives a compiled function as a value recompiles in every process, ~3 s).
``baselines/ppc_kernel.py: ppc_env_step`` is one; ``tests/test_compiled_controller.py``
builds another from these pieces alone.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from formation_env.compiled.jit import (
    FUSED_PARALLEL_MIN_ROBOTS,
    JIT_OPTIONS,
    as_tuple,
    clip,
    njit,
)
from formation_env.compiled.jit import run_runs as _run_runs
from formation_env.compiled.jit import run_split as _run_split
from formation_env.compiled.leader import LeaderArrays
from formation_env.compiled.physics import PhysicsArgs, physics_record, robot_arrays
from formation_env.compiled.sensing import (
    FLOAT_DISTANCE_OFFSET,
    FLOAT_DISTANCE_OFFSET_RATE,
    FLOAT_HELD_BEARING,
    FLOAT_HELD_DISTANCE,
    FLOAT_HELD_HEADING_DIFF,
    SensingBuffers,
    sense_block,
)


class RobotBuffers(NamedTuple):
    """The robots' state the sensing reads (time (B,), leader pose (B, 3), followers
    (B, F, 5), the leader's trajectory) and scratch poses (B, N, 3), velocities (B, N, 2)."""

    time: np.ndarray
    leader_pose: np.ndarray
    followers: np.ndarray
    leader: LeaderArrays
    poses: np.ndarray
    velocities: np.ndarray


class SenseArgs(NamedTuple):
    """The sensing's inputs (compiled.sensing.sense_block): params, formation, parents
    (F,) int64, obstacles (B, K, 3), episode seeds and physics ticks (B,) int64."""

    params: np.ndarray
    formation: np.ndarray
    parents: np.ndarray
    obstacles: np.ndarray
    seeds: np.ndarray
    ticks: np.ndarray


class HeldArrays(NamedTuple):
    """The held measurement (B, F), updated in place: the last in-range relative pose."""

    distance: np.ndarray
    bearing: np.ndarray
    heading_diff: np.ndarray


class ResidualArgs(NamedTuple):
    """The residual torque of the env step (B, F, 2) [N m]: ``end`` held, or with
    ``linear`` ramped from ``start`` (the last step's) over the ticks."""

    start: np.ndarray
    end: np.ndarray
    linear: bool


class ReferenceArgs(NamedTuple):
    """Reference shaping (reference action mode): offsets (B, F, 2) at the step's start,
    commanded offsets (B, F, 2), rate limits (2,) [m/s, rad/s], the lag's per-tick gain
    and ``current`` (B, F, 2), the offsets as they move (formation_env.reference.offset_path;
    at the end of the step they are the reached ones); nothing is done when not
    ``enabled``."""

    enabled: bool
    start: np.ndarray
    target: np.ndarray
    rates: np.ndarray
    gain: float
    current: np.ndarray


class EnvStepArgs(NamedTuple):
    """Everything a compiled env step reads and writes, besides the controller's state.

    ``n_ticks`` controller ticks of ``block`` physics sub-steps each, controller period
    ``dt`` [s]; ``saturate`` and ``tau_max`` [N m] of the command; ``inner`` (B, F, 2) the
    controller's torque (output, the last tick's at the end), ``command`` (B, F, 2)
    scratch; ``prev`` the sensing buffers of the last record (tick 0 acts on it), ``cur``
    those of every later tick and of the final record."""

    n_ticks: int
    block: int
    dt: float
    saturate: bool
    tau_max: float
    residual: ResidualArgs
    reference: ReferenceArgs
    inner: np.ndarray
    command: np.ndarray
    robot: RobotBuffers
    sense: SenseArgs
    held: HeldArrays
    prev: SensingBuffers
    cur: SensingBuffers
    physics: PhysicsArgs


@njit(**JIT_OPTIONS)
def sense_into(
    lo: int,
    hi: int,
    rb: RobotBuffers,
    s: SenseArgs,
    held: HeldArrays,
    buffers: SensingBuffers,
    neighbors: bool,
) -> None:
    """Robot arrays, then the sensing into ``buffers``, then the held measurement updated
    in place (environments lo .. hi - 1); ``neighbors`` False skips the neighbour fields.
    (Pieces take the sub-records they read, not the whole EnvStepArgs: numba compiles
    each piece for its argument types, and small records compile several times faster.
    ``bool(neighbors)``: numba compiles a callee once per *literal* argument, and the
    callers pass the constants True and False; bool() makes it a plain boolean, so the
    sensing compiles once, not twice.)"""
    robot_arrays(lo, hi, rb.time, rb.leader_pose, rb.followers, rb.leader, rb.poses, rb.velocities)
    sense_block(
        lo,
        hi,
        s.params,
        s.formation,
        s.parents,
        rb.time,
        rb.poses,
        rb.velocities,
        s.obstacles,
        s.seeds,
        s.ticks,
        held.distance,
        held.bearing,
        held.heading_diff,
        buffers.floats,
        buffers.flags,
        buffers.obstacles,
        buffers.obstacle_masks,
        buffers.neighbors,
        buffers.neighbor_mask,
        bool(neighbors),
    )
    out_float = buffers.floats
    for b in range(lo, hi):
        for f in range(held.distance.shape[1]):
            held.distance[b, f] = out_float[FLOAT_HELD_DISTANCE, b, f]
            held.bearing[b, f] = out_float[FLOAT_HELD_BEARING, b, f]
            held.heading_diff[b, f] = out_float[FLOAT_HELD_HEADING_DIFF, b, f]


GROUP_ROBOTS = 64
"""A fused step runs all ticks of this many followers' environments before moving on
(the working set of a group stays in cache; the result does not depend on it)."""


@njit(inline="always", **JIT_OPTIONS)
def group_size(followers: int) -> int:
    """Environments per group of :data:`GROUP_ROBOTS` followers."""
    return max(1, GROUP_ROBOTS // max(1, followers))


@njit(**JIT_OPTIONS)
def command_into(
    lo: int,
    hi: int,
    residual: ResidualArgs,
    inner: np.ndarray,
    command: np.ndarray,
    saturate: bool,
    tau_max: float,
    fraction: float,
) -> None:
    """``command`` = ``inner`` torque + residual (the ``end`` residual, or with ``linear``
    ``start + (end - start) * fraction``), clipped to [-tau_max, tau_max] when
    ``saturate`` (the simulator's numpy path computes the same)."""
    start, end, linear = residual
    for b in range(lo, hi):
        for f in range(inner.shape[1]):
            for w in range(2):
                r = end[b, f, w]
                if linear:
                    r = start[b, f, w] + (end[b, f, w] - start[b, f, w]) * fraction
                c = inner[b, f, w] + r
                command[b, f, w] = clip(c, -tau_max, tau_max) if saturate else c


@njit(**JIT_OPTIONS)
def reference_into(
    lo: int,
    hi: int,
    k: int,
    n_ticks: int,
    dt: float,
    reference: ReferenceArgs,
    buffers: SensingBuffers,
) -> None:
    """The reference-shaping offsets and rates of tick ``k`` of the env step into
    ``buffers``' ``FLOAT_*_OFFSET*`` rows (environments lo .. hi - 1), moving
    ``reference.current`` on by one tick, with the arithmetic of
    :func:`formation_env.reference.offset_path` (call it for k = 0 .. n_ticks in order;
    k = n_ticks writes the reached offsets with rate 0); nothing outside reference mode."""
    enabled, start, target, rates, gain, current = reference
    if not enabled:
        return
    out_float = buffers.floats
    for b in range(lo, hi):
        for f in range(start.shape[1]):
            for c in range(2):
                if k == 0:
                    current[b, f, c] = start[b, f, c]
                cur = current[b, f, c]
                rate = 0.0
                if k < n_ticks:
                    reach = rates[c] * dt
                    step = clip((target[b, f, c] - cur) * gain, -reach, reach)
                    rate = step / dt
                    current[b, f, c] = cur + step
                out_float[FLOAT_DISTANCE_OFFSET + c, b, f] = cur
                out_float[FLOAT_DISTANCE_OFFSET_RATE + c, b, f] = rate


@njit(inline="always", **JIT_OPTIONS)
def env_step_record(t: Any) -> EnvStepArgs:
    """:class:`EnvStepArgs` rebuilt from its plain-tuple form (``jit.as_tuple``, how
    :func:`run` hands it over), field by field in declaration order; a controller's env
    step starts with ``args = env_step_record(args)``."""
    rb = t[9]
    return EnvStepArgs(
        t[0],
        t[1],
        t[2],
        t[3],
        t[4],
        ResidualArgs(*t[5]),
        ReferenceArgs(*t[6]),
        t[7],
        t[8],
        RobotBuffers(rb[0], rb[1], rb[2], LeaderArrays(*rb[3]), rb[4], rb[5]),
        SenseArgs(*t[10]),
        HeldArrays(*t[11]),
        SensingBuffers(*t[12]),
        SensingBuffers(*t[13]),
        physics_record(t[14]),
    )


RUNS_DRIVERS: dict[Any, Callable[..., None]] = {}
"""env step -> its compiled driver over runs of environments (:func:`register_runs`)."""


def register_runs(env_step: Callable[..., None], driver: Callable[..., None]) -> None:
    """Declare ``driver(r_lo, r_hi, runs, args, state)``: ``env_step`` over each run
    ``(lo, hi)`` of the rows ``r_lo .. r_hi - 1`` of ``runs`` ((K, 2) int64), a compiled
    loop calling it by name (so it is cached on disk). A step over an active mask then
    makes one call (per thread) instead of one per run of active environments, each of
    which costs a dispatch (~13 us for the PPC's record). Optional: without a driver
    :func:`run` calls ``env_step`` run by run."""
    RUNS_DRIVERS[env_step] = driver


def run(
    env_step: Callable[..., None],
    args: EnvStepArgs,
    state: Any,
    ranges: list[tuple[int, int]] | None = None,
) -> None:
    """``env_step(lo, hi, args, state)`` over the batch, or only over the runs ``(lo, hi)``
    in ``ranges`` (``jit.active_ranges``; an env step must leave every row outside its
    ``lo .. hi - 1`` untouched), split over threads from B * F >=
    :data:`formation_env.compiled.jit.FUSED_PARALLEL_MIN_ROBOTS` followers stepped (results
    never depend on the split). Both records arrive as plain tuples (``jit.as_tuple``:
    numba dispatches on exact tuples much faster): the env step rebuilds them by name,
    ``env_step_record(args)`` and its own state record."""
    b, f = args.inner.shape[:2]
    n = b if ranges is None else sum(hi - lo for lo, hi in ranges)
    records = (as_tuple(args), as_tuple(state))
    parallel = n * f >= FUSED_PARALLEL_MIN_ROBOTS
    driver = RUNS_DRIVERS.get(env_step) if ranges is not None else None
    if ranges is not None and driver is not None:
        _run_runs(driver, ranges, records, parallel)
    else:
        _run_split(env_step, b, records, parallel, ranges)


__all__ = [
    "EnvStepArgs",
    "GROUP_ROBOTS",
    "env_step_record",
    "HeldArrays",
    "ReferenceArgs",
    "RUNS_DRIVERS",
    "ResidualArgs",
    "RobotBuffers",
    "SenseArgs",
    "command_into",
    "group_size",
    "reference_into",
    "register_runs",
    "run",
    "sense_into",
]
