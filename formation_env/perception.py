"""Builds each follower's :class:`~formation_env.sensing.Sensing` record from the true state.

This is the only place that turns simulator truth into measurements: range limits,
body-frame obstacle sensing (K nearest within D), the leader's relayed message, optional
noise and message loss. Fault state and true parameters never pass through here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_env import noise
from formation_env.compiled import jit
from formation_env.compiled.sensing import sense_compiled
from formation_env.config import EnvConfig
from formation_env.events import obstacle_geometry
from formation_env.formation import desired
from formation_env.geometry import distance_bearing, wrap_angle
from formation_env.sensing import Sensing

_STREAM = noise.NORMAL_STREAMS


@dataclass
class HeldMeasurement:
    """Last in-range relative pose per follower (B, F): what a sensor still 'has' once the
    leader has left its range."""

    distance: np.ndarray
    bearing: np.ndarray
    heading_diff: np.ndarray


def sense_obstacles(
    poses: np.ndarray, obstacles: np.ndarray, comm_range: float, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """K nearest obstacles within range for every robot: (B, N, K) surface distance,
    body-frame bearing of the centre, radius, mask."""
    b, n = poses.shape[:2]
    shape = (b, n, k)
    dist, bear, rad = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    mask = np.zeros(shape, dtype=bool)
    if obstacles.shape[1] == 0:
        return dist, bear, rad, mask
    delta, _, surface = obstacle_geometry(poses[..., :2], obstacles)
    in_range = surface < comm_range
    key = np.where(in_range, surface, np.inf)
    order = np.argsort(key, axis=-1, kind="stable")[..., :k]
    m = order.shape[-1]
    sel_key = np.take_along_axis(key, order, axis=-1)
    dx = np.take_along_axis(delta[..., 0], order, axis=-1)
    dy = np.take_along_axis(delta[..., 1], order, axis=-1)
    radius = np.broadcast_to(obstacles[:, None, :, 2], surface.shape)
    ok = np.isfinite(sel_key)
    mask[..., :m] = ok
    dist[..., :m] = np.where(ok, sel_key, 0.0)
    bear[..., :m] = np.where(ok, wrap_angle(np.arctan2(dy, dx) - poses[..., 2:3]), 0.0)
    rad[..., :m] = np.where(ok, np.take_along_axis(radius, order, axis=-1), 0.0)
    return dist, bear, rad, mask


def _neighbors(
    poses: np.ndarray, comm_range: float, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kn nearest other robots within range for every follower: (B, F, Kn) centre
    distance, body-frame bearing, mask."""
    b, n = poses.shape[:2]
    delta = poses[:, None, :, :2] - poses[:, 1:, None, :2]  # (B, F, N, 2) follower -> robot
    dist = np.sqrt(np.sum(delta * delta, axis=-1))
    dist[:, np.arange(n - 1), np.arange(1, n)] = np.inf  # not itself
    key = np.where(dist < comm_range, dist, np.inf)
    order = np.argsort(key, axis=-1, kind="stable")[..., :k]
    m = order.shape[-1]
    sel = np.take_along_axis(key, order, axis=-1)
    ok = np.isfinite(sel)
    dx = np.take_along_axis(delta[..., 0], order, axis=-1)
    dy = np.take_along_axis(delta[..., 1], order, axis=-1)
    shape = (b, n - 1, k)
    nd, nb, nm = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
    nd[..., :m] = np.where(ok, sel, 0.0)
    nb[..., :m] = np.where(ok, wrap_angle(np.arctan2(dy, dx) - poses[:, 1:, 2:3]), 0.0)
    nm[..., :m] = ok
    return nd, nb, nm


