"""The end of an env step of :class:`~formation_env.core.FormationSim`: the observations,
the true distances and bearings with their errors, the slot errors of the steady-state
window (``metrics.fold_slot_errors``, both engines), rewards and costs
(:mod:`formation_env.observation`), termination and truncation, the fault state, all in
one :class:`~formation_env.state.StepOutput`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_env.compiled import jit
from formation_env.compiled.faults import FaultArrays, fault_state
from formation_env.compiled.geometry import distance_bearing_block
from formation_env.geometry import distance_bearing, wrap_angle
from formation_env.metrics import StepEvents, fold_slot_errors
from formation_env.observation import reward
from formation_env.sensing import Sensing
from formation_env.state import StepOutput

if TYPE_CHECKING:
    from formation_env.core import FormationSim


def step_output(
    sim: FormationSim,
    events: StepEvents,
    poses: np.ndarray,
    vel: np.ndarray,
    sensing: Sensing,
    twin_reward: np.ndarray | None,
    faults: FaultArrays | None,
    active: np.ndarray | None = None,
) -> StepOutput:
    """Observations, rewards, costs, termination and infos at the end of an env step;
    ``faults``: the compiled episode's fault arrays on the compiled path (which then also
    computes the distances and bearings in one compiled call), None on the numpy path.
    ``active`` (B,): the environments stepped (None: all); the others get reward 0 and are
    neither terminated nor truncated, their slot errors are not counted and their done
    flag stays (their events must be those of no sub-step: ``active.idle_events``)."""
    fast = faults is not None
    st = sim.require_state()
    cfg = sim.config
    b, f = sim.batch_size, sim.num_followers
    obs = sim.observation()
    if faults is not None:  # the same formulas in one compiled call (~1 us against ~19 us at B = 1)
        distance, bearing = np.empty((b, f)), np.empty((b, f))
        distance_bearing_block(
            jit.contiguous(poses), sim.parents, float(sim.axle_offset), distance, bearing
        )
    else:
        distance, bearing = distance_bearing(poses[:, sim.parents], poses[:, 1:], sim.axle_offset)
    e_d = distance - sensing.desired_distance
    e_p = wrap_angle(bearing - sensing.desired_bearing)
    fold_slot_errors(
        st.stats, st.time, cfg.sim.duration, distance, sensing.desired_distance, e_p, active
    )  # the slot errors at the env-step rate (both engines)
    rew = reward(
        cfg,
        e_d,
        e_p,
        events.cmd_sq / cfg.sim.substeps,
        events.cmd_var,
        sensing.desired_distance,
    )
    cost = events.cost
    if cfg.reward.w_cost > 0.0:
        rew = rew - cfg.reward.w_cost * cost
    if twin_reward is not None:
        rew = rew - twin_reward
    violation = np.asarray(getattr(sim.controller, "funnel_violation", np.zeros((b, f), bool)))
    if violation.shape != (b, f):
        violation = np.zeros((b, f), bool)
    term = events.diverged.copy()
    tc = cfg.termination
    if tc.on_collision:
        term |= (events.collided | events.obstacle_hit).any(axis=1)
    if tc.on_disconnect:
        term |= (~events.connected_all).any(axis=1)
    if tc.on_funnel_violation and sim.uses_controller:
        term |= violation.any(axis=1)
    trunc = (st.steps >= cfg.sim.max_steps) & ~term
    if active is None:
        st.done = term | trunc
    else:
        term &= active
        trunc &= active
        rew = np.where(active[:, None], rew, 0.0)
        st.done = np.where(active, term | trunc, st.done)
    if faults is not None:
        eff, bias = np.empty((b, f, 2)), np.empty((b, f, 2))
        fault_state(jit.contiguous(st.time), faults, eff, bias)
    else:
        eff, bias = st.episode.faults.evaluate(st.time)
    return StepOutput(
        observation=obs,
        reward=rew,
        cost=cost,
        terminated=term,
        truncated=trunc,
        collision=events.collided,
        obstacle_collision=events.obstacle_hit,
        connected=events.connected_all,
        obstacle_clearance=events.min_clear,
        distance=distance,
        bearing=bearing,
        distance_error=e_d,
        bearing_error=e_p,
        fault_effectiveness=eff,
        fault_bias=bias,
        funnel_violation=violation.copy(),
        diverged=events.diverged,
        poses=poses,
        velocities=vel,
        comm_range=cfg.sensing.comm_range,
        fast=fast,
    )
