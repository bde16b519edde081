"""Build :class:`~formation_env.sensing.Sensing` records from world poses, for tests and
examples of the baselines without running the simulator.

World poses are ``(x, y, theta)`` of the centre of mass. Everything is batched over
``(B, F)``; obstacles are ``(B, K, 3)`` rows ``(x, y, radius)`` in the world frame. The
body-frame obstacle fields follow the simulator's sensing conventions (surface distance
from the CoM, bearing of the centre, nearest first, masked beyond ``comm_range``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from formation_env.geometry import distance_bearing, slot_position, wrap_angle
from formation_env.perception import sense_obstacles
from formation_env.sensing import Sensing

Array = npt.NDArray[np.float64]


def sensing_from_world(
    leader_pose: npt.ArrayLike,
    follower_pose: npt.ArrayLike,
    *,
    axle_offset: float,
    desired_distance: npt.ArrayLike,
    desired_bearing: npt.ArrayLike,
    follower_velocity: npt.ArrayLike | None = None,
    leader_velocity: npt.ArrayLike | None = None,
    obstacles: npt.ArrayLike | None = None,
    comm_range: float = 5.0,
    relay: bool = True,
    time: float = 0.0,
) -> Sensing:
    """The measurement record of followers at ``follower_pose`` (B, F, 3) whose leaders are
    at ``leader_pose`` (B, F, 3).

    ``follower_velocity`` / ``leader_velocity`` (B, F, 2) = (v, omega), default zero;
    ``obstacles`` (B, K, 3) world circles; ``relay`` False drops the leader's message.
    """
    lp = np.asarray(leader_pose, dtype=float)
    fp = np.asarray(follower_pose, dtype=float)
    b, f = fp.shape[:2]
    fv = (
        np.zeros((b, f, 2))
        if follower_velocity is None
        else np.asarray(follower_velocity, dtype=float)
    )
    lv = (
        np.zeros((b, f, 2)) if leader_velocity is None else np.asarray(leader_velocity, dtype=float)
    )
    obs = np.zeros((b, 0, 3)) if obstacles is None else np.asarray(obstacles, dtype=float)
    d, psi = distance_bearing(lp, fp, axle_offset)
    connected = d < comm_range
    message = connected & relay
    k = obs.shape[1]  # every obstacle in range, nearest first (the simulator's view)
    od, ob, orad, om = sense_obstacles(fp, obs, comm_range, k)
    ld, lb, lrad, lm = sense_obstacles(lp, obs, comm_range, k)
    m3 = message[..., None]
    shape = (b, f)
    return Sensing(
        time=np.full(b, float(time)),
        distance=d,
        bearing=psi,
        heading_diff=wrap_angle(lp[..., 2] - fp[..., 2]),
        v=fv[..., 0].copy(),
        omega=fv[..., 1].copy(),
        leader_v=np.where(message, lv[..., 0], 0.0),
        leader_omega=np.where(message, lv[..., 1], 0.0),
        connected=connected,
        leader_message=message,
        obstacle_distance=od,
        obstacle_bearing=ob,
        obstacle_radius=orad,
        obstacle_mask=om,
        leader_obstacle_distance=np.where(m3, ld, 0.0),
        leader_obstacle_bearing=np.where(m3, lb, 0.0),
        leader_obstacle_radius=np.where(m3, lrad, 0.0),
        leader_obstacle_mask=lm & m3,
        # the only other robot in these hand-built scenes is the leader
        neighbor_distance=np.hypot(lp[..., 0] - fp[..., 0], lp[..., 1] - fp[..., 1])[..., None],
        neighbor_bearing=wrap_angle(
            np.arctan2(lp[..., 1] - fp[..., 1], lp[..., 0] - fp[..., 0]) - fp[..., 2]
        )[..., None],
        neighbor_mask=(np.hypot(lp[..., 0] - fp[..., 0], lp[..., 1] - fp[..., 1]) < comm_range)[
            ..., None
        ],
        desired_distance=np.broadcast_to(np.asarray(desired_distance, dtype=float), shape).copy(),
        desired_bearing=np.broadcast_to(np.asarray(desired_bearing, dtype=float), shape).copy(),
        desired_distance_rate=np.zeros(shape),
        desired_bearing_rate=np.zeros(shape),
        distance_offset=np.zeros(shape),
        bearing_offset=np.zeros(shape),
        distance_offset_rate=np.zeros(shape),
        bearing_offset_rate=np.zeros(shape),
    )


def follower_at(
    leader_pose: npt.ArrayLike,
    distance: npt.ArrayLike,
    bearing: npt.ArrayLike,
    heading: npt.ArrayLike,
    axle_offset: float,
) -> Array:
    """Follower CoM pose (..., 3) at (distance, bearing) from the leader's rear-axle point."""
    lp = np.asarray(leader_pose, dtype=float)
    x, y = slot_position(
        lp, np.asarray(distance, dtype=float), np.asarray(bearing, dtype=float), axle_offset
    )
    return np.stack(np.broadcast_arrays(x, y, np.asarray(heading, dtype=float)), axis=-1)
