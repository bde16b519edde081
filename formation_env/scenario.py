"""Scenario sampling: everything random about an episode, drawn from its seed.

One episode depends only on (config, seed): each environment of a batch draws from its
own ``numpy.random.default_rng(seed)``, so results do not depend on batch size. The
draws happen at reset (a Python loop over the environments being reset; never in the
step's hot path) and come back stacked as arrays over (B, ...).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from formation_env.config import EnvConfig, RobotParams
from formation_env.dynamics import PlantCoefficients, plant_coefficients
from formation_env.faults import (
    Disturbance,
    FaultSchedule,
    sample_disturbance,
    sample_faults,
    stack_fields,
)
from formation_env.geometry import slot_position
from formation_env.leader import LeaderParams, leader_velocity, sample_leader

EPISODE_FIELDS = ("obstacles.encounter_time", "obstacles.stagger", "obstacles.lateral_offset")
"""Dotted configuration fields that only the sampling at reset reads (no step, observation
or reward does): those an episode schedule (a training curriculum) may change between
episodes, :func:`episode_config`."""


def episode_config(config: EnvConfig, overrides: Mapping[str, Any]) -> EnvConfig:
    """``config`` with ``overrides`` (dotted fields of :data:`EPISODE_FIELDS`) applied,
    validated as the configuration is; ``{}`` gives ``config`` itself. ValueError naming a
    field outside :data:`EPISODE_FIELDS`, or the field and its range for a bad value."""
    if not isinstance(overrides, Mapping):
        raise ValueError(f"episode overrides must be a mapping; got {overrides!r}")
    for key in overrides:
        if key not in EPISODE_FIELDS:
            raise ValueError(
                f"episode overrides: {key!r} is not read by the sampling alone; allowed: "
                f"{', '.join(EPISODE_FIELDS)}"
            )
    return config.replace(**overrides) if overrides else config


UNCERTAIN_PARAMETERS = (
    "body_mass",
    "wheel_mass",
    "body_inertia",
    "wheel_inertia",
    "wheel_diameter_inertia",
    "damping_v",
    "damping_w",
)
_MAX_TRIES = 200


@dataclass(frozen=True)
class EpisodeBatch:
    """Sampled episodes stacked over the batch. Shapes: F followers, K obstacles."""

    seeds: np.ndarray  # (B,) int64
    plant: PlantCoefficients  # each (B, F): the robots' TRUE coefficients (hidden)
    true_params: dict[str, np.ndarray]  # each (B, F) (hidden)
    faults: FaultSchedule  # (B, F, 2, M) (hidden)
    disturbance: Disturbance  # (B, F, 2, C) (hidden)
    leader: LeaderParams  # (B,)
    obstacles: np.ndarray  # (B, K, 3) [x, y, radius]
    leader_pose: np.ndarray  # (B, 3) initial
    followers: np.ndarray  # (B, F, 5) initial [x, y, theta, v, omega]


def _true_params(config: EnvConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n, u = config.num_followers, config.model.uncertainty
    base = config.model.robot
    out = {}
    for f in fields(RobotParams):
        nominal = np.full(n, float(getattr(base, f.name)))
        if f.name in UNCERTAIN_PARAMETERS and u > 0:
            nominal = nominal * (1.0 + u * rng.uniform(-1.0, 1.0, n))
        out[f.name] = nominal
    return out


def _initial_state(config: EnvConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Root leader at the origin heading +x at rest; each follower near its slot
    relative to its (already placed) leader; redrawn until every pair is > R_m + 0.1 m."""
    f, ini, a = config.formation, config.initial, config.model.robot.axle_offset
    n, R = config.num_followers, config.sensing.collision_radius
    leader = np.zeros(3)
    for _ in range(_MAX_TRIES):
        poses = np.zeros((n + 1, 3))
        u = rng.uniform(-1.0, 1.0, size=(n, 3))
        for k in range(n):
            parent = poses[f.parents[k]]
            d = f.distance[k] + ini.distance_offset * u[k, 0]
            psi = f.bearing[k] + ini.bearing_offset * u[k, 1]
            x, y = slot_position(parent, np.float64(d), np.float64(psi), a)
            poses[k + 1] = (x, y, parent[2] + ini.heading_offset * u[k, 2])
        diff = poses[:, None, :2] - poses[None, :, :2]
        gap = np.hypot(diff[..., 0], diff[..., 1]) + np.eye(n + 1) * 1e9
        if gap.min() > R + 0.1:
            followers = np.zeros((n, 5))
            followers[:, :3] = poses[1:]
            return leader, followers
    raise ValueError(
        "initial: could not place followers more than collision_radius + 0.1 m "
        f"apart in {_MAX_TRIES} draws; reduce initial offsets or widen the formation"
    )


