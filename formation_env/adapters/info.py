"""Per-agent ``info`` dictionaries (the keys pinned in contract.md) from a StepOutput."""

from __future__ import annotations

from typing import Any

import numpy as np

from formation_env.core import FormationSim, StepOutput
from formation_env.events import algebraic_connectivity, compute_events
from formation_env.formation import desired
from formation_env.geometry import distance_bearing, wrap_angle


def agent_names(num_followers: int) -> list[str]:
    return [f"follower_{k}" for k in range(num_followers)]


def robot_name(index: int) -> str:
    """Robot index (0 = root leader, k + 1 = follower k) -> agent name."""
    return "leader" if index == 0 else f"follower_{index - 1}"


def reset_infos(sim: FormationSim, b: int = 0) -> dict[str, dict[str, Any]]:
    """Infos right after reset: geometry and fault truth, no events yet."""
    st = sim._require_state()
    poses, vel = sim.robot_arrays()
    eff, bias = st.episode.faults.evaluate(st.time)
    d, psi = distance_bearing(poses[:, sim.parents], poses[:, 1:], sim.axle_offset)
    d_des, p_des, _, _ = desired(sim.config.formation, st.time)
    ev = compute_events(poses, st.episode.obstacles, sim.parents, sim.axle_offset,
                        sim.config.sensing.collision_radius, sim.config.sensing.comm_range)
    lam2 = float(algebraic_connectivity(poses[..., :2], sim.config.sensing.comm_range)[b])
    out = {}
    for k, name in enumerate(agent_names(sim.num_followers)):
        p = int(sim.parents[k])
        out[name] = {
            "pose": _pose(poses[b, k + 1]), "velocity": vel[b, k + 1].copy(),
            "leader": robot_name(p), "leader_pose": _pose(poses[b, p]),
            "distance": float(d[b, k]), "bearing": float(psi[b, k]),
            "distance_error": float(d[b, k] - d_des[b, k]),
            "bearing_error": float(wrap_angle(psi[b, k] - p_des[b, k])),
            "connected": bool(ev.connected[b, k]),
            "collision": bool(ev.robot_collision[b, k + 1]),
            "obstacle_clearance": float(ev.clearance[b, k + 1]),
            "fault_active": bool(np.any(eff[b, k] < 1.0) or np.any(bias[b, k] != 0.0)),
            "fault_effectiveness": eff[b, k].copy(), "fault_bias": bias[b, k].copy(),
            "cost": 0.0, "algebraic_connectivity": lam2,
        }
    return out


def _pose(p: np.ndarray) -> np.ndarray:
    return np.array([p[0], p[1], wrap_angle(p[2])])


def step_infos(sim: FormationSim, out: StepOutput, b: int = 0) -> dict[str, dict[str, Any]]:
    """Infos of environment ``b`` after a step, keyed by agent name."""
    st = sim._require_state()
    poses, vel = sim.robot_arrays()
    lam2 = float(out.algebraic_connectivity[b])
    infos = {}
    for k, name in enumerate(agent_names(sim.num_followers)):
        p = int(sim.parents[k])
        eff, bias = out.fault_effectiveness[b, k], out.fault_bias[b, k]
        infos[name] = {
            "pose": _pose(poses[b, k + 1]),
            "velocity": vel[b, k + 1].copy(),
            "leader": robot_name(p),
            "leader_pose": _pose(poses[b, p]),
            "distance": float(out.distance[b, k]),
            "bearing": float(out.bearing[b, k]),
            "distance_error": float(out.distance_error[b, k]),
            "bearing_error": float(out.bearing_error[b, k]),
            "connected": bool(out.connected[b, k]),
            "collision": bool(out.collision[b, k]),
            "obstacle_collision": bool(out.obstacle_collision[b, k]),
            "obstacle_clearance": float(out.obstacle_clearance[b, k]),
            "fault_active": bool(np.any(eff < 1.0) or np.any(bias != 0.0)),
            "fault_effectiveness": eff.copy(),
            "fault_bias": bias.copy(),
            "cost": float(out.cost[b, k]),
            "algebraic_connectivity": lam2,
            "funnel_violation": bool(out.funnel_violation[b, k]),
            "inner_torque": st.inner_torque[b, k].copy(),
            "commanded_torque": st.commanded_torque[b, k].copy(),
            "applied_torque": st.applied_torque[b, k].copy(),
            "time": float(st.time[b]),
        }
    return infos
