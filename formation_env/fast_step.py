"""The simulator's compiled path: its state handed to :mod:`formation_env.compiled`.

:func:`physics_args` builds the record of the compiled physics from the batched state (the
arrays the compiled code writes in place are made C-contiguous first); :func:`fused_step`
runs a whole env step in one call with a controller's compiled env step
(``compiled_env_step()``, :mod:`formation_env.compiled.env_step`). Both give the results of
the numpy loop of :mod:`formation_env.substeps` to rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formation_env.compiled import env_step as es
from formation_env.compiled import sensing as cs
from formation_env.compiled.jit import contiguous
from formation_env.compiled.physics import (
    EpisodeArrays,
    PhysicsArgs,
    RobotState,
    StatsArrays,
    StepAccumulators,
    robot_arrays,
)
from formation_env.compiled.physics import physics_args as _build_physics_args
from formation_env.config import EnvConfig
from formation_env.dynamics import DIVERGENCE_LIMIT
from formation_env.metrics import StepEvents
from formation_env.state import SimState


def writable(obj: Any, name: str, dtype: Any = np.float64, copy: bool = False) -> np.ndarray:
    """``obj.name`` as a C-contiguous array of ``dtype`` that compiled code may write in
    place (a fresh copy when ``copy``, or when the array is not already of that kind)."""
    arr = getattr(obj, name)
    if copy or arr.dtype != dtype or not arr.flags.c_contiguous or not arr.flags.writeable:
        arr = np.array(arr, dtype=dtype, order="C", copy=True)
        setattr(obj, name, arr)
    return arr


def physics_args(
    config: EnvConfig,
    parents: np.ndarray,
    st: SimState,
    episode: EpisodeArrays,
    events: StepEvents,
    zero_persists: bool,
) -> PhysicsArgs:
    """The compiled physics' record of one env step. The state arrays the numpy path
    rebinds every sub-step become fresh copies (arrays a caller kept from an earlier step
    are never written in place); the statistics are updated in place."""
    stats = st.stats
    for name in ("time", "leader_pose", "followers", "applied_torque", "commanded_torque"):
        writable(st, name, copy=True)
    writable(stats, "peak_torque", copy=True)
    for name in ("torque_sq_sum", "torque_variation", "steady_distance_sq", "steady_bearing_sq"):
        writable(stats, name)
    writable(st, "ticks", np.int64)
    writable(stats, "substeps", np.int64)
    writable(stats, "steady_substeps", np.int64)
    robots = RobotState(
        st.time, st.ticks, st.leader_pose, st.followers, st.applied_torque, st.commanded_torque
    )
    step = StepAccumulators(
        events.collided,
        events.obstacle_hit,
        events.connected_all,
        events.min_clear,
        events.cmd_sq,
        events.cmd_var,
        events.diverged,
    )
    accum = StatsArrays(
        stats.torque_sq_sum,
        stats.torque_variation,
        stats.peak_torque,
        stats.substeps,
        stats.steady_substeps,
        stats.steady_distance_sq,
        stats.steady_bearing_sq,
    )
    return _build_physics_args(
        config, parents, robots, episode, step, accum, DIVERGENCE_LIMIT, zero_persists
    )


def sense_buffers(
    config: EnvConfig, parents: np.ndarray, st: SimState, poses: np.ndarray, velocities: np.ndarray
) -> cs.SensingBuffers:
    """The compiled sensing of the current state (updates ``st.held``)."""
    return cs.sense_buffers(
        config,
        st.time,
        poses,
        velocities,
        st.episode.obstacles,
        parents,
        st.held,
        st.episode.seeds,
        st.ticks,
    )


def fused_step(
    config: EnvConfig,
    st: SimState,
    physics: PhysicsArgs,
    compiled: Any,
    controller: Any,
    residual: es.ResidualArgs,
    reference: es.ReferenceArgs,
    prev: cs.SensingBuffers,
    ranges: list[tuple[int, int]] | None = None,
) -> tuple[np.ndarray, np.ndarray, cs.SensingBuffers]:
    """One env step in one compiled call: ``compiled`` = ``(env_step, state)`` from the
    controller's ``compiled_env_step()``, ``prev`` the sensing buffers of the last record;
    returns the end-of-step robot arrays (B, N, 3), (B, N, 2) and sensing buffers, and
    hands the controller its state back (``compiled_done``). ``ranges``: step only these
    runs ``(lo, hi)`` of environments (``jit.active_ranges``); the others keep their state,
    and their rows of the outputs (robot arrays, sensing buffers, inner torque) are their
    current ones: the robot arrays of their state, the last record ``prev``, the last
    inner torque."""
    env_step, state = compiled
    sim = config.sim
    b, f = st.followers.shape[:2]
    params, formation, k_obs, k_nb = cs.config_arrays(config)
    poses, vel = np.empty((b, f + 1, 3)), np.empty((b, f + 1, 2))
    robots = physics.robots
    if ranges is not None:  # the rows of the environments not stepped: their current ones
        robot_arrays(
            0,
            b,
            robots.time,
            robots.leader_pose,
            robots.followers,
            physics.episode.leader,
            poses,
            vel,
        )
        inner = np.array(st.inner_torque, dtype=np.float64, order="C", copy=True)
        cur = cs.SensingBuffers(*(np.array(x, order="C", copy=True) for x in prev))
    else:
        inner = np.empty((b, f, 2))
        cur = cs.new_buffers(b, f, k_obs, k_nb)
    held = es.HeldArrays(
        *(
            np.array(x, dtype=np.float64, order="C")
            for x in (st.held.distance, st.held.bearing, st.held.heading_diff)
        )
    )
    args = es.EnvStepArgs(
        n_ticks=sim.substeps // sim.controller_every,
        block=sim.controller_every,
        dt=sim.controller_dt,
        saturate=bool(config.action.saturate),
        tau_max=float(config.action.torque_limit),
        residual=residual,
        reference=reference,
        inner=inner,
        command=np.empty((b, f, 2)),
        robot=es.RobotBuffers(
            robots.time, robots.leader_pose, robots.followers, physics.episode.leader, poses, vel
        ),
        sense=es.SenseArgs(
            params,
            formation,
            physics.parents,
            physics.episode.obstacles,
            contiguous(st.episode.seeds, np.int64),
            robots.ticks,
        ),
        held=held,
        prev=prev,
        cur=cur,
        physics=physics,
    )
    if ranges is None:
        es.run(env_step, args, state)
    else:
        es.run(env_step, args, state, ranges)
    controller.compiled_done(state, args.inner)
    st.inner_torque = args.inner
    st.held.distance, st.held.bearing, st.held.heading_diff = held
    return poses, vel, args.cur


def residual_args(start: np.ndarray, end: np.ndarray, linear: bool) -> es.ResidualArgs:
    return es.ResidualArgs(contiguous(start), contiguous(end), bool(linear))


def reference_args(
    enabled: bool, start: np.ndarray, target: np.ndarray, rates: np.ndarray, gain: float
) -> es.ReferenceArgs:
    return es.ReferenceArgs(
        bool(enabled),
        contiguous(start),
        contiguous(target),
        contiguous(rates),
        float(gain),
        np.array(start, dtype=np.float64, order="C", copy=True),
    )


__all__ = [
    "fused_step",
    "physics_args",
    "reference_args",
    "residual_args",
    "sense_buffers",
    "writable",
]