def _leader_track(leader: LeaderParams, steps: int, h: float, a: float) -> np.ndarray:
    """(steps + 1, 3) poses of ``steps`` RK4 steps of :func:`dynamics.rk4_leader` from the
    origin, bit for bit, without a Python loop over the steps.

    The leader's kinematics are translation invariant and its heading rate does not depend
    on the pose, so every stage of every step follows from the velocities and the heading:
    the heading is the running sum of its RK4 increments, then the x and y increments of
    all steps are evaluated at once and summed. Each element goes through the same
    floating-point operations, in the same order, as in ``rk4_leader``, and
    ``np.cumsum`` adds sequentially as the step loop did (``tests/env/test_scenario.py``
    compares both on many seeds and presets).
    """
    t = np.arange(steps) * h
    v, w = leader_velocity(leader, np.concatenate([t, t + 0.5 * h, t + h]))  # one call
    (v0, vm, v1), (w0, wm, w1) = np.split(v, 3), np.split(w, 3)
    c = h / 6.0
    theta = np.cumsum(np.concatenate([[0.0], c * (w0 + 2.0 * wm + 2.0 * wm + w1)]))
    th = theta[:-1]
    # headings of the four stages: pose, pose + h/2 k1, pose + h/2 k2, pose + h k3
    stages = (
        (th, v0, w0),
        (th + 0.5 * h * w0, vm, wm),
        (th + 0.5 * h * wm, vm, wm),
        (th + h * wm, v1, w1),
    )
    kx, ky = [], []
    for heading, v, w in stages:
        cos, sin = np.cos(heading), np.sin(heading)
        kx.append(v * cos - a * w * sin)
        ky.append(v * sin + a * w * cos)
    x = np.cumsum(np.concatenate([[0.0], c * (kx[0] + 2.0 * kx[1] + 2.0 * kx[2] + kx[3])]))
    y = np.cumsum(np.concatenate([[0.0], c * (ky[0] + 2.0 * ky[1] + 2.0 * ky[2] + ky[3])]))
    return np.stack([x, y, theta], axis=-1)


def place_obstacles(
    config: EnvConfig, leader: LeaderParams, rng: np.random.Generator
) -> np.ndarray:
    """(K, 3) obstacles: fixed ones, then one on each listed follower's nominal path.

    The path is where the follower's slot is when the (noise-free) leader trajectory is
    at a time drawn in ``encounter_time``; ``lateral_offset`` shifts it outboard (away
    from the leader's centre line, to the left for a slot straight behind).
    """
    oc = config.obstacles
    out = [(o.x, o.y, o.radius) for o in oc.fixed]
    if oc.on_paths:
        a = config.model.robot.axle_offset
        times = rng.uniform(
            oc.encounter_time[0], oc.encounter_time[1], len(oc.on_paths)
        ) + oc.stagger * np.arange(len(oc.on_paths))
        horizon = float(times.max())
        h = 0.05
        steps = int(np.ceil(horizon / h))
        lp = LeaderParams(
            **{fl.name: np.asarray(getattr(leader, fl.name))[None] for fl in fields(LeaderParams)}
        )
        track_arr = _leader_track(lp, steps, h, a)
        fm = config.formation
        for k, t_enc in zip(oc.on_paths, times, strict=True):
            lpose = track_arr[min(int(round(t_enc / h)), steps)]
            # slot chain from the root with all headings equal to the root's
            poses = {0: lpose}
            for j in range(k + 1):
                parent = poses[fm.parents[j]]
                x, y = slot_position(
                    parent, np.float64(fm.distance[j]), np.float64(fm.bearing[j]), a
                )
                poses[j + 1] = np.array([x, y, lpose[2]])
            x, y, th = poses[k + 1]
            side = -1.0 if fm.bearing[k] < 0 else 1.0  # outboard: the slot's side of the leader
            off = side * oc.lateral_offset
            out.append((x - off * np.sin(th), y + off * np.cos(th), oc.radius))
    return np.array(out, dtype=float).reshape(-1, 3)