def sense(
    config: EnvConfig,
    time: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray,
    obstacles: np.ndarray,
    parents: np.ndarray,
    held: HeldMeasurement,
    seeds: np.ndarray,
    tick: np.ndarray,
    fast: bool = False,
) -> Sensing:
    """Measurements of every follower. ``poses`` (B, N, 3), ``velocities`` (B, N, 2) with
    robot 0 the root leader; updates ``held`` in place where connected.

    ``fast``: compute the record in the compiled loop of
    :mod:`formation_env.compiled.sensing` (same values to rounding, same masks and
    selections) when numba is available; the numpy code below otherwise."""
    if fast and jit.AVAILABLE:
        return sense_compiled(
            config, time, poses, velocities, obstacles, parents, held, seeds, tick
        )
    sc = config.sensing
    a = config.model.robot.axle_offset
    leader_pose = poses[:, parents]
    distance, bearing = distance_bearing(leader_pose, poses[:, 1:], a)
    heading_diff = wrap_angle(leader_pose[..., 2] - poses[:, 1:, 2])
    connected = distance < sc.comm_range
    v, w = velocities[:, 1:, 0].copy(), velocities[:, 1:, 1].copy()
    shape = distance.shape
    if sc.distance_noise > 0:
        distance = np.maximum(
            distance
            + sc.distance_noise * noise.normal(seeds, tick, _STREAM["distance"], shape[1:]),
            1e-3,
        )
    if sc.bearing_noise > 0:
        bearing = wrap_angle(
            bearing + sc.bearing_noise * noise.normal(seeds, tick, _STREAM["bearing"], shape[1:])
        )
        heading_diff = wrap_angle(
            heading_diff
            + sc.bearing_noise * noise.normal(seeds, tick, _STREAM["heading"], shape[1:])
        )
    if sc.velocity_noise > 0:
        v = v + sc.velocity_noise * noise.normal(seeds, tick, _STREAM["speed"], shape[1:])
        w = w + sc.velocity_noise * noise.normal(seeds, tick, _STREAM["turn_rate"], shape[1:])
    held.distance = np.where(connected, distance, held.distance)
    held.bearing = np.where(connected, bearing, held.bearing)
    held.heading_diff = np.where(connected, heading_diff, held.heading_diff)
    message = connected.copy()
    if sc.message_loss > 0:
        message &= (
            noise.uniform(seeds, tick, noise.MESSAGE_LOSS_STREAM, shape[1:]) >= sc.message_loss
        )
    od, ob, orad, om = sense_obstacles(poses, obstacles, sc.comm_range, sc.max_obstacles)
    msg3 = message[..., None]
    nd, nb, nm = _neighbors(poses, sc.comm_range, sc.max_neighbors)
    d_des, p_des, d_rate, p_rate = desired(config.formation, time)
    return Sensing(
        time=time.copy(),
        distance=held.distance.copy(),
        bearing=held.bearing.copy(),
        heading_diff=held.heading_diff.copy(),
        v=v,
        omega=w,
        leader_v=np.where(message, velocities[:, parents, 0], 0.0),
        leader_omega=np.where(message, velocities[:, parents, 1], 0.0),
        connected=connected,
        leader_message=message,
        obstacle_distance=od[:, 1:],
        obstacle_bearing=ob[:, 1:],
        obstacle_radius=orad[:, 1:],
        obstacle_mask=om[:, 1:],
        leader_obstacle_distance=np.where(msg3, od[:, parents], 0.0),
        leader_obstacle_bearing=np.where(msg3, ob[:, parents], 0.0),
        leader_obstacle_radius=np.where(msg3, orad[:, parents], 0.0),
        leader_obstacle_mask=om[:, parents] & msg3,
        neighbor_distance=nd,
        neighbor_bearing=nb,
        neighbor_mask=nm,
        desired_distance=d_des,
        desired_bearing=p_des,
        desired_distance_rate=d_rate,
        desired_bearing_rate=p_rate,
        distance_offset=np.zeros(shape),
        bearing_offset=np.zeros(shape),
        distance_offset_rate=np.zeros(shape),
        bearing_offset_rate=np.zeros(shape),
    )
