"""Per-agent ``info`` dictionaries (the keys pinned in contract.md) from a StepOutput."""

from __future__ import annotations

import functools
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
    """Infos of environment ``b`` after a step, keyed by agent name.

    Every (F,) field is converted once with ``tolist()`` (Python floats and bools, as
    ``float``/``bool`` of each element would give); every array entry is a fresh copy of
    its own, shared with no other entry and with no array of the simulator.
    """
    st = sim._require_state()
    poses, vel = sim.robot_arrays()
    pose = poses[b].copy()  # (N, 3), robot 0 = root leader
    pose[:, 2] = wrap_angle(pose[:, 2])
    leader_pose = pose[sim.parents]  # (F, 3), a copy (fancy indexing)
    velocity = vel[b]
    eff, bias = out.fault_effectiveness[b], out.fault_bias[b]  # (F, 2)
    inner, commanded, applied = st.inner_torque[b], st.commanded_torque[b], st.applied_torque[b]
    distance, bearing = float_list(out.distance[b]), float_list(out.bearing[b])
    distance_error = float_list(out.distance_error[b])
    bearing_error = float_list(out.bearing_error[b])
    clearance, cost = float_list(out.obstacle_clearance[b]), float_list(out.cost[b])
    connected, collision = bool_list(out.connected[b]), bool_list(out.collision[b])
    obstacle_collision = bool_list(out.obstacle_collision[b])
    funnel = bool_list(out.funnel_violation[b])
    fault_active = [e0 < 1.0 or e1 < 1.0 or z0 != 0.0 or z1 != 0.0  # any wheel, [right, left]
                    for (e0, e1), (z0, z1) in zip(eff.tolist(), bias.tolist())]
    lam2 = float(out.algebraic_connectivity[b])
    time = float(st.time[b])
    leaders = _leader_names(tuple(sim.parents.tolist()))
    infos = {}
    for k, name in enumerate(_agent_names(sim.num_followers)):
        infos[name] = {
            "pose": pose[k + 1].copy(),
            "velocity": velocity[k + 1].copy(),
            "leader": leaders[k],
            "leader_pose": leader_pose[k].copy(),
            "distance": distance[k],
            "bearing": bearing[k],
            "distance_error": distance_error[k],
            "bearing_error": bearing_error[k],
            "connected": connected[k],
            "collision": collision[k],
            "obstacle_collision": obstacle_collision[k],
            "obstacle_clearance": clearance[k],
            "fault_active": fault_active[k],
            "fault_effectiveness": eff[k].copy(),
            "fault_bias": bias[k].copy(),
            "cost": cost[k],
            "algebraic_connectivity": lam2,
            "funnel_violation": funnel[k],
            "inner_torque": inner[k].copy(),
            "commanded_torque": commanded[k].copy(),
            "applied_torque": applied[k].copy(),
            "time": time,
        }
    return infos


def float_list(a: np.ndarray) -> list[float]:
    """``[float(x) for x in a]`` in one conversion."""
    return np.asarray(a, dtype=np.float64).tolist()


def bool_list(a: np.ndarray) -> list[bool]:
    """``[bool(x) for x in a]`` in one conversion."""
    return np.asarray(a, dtype=bool).tolist()


@functools.lru_cache(maxsize=32)
def _agent_names(num_followers: int) -> tuple[str, ...]:
    return tuple(agent_names(num_followers))


@functools.lru_cache(maxsize=32)
def _leader_names(parents: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(robot_name(p) for p in parents)
