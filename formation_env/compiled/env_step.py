"""One compiled call per env step: sensing, a compiled inner controller and the physics.

With an inner loop the simulator alternates, every controller tick, sensing, the
controller and a block of physics sub-steps. Each is one compiled call, but at small and
medium batch the Python between them (wrappers, records, ~15 calls per env step) costs as
much as the arithmetic. A controller may offer ``compiled_env_step()`` (see
:class:`formation_env.controller.InnerController`): ``(env_step, state)``, with
``env_step = register_tick(StateClass, tick)`` its compiled tick run by the engine's one
loop (:func:`env_step_loop`) and ``state`` its own state record. The simulator then makes
that one call per env step (per thread, :func:`run`) instead of its tick loop. The tick
must write no row of any other environment: a step over an active mask
(``FormationSim.step(..., active=)``) runs only the runs of active environments and relies
on the rows of the others (robots, held measurement, sensing buffers, the controller's
state) staying as they were.

The loop, per group of :func:`group_size` environments (all ticks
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

Records of intermediate ticks skip the neighbour fields unless the tick reads them
(``register_tick(..., neighbors=True)``). The tick index is the loop variable ``k`` (also
at ``k == 0``), not a constant: numba compiles a called function once per *literal*
argument it sees (``0`` and a variable ``k`` would compile ``reference_into`` twice,
seconds of a cold start). ``baselines/ppc_kernel.py`` registers the PPC's tick;
``tests/env/test_compiled_controller.py`` a second controller's, by the same call.
"""

from __future__ import annotations

import inspect
import types
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from formation_env.compiled.jit import (
    AVAILABLE,
    FUSED_PARALLEL_MIN_ROBOTS,
    JIT_OPTIONS,
    as_tuple,
    clip,
    njit,
)
from formation_env.compiled.jit import run_runs as _run_runs
from formation_env.compiled.leader import LeaderArrays
from formation_env.compiled.physics import PhysicsArgs, advance, physics_record, robot_arrays
from formation_env.compiled.sensing import (
    FLOAT_DISTANCE_OFFSET,
    FLOAT_DISTANCE_OFFSET_RATE,
    FLOAT_HELD_BEARING,
    FLOAT_HELD_DISTANCE,
    FLOAT_HELD_HEADING_DIFF,
    sense_block,
)
from formation_env.compiled.sensing_records import HeldArrays, SenseArgs, SensingBuffers


class RobotBuffers(NamedTuple):
    """The robots' state the sensing reads (time (B,), leader pose (B, 3), followers
    (B, F, 5), the leader's trajectory) and scratch poses (B, N, 3), velocities (B, N, 2)."""

    time: np.ndarray
    leader_pose: np.ndarray
    followers: np.ndarray
    leader: LeaderArrays
    poses: np.ndarray
    velocities: np.ndarray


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
    sense_block(lo, hi, s, rb.time, rb.poses, rb.velocities, held, buffers, bool(neighbors))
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


def controller_tick(
    lo: int, hi: int, dt: float, buffers: SensingBuffers, state: Any, torque: np.ndarray
) -> None:
    """Placeholder of the loop's tick: each compiled copy of :func:`env_step_loop` binds
    this name (and :data:`StateRecord`, :data:`TICK_READS_NEIGHBORS`) to its
    registration's (:func:`register_tick`)."""
    raise TypeError("the engine's loop runs only as compiled by register_tick")


StateRecord: Any = None
"""Placeholder: the state record class of a compiled copy of :func:`env_step_loop`."""
TICK_READS_NEIGHBORS = False
"""Placeholder: whether a compiled copy's tick reads the neighbour fields."""


def env_step_loop(
    r_lo: int, r_hi: int, runs: np.ndarray, args_tuple: Any, state_tuple: Any
) -> None:
    """The env-step loop of the module docstring, the only one: each ``(lo, hi)`` of the
    rows ``r_lo .. r_hi - 1`` of ``runs`` ((K, 2) int64) stepped by groups of
    :func:`group_size` environments that stay in cache across the ticks. ``args_tuple``:
    :class:`EnvStepArgs`, ``state_tuple``: the controller's state record, both as plain
    tuples (:func:`run`), rebuilt by name. Never called as Python: :func:`register_tick`
    compiles one copy per controller, with its tick bound to :func:`controller_tick`."""
    args = env_step_record(args_tuple)
    state = StateRecord(*state_tuple)
    group = group_size(args.inner.shape[1])
    neighbors = TICK_READS_NEIGHBORS
    for i in range(r_lo, r_hi):
        for g_lo in range(runs[i, 0], runs[i, 1], group):
            g_hi = min(runs[i, 1], g_lo + group)
            for k in range(args.n_ticks):
                if k == 0:
                    reference_into(g_lo, g_hi, k, args.n_ticks, args.dt, args.reference, args.prev)
                    controller_tick(g_lo, g_hi, args.dt, args.prev, state, args.inner)
                else:
                    sense_into(g_lo, g_hi, args.robot, args.sense, args.held, args.cur, neighbors)
                    reference_into(g_lo, g_hi, k, args.n_ticks, args.dt, args.reference, args.cur)
                    controller_tick(g_lo, g_hi, args.dt, args.cur, state, args.inner)
                command_into(
                    g_lo,
                    g_hi,
                    args.residual,
                    args.inner,
                    args.command,
                    args.saturate,
                    args.tau_max,
                    (k + 1) / args.n_ticks,
                )
                advance(g_lo, g_hi, args.block, args.physics, args.command)
            sense_into(g_lo, g_hi, args.robot, args.sense, args.held, args.cur, True)
            reference_into(
                g_lo, g_hi, args.n_ticks, args.n_ticks, args.dt, args.reference, args.cur
            )  # the offsets now