def sample_episode(config: EnvConfig, seed: int) -> dict:
    """Everything random about one episode (unstacked)."""
    rng = np.random.default_rng(int(seed))
    # Independent child streams: changing one family's draws never shifts another's.
    r_par, r_dist, r_fault, r_lead, r_obs, r_init = rng.spawn(6)
    params = _true_params(config, r_par)
    leader = sample_leader(config.leader, r_lead)
    leader_pose, followers = _initial_state(config, r_init)
    return {
        "params": params,
        "disturbance": sample_disturbance(config.disturbance, config.num_followers, r_dist),
        "faults": sample_faults(config, r_fault),
        "leader": leader,
        "obstacles": _clear_obstacles(config, leader, r_obs, followers, seed),
        "leader_pose": leader_pose,
        "followers": followers,
    }


def start_clearance(config: EnvConfig, obstacles: np.ndarray, followers: np.ndarray) -> np.ndarray:
    """(F, K) obstacle clearance of every follower at the start (centre distance - radius -
    R_m, the obstacle-collision event below 0); ``obstacles`` (K, 3), ``followers`` (F, >= 2)."""
    delta = obstacles[None, :, :2] - followers[:, None, :2]
    return (
        np.hypot(delta[..., 0], delta[..., 1])
        - obstacles[None, :, 2]
        - config.sensing.collision_radius
    )


def _clear_obstacles(
    config: EnvConfig,
    leader: LeaderParams,
    rng: np.random.Generator,
    followers: np.ndarray,
    seed: int,
) -> np.ndarray:
    """The episode's obstacles, redrawn (from their own stream, so nothing else of the
    episode changes) while one would start in collision with a follower: no episode begins
    with an obstacle collision. A scenario whose obstacles cannot be placed clear (e.g. a
    fixed obstacle on a slot) is a ValueError naming the obstacle and follower."""
    for _ in range(_MAX_TRIES):
        obstacles = place_obstacles(config, leader, rng)
        clearance = start_clearance(config, obstacles, followers)
        if obstacles.shape[0] == 0 or np.all(clearance >= 0.0):
            return obstacles
    k, j = (int(i) for i in np.argwhere(clearance < 0.0)[0])
    x, y, r = obstacles[j]
    raise ValueError(
        f"obstacles: obstacle {j} (x={x:.3g}, y={y:.3g}, radius={r:.3g}) starts within "
        f"collision_radius = {config.sensing.collision_radius} m of follower {k} in every one "
        f"of {_MAX_TRIES} draws (episode seed {seed}): move it, or change the formation or "
        "the initial offsets"
    )


def sample_batch(config: EnvConfig, seeds: np.ndarray) -> EpisodeBatch:
    """Sample and stack episodes for ``seeds`` (B,)."""
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1)
    eps = [sample_episode(config, int(s)) for s in seeds]
    params = {name: np.stack([e["params"][name] for e in eps]) for name in eps[0]["params"]}
    plant = plant_coefficients(config.model.kind, params)
    return EpisodeBatch(
        seeds=seeds,
        plant=plant,
        true_params=params,
        faults=stack_fields(FaultSchedule, [e["faults"] for e in eps]),
        disturbance=stack_fields(Disturbance, [e["disturbance"] for e in eps]),
        leader=LeaderParams.stack([e["leader"] for e in eps]),
        obstacles=np.stack([e["obstacles"] for e in eps]),
        leader_pose=np.stack([e["leader_pose"] for e in eps]),
        followers=np.stack([e["followers"] for e in eps]),
    )
