"""One compiled call per env step: sensing, a compiled inner controller and the physics.

With an inner loop, :meth:`FormationSim.step` alternates, every controller tick, sensing
(:mod:`formation_env.perception_kernel`), the controller, and a block of physics
sub-steps (:mod:`formation_env.kernels`). Each is one compiled call, but at small and
medium batch the Python between them (wrappers, records, ~15 calls per env step) costs
as much as the arithmetic. A controller that offers a compiled tick (the optional
method ``compiled_tick()`` of :class:`~formation_env.controller.InnerController`, e.g.
the PPC) lets the whole env step run here in one call, per chunk of environments, so
large batches can also be split over threads with one dispatch per env step.

The sequence is exactly the Python loop's: tick 0 acts on the record made at the end of
the previous step (or at reset), later ticks on a fresh one; the command is the inner
torque plus the held residual, saturated when configured; the physics block is
:func:`kernels._advance`; the step ends with a fresh record. The controller tick only
receives the sensing buffers (what the robots measure) and its own state.

A controller with a compiled tick ``tick(lo, hi, dt, out_float, out_flag, out_obstacle,
out_obstacle_mask, out_neighbor, out_neighbor_mask, state, torque)`` (buffer layouts in
:mod:`formation_env.perception_kernel`; ``state`` a tuple of the controller's arrays;
``torque`` (B, F, 2) output) provides its env step as this loop, compiled with the tick
called by name::

    for k in range(n_ticks):
        if k == 0:
            tick(lo, hi, dt, *prev, ctrl, inner)
        else:
            _sense_into(lo, hi, robot, sense, held, cur, needs_neighbors)
            tick(lo, hi, dt, *cur, ctrl, inner)
        _command(lo, hi, inner, residual, saturate, tau_max, command)
        _advance(lo, hi, block, *adv_head, command, *adv_tail)
    _sense_into(lo, hi, robot, sense, held, cur, True)  # the step's record: every field

(``baselines/ppc_kernel.py: ppc_env_step``; ``needs_neighbors`` False when the tick never
reads the neighbour fields, which then are only computed for the record that ends the
step, the one the caller sees). Written out rather than generic: numba
cannot cache a function that receives another compiled function as a value, and the
uncached compile costs ~3 s per process; so every piece is called by name and cached.
``ENV_STEP_ARGS`` names the arguments after ``lo, hi``.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from formation_env import kernels
from formation_env.kernels import _KW, _njit, _robot_arrays
from formation_env.perception_kernel import (
    FLOAT_HELD_BEARING,
    FLOAT_HELD_DISTANCE,
    FLOAT_HELD_HEADING_DIFF,
    sense_block,
)

ENV_STEP_ARGS = ("n_ticks", "block", "dt", "saturate", "tau_max", "residual", "inner",
                 "command", "robot", "sense", "held", "prev", "cur", "ctrl", "adv_head",
                 "adv_tail")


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
def _command(lo: int, hi: int, inner: np.ndarray, residual: np.ndarray, saturate: bool,
             tau_max: float, command: np.ndarray) -> None:
    """command = inner + residual, clipped to [-tau_max, tau_max] when ``saturate``."""
    for b in range(lo, hi):
        for f in range(inner.shape[1]):
            for w in range(2):
                c = inner[b, f, w] + residual[b, f, w]
                if saturate:
                    if c < -tau_max:
                        c = -tau_max
                    elif c > tau_max:
                        c = tau_max
                command[b, f, w] = c


def run(fn: Callable[..., None], batch: int, followers: int, args: tuple[Any, ...],
        min_robots: int | None = None) -> None:
    """``fn(lo, hi, *args)`` over the batch, split over threads when B * F >= ``min_robots``
    (default :data:`kernels.PARALLEL_MIN_ROBOTS`); see :func:`kernels.run_split`."""
    limit = kernels.PARALLEL_MIN_ROBOTS if min_robots is None else min_robots
    kernels.run_split(fn, batch, args, batch * followers >= limit)
