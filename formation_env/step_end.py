"""The end of an env step of :class:`~formation_env.core.FormationSim`: the observations,
the true distances and bearings with their errors, the slot errors of the steady-state
window (``metrics.fold_slot_errors``, both engines), rewards and costs
(:mod:`formation_env.observation`), termination and truncation, the fault state, all in
one :class:`~formation_env.state.StepOutput`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_env.geometry import wrap_angle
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
    active: np.ndarray | None = None,
) -> StepOutput:
    """Observations, rewards, costs, termination and infos at the end of an env step (the
    distances, bearings and fault state by the simulator's engine, ``sim.engine``).
    ``active`` (B,): the environments stepped (None: all); the others get reward 0 and are
    neither terminated nor truncated, their slot errors are not counted and their done
    flag stays (their events must be those of no sub-step: ``active.idle_events``)."""
    st = sim.require_state()
    cfg = sim.config
    b, f = sim.batch_size, sim.num_followers
    obs = sim.observation()
    distance, bearing = sim.engine.distance_bearing(sim, poses)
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
    eff, bias = sim.engine.fault_state(sim)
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
        connectivity=sim.engine.connectivity,
    )
