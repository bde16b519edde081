"""One compiled call per env step: sensing, a compiled inner controller and the physics.

With an inner loop, :meth:`FormationSim.step` alternates, every controller tick, sensing
(:mod:`formation_env.perception_kernel`), the controller, and a block of physics
sub-steps (:mod:`formation_env.kernels`). Each is one compiled call, but at small and
medium batch the Python between them (wrappers, records, ~15 calls per env step) costs
as much as the arithmetic. A controller may offer ``compiled_env_step()`` (optional; the
PPC's is :func:`baselines.ppc_kernel.ppc_env_step`, with :meth:`compiled_done` to take its
state back): one compiled call per env step, which :meth:`FormationSim.step` then makes
instead of its tick loop, splitting large batches over threads with one dispatch per step.

That function is the tick loop itself, built from the pieces here: per group of
environments (:func:`fused_group`), tick 0 acts on the record made at the end of the
previous step (or at reset), later ticks on a fresh one (:func:`_sense_into`); the
command is the inner torque plus the held residual, saturated when configured
(:func:`_command`); the physics block is :func:`kernels._advance`; the step ends with a
fresh, complete record. The controller's tick receives only the sensing buffers (layouts
in :mod:`formation_env.perception_kernel`) and its own state; records of intermediate
ticks may skip the neighbour fields when the tick never reads them.

The loop is written out in the controller's kernel module rather than made generic:
numba cannot cache a function that receives another compiled function as a value, and
the uncached compile costs ~3 s per process; so every piece is called by name and cached.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from formation_env import kernels
from formation_env.kernels import _KW, _clip, _njit, _robot_arrays
from formation_env.perception_kernel import (
    FLOAT_DISTANCE_OFFSET,
    FLOAT_DISTANCE_OFFSET_RATE,
    FLOAT_HELD_BEARING,
    FLOAT_HELD_DISTANCE,
    FLOAT_HELD_HEADING_DIFF,
    sense_block,
)


@_njit(**_KW)
def _sense_into(lo: int, hi: int, robot: tuple, sense: tuple, held: tuple,
                buffers: tuple, neighbors: bool) -> None:
    """Robot arrays, then :func:`sense_block` into ``buffers``, then the held measurement
    (B, F) updated in place (environments lo .. hi - 1); ``neighbors`` False skips the
    neighbour fields (for the records of intermediate ticks, when the tick ignores them)."""
    time, leader_pose, followers, lead, poses, vel = robot
    params, formation, parents, obstacles, seeds, ticks = sense
    held_d, held_b, held_h = held
    _robot_arrays(lo, hi, time, leader_pose, followers, *lead, poses, vel)
    sense_block(lo, hi, params, formation, parents, time, poses, vel, obstacles, seeds, ticks,
                held_d, held_b, held_h, *buffers, neighbors)
    out_float = buffers[0]
    for b in range(lo, hi):
        for f in range(held_d.shape[1]):
            held_d[b, f] = out_float[FLOAT_HELD_DISTANCE, b, f]
            held_b[b, f] = out_float[FLOAT_HELD_BEARING, b, f]
            held_h[b, f] = out_float[FLOAT_HELD_HEADING_DIFF, b, f]


GROUP_ROBOTS = 64
"""A fused step runs all ticks of this many followers' environments before moving on
(the working set of a group stays in cache; the result does not depend on it)."""


@_njit(inline="always", **_KW)
def fused_group(followers: int) -> int:
    """Environments per group of :data:`GROUP_ROBOTS` followers."""
    return max(1, GROUP_ROBOTS // max(1, followers))


@_njit(**_KW)
def _command(lo: int, hi: int, inner: np.ndarray, residual: tuple, fraction: float,
             saturate: bool, tau_max: float, command: np.ndarray) -> None:
    """command = inner + residual, clipped to [-tau_max, tau_max] when ``saturate``.
    ``residual`` = (start, end, linear): the held ``end`` (B, F, 2) [N m], or with
    ``linear`` ``start + (end - start) * fraction`` (core.residual_at)."""
    start, end, linear = residual
    for b in range(lo, hi):
        for f in range(inner.shape[1]):
            for w in range(2):
                r = end[b, f, w]
                if linear:
                    r = start[b, f, w] + (end[b, f, w] - start[b, f, w]) * fraction
                c = inner[b, f, w] + r
                command[b, f, w] = _clip(c, -tau_max, tau_max) if saturate else c


@_njit(**_KW)
def reference_into(lo: int, hi: int, k: int, dt: float, reference: tuple,
                   out_float: np.ndarray) -> None:
    """The offsets of reference shaping at tick ``k`` (time ``k * dt``) of the env step,
    written into a sensing buffer's ``FLOAT_*_OFFSET*`` rows (environments lo .. hi - 1);
    ``reference`` = (enabled, start, target, rates) as in
    :func:`formation_env.reference.offset_at`, whose arithmetic this repeats."""
    enabled, start, target, rates = reference
    if not enabled:
        return
    for b in range(lo, hi):
        for f in range(start.shape[1]):
            for c in range(2):
                delta = target[b, f, c] - start[b, f, c]
                reach = rates[c] * (k * dt)
                offset = start[b, f, c] + _clip(delta, -reach, reach)
                rate = 0.0
                if abs(delta) > reach:
                    rate = rates[c] if delta > 0.0 else -rates[c]
                out_float[FLOAT_DISTANCE_OFFSET + c, b, f] = offset
                out_float[FLOAT_DISTANCE_OFFSET_RATE + c, b, f] = rate


def run(fn: Callable[..., None], batch: int, followers: int, args: tuple[Any, ...],
        min_robots: int | None = None) -> None:
    """``fn(lo, hi, *args)`` over the batch, split over threads when B * F >= ``min_robots``
    (default :data:`kernels.PARALLEL_MIN_ROBOTS`); see :func:`kernels.run_split`."""
    limit = kernels.PARALLEL_MIN_ROBOTS if min_robots is None else min_robots
    kernels.run_split(fn, batch, args, batch * followers >= limit)
