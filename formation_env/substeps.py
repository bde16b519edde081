"""One physics sub-step of every environment: the numpy reference of the simulator's loop.

Under a command held over the sub-step: faults (3)-(4) at its start, RK4 of every follower
(1)-(2) and of the kinematic leader, the divergence guard, the events after it (robot
collisions, obstacle clearance, connectivity) and the statistics at the physics rate
(:mod:`formation_env.metrics`). ``formation_env/compiled/physics.py: advance`` runs the same
sub-steps in compiled code, with the same formulas in the same order of operations.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_env.dynamics import DIVERGENCE_LIMIT, rk4_followers, rk4_leader
from formation_env.events import compute_events
from formation_env.formation import desired
from formation_env.geometry import distance_bearing, wrap_angle
from formation_env.leader import leader_velocity
from formation_env.metrics import StepEvents, window_start

if TYPE_CHECKING:
    from formation_env.config import EnvConfig
    from formation_env.state import SimState


def substep(
    config: EnvConfig, parents: np.ndarray, st: SimState, command: np.ndarray, events: StepEvents
) -> np.ndarray:
    """Advance ``st`` by one physics sub-step under ``command`` (B, F, 2) [N m] (after
    saturation, before faults), updating ``events`` and ``st.stats`` in place; returns the
    command as applied (the caller holds it for the next sub-step).

    A controller that outputs absurd torques (e.g. the printed PPC law) drives the plant to
    inf/NaN: such an environment keeps its last finite state, applies and commands zero
    (the returned command is zero there), and is marked ``diverged``."""
    ep, stats = st.episode, st.stats
    h, a = config.sim.physics_dt, config.model.robot.axle_offset
    tau_max = config.action.torque_limit
    effectiveness, bias = ep.faults.evaluate(st.time)  # (3)-(4) at the sub-step start
    applied = effectiveness * command + bias
    new = rk4_followers(st.followers, applied, ep.disturbance, st.time, h, ep.plant, a)
    blown = ~np.all(np.isfinite(new) & (np.abs(new) < DIVERGENCE_LIMIT), axis=(1, 2))
    if blown.any():
        events.diverged |= blown
        new = np.where(blown[:, None, None], st.followers, new)
        applied = np.where(blown[:, None, None], 0.0, applied)
        command = np.where(blown[:, None, None], 0.0, command)
    st.followers = new
    st.leader_pose = rk4_leader(
        st.leader_pose, lambda t: leader_velocity(ep.leader, t), st.time, h, a
    )
    st.time = st.time + h
    st.ticks += 1
    # events after the sub-step
    poses = np.concatenate([st.leader_pose[:, None, :], st.followers[:, :, :3]], axis=1)
    ev = compute_events(
        poses, ep.obstacles, parents, a, config.sensing.collision_radius, config.sensing.comm_range
    )
    events.collided |= ev.robot_collision[:, 1:]
    events.obstacle_hit |= ev.clearance[:, 1:] < 0.0
    events.connected_all &= ev.connected
    events.min_clear = np.minimum(events.min_clear, ev.clearance[:, 1:])
    # torque statistics at the physics rate
    stats.torque_sq_sum += applied * applied
    started = (stats.substeps > 0)[:, None, None]  # no jump from the rest state
    stats.torque_variation += np.where(started, np.abs(applied - st.applied_torque), 0.0)
    stats.peak_torque = np.maximum(stats.peak_torque, np.abs(applied).max(axis=-1))
    events.cmd_sq += np.mean((command / tau_max) ** 2, axis=-1)
    events.cmd_var += np.mean(np.abs(command - st.commanded_torque), axis=-1) / tau_max
    st.applied_torque = applied
    st.commanded_torque = command
    stats.substeps += 1
    in_window = st.time > window_start(config.sim.duration)
    if in_window.any():
        d_des, p_des, _, _ = desired(config.formation, st.time)
        e_d = ev.edge_distance - d_des
        _, psi = distance_bearing(poses[:, parents], poses[:, 1:], a)
        e_p = wrap_angle(psi - p_des)
        w = in_window[:, None]
        stats.steady_distance_sq += np.where(w, e_d * e_d, 0.0)
        stats.steady_bearing_sq += np.where(w, e_p * e_p, 0.0)
        stats.steady_substeps += in_window
    return command


__all__ = ["substep"]