def register_tick(
    state_class: type, tick: Callable[..., None], neighbors: bool = False
) -> Callable[..., None]:
    """The fused env step of a compiled controller: :func:`env_step_loop` compiled with
    ``tick(lo, hi, dt, buffers, state, torque)`` (a compiled function) as its tick. The
    tick reads the sensing ``buffers`` and its ``state`` (a record of class
    ``state_class``, a NamedTuple at a module's top level) and writes wheel torques
    (B, F, 2) [N m] into ``torque``, for environments lo .. hi - 1, and no other row.
    ``neighbors``: the tick reads the neighbour fields (else intermediate ticks skip
    sensing them). A controller's ``compiled_env_step()`` returns the result with its
    state record; :func:`run` calls it.

    Each registration compiles its own copy of the loop, named after ``state_class``, with
    its tick bound by name: numba caches it on disk (a compiled function received as an
    argument, or closed over, recompiles in every process) in its own index, so no
    process needs another controller's module to load it. The copy is attributed to the
    tick's source file, so an edit there invalidates the cache (numba stamps a cache by
    its function's file); an edit of the loop changes its bytecode, which does too."""
    fields = getattr(state_class, "_fields", None)
    if not isinstance(state_class, type) or not isinstance(fields, tuple):
        raise TypeError(f"state_class must be a NamedTuple class; got {state_class!r}")
    if "<locals>" in state_class.__qualname__:
        raise TypeError(
            f"state_class {state_class.__qualname__} must be defined at a module's top level"
        )
    source = getattr(tick, "py_func", tick)  # without numba, ticks are Python functions
    if not callable(tick) or not inspect.isfunction(source) or (AVAILABLE and source is tick):
        raise TypeError(f"tick must be a compiled function; got {tick!r}")
    name = f"env_step_{state_class.__module__}_{state_class.__qualname__}".replace(".", "_")
    code = env_step_loop.__code__.replace(co_name=name, co_filename=inspect.getfile(source))
    scope = dict(env_step_loop.__globals__)
    scope.update(controller_tick=tick, StateRecord=state_class)
    scope.update(TICK_READS_NEIGHBORS=bool(neighbors))
    loop = types.FunctionType(code, scope, name)
    loop.__qualname__ = name
    loop.__doc__ = f"{env_step_loop.__doc__}\n\n    Compiled with {tick!r}."
    compiled: Callable[..., None] = njit(**JIT_OPTIONS)(loop)
    return compiled


def run(
    env_step: Callable[..., None],
    args: EnvStepArgs,
    state: Any,
    ranges: list[tuple[int, int]] | None = None,
) -> None:
    """``env_step`` (:func:`register_tick`) over the batch, or only over the runs
    ``(lo, hi)`` in ``ranges`` (``jit.active_ranges``; every row outside them stays
    untouched), in one call per thread, split over threads from B * F >=
    :data:`formation_env.compiled.jit.FUSED_PARALLEL_MIN_ROBOTS` followers stepped (results
    never depend on the split). Both records go as plain tuples (``jit.as_tuple``: numba
    dispatches on exact tuples much faster)."""
    b, f = args.inner.shape[:2]
    records = (as_tuple(args), as_tuple(state))
    if ranges is None and b * f < FUSED_PARALLEL_MIN_ROBOTS:  # the common small step:
        whole = _WHOLE.get(b)  # one call, without run_runs' bookkeeping (~7 us)
        if whole is None:
            whole = _WHOLE[b] = np.array([[0, b]], dtype=np.int64)
        env_step(0, 1, whole, *records)
        return
    ranges = [(0, b)] if ranges is None else ranges
    n = sum(hi - lo for lo, hi in ranges)
    _run_runs(env_step, ranges, records, n * f >= FUSED_PARALLEL_MIN_ROBOTS)


_WHOLE: dict[int, np.ndarray] = {}
"""Batch size -> the runs array of the whole batch, ``[[0, B]]`` (read, never written)."""


__all__ = [
    "EnvStepArgs",
    "GROUP_ROBOTS",
    "env_step_record",
    "HeldArrays",
    "ReferenceArgs",
    "ResidualArgs",
    "RobotBuffers",
    "SenseArgs",
    "StateRecord",
    "TICK_READS_NEIGHBORS",
    "command_into",
    "controller_tick",
    "env_step_loop",
    "group_size",
    "reference_into",
    "register_tick",
    "run",
    "sense_into",
]
