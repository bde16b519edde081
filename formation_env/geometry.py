"""Planar geometry of the leader-follower pair (the definitions before eq. (5)).

Poses are at the centre of mass; the leader's reference point is its rear-axle point
x_bar = x - a cos(theta). Bearing psi_ij = theta_i - atan2(y_bar_i - y_j, x_bar_i - x_j):
0 = follower directly behind the leader, +pi/2 on the leader's left.
All functions are elementwise over arbitrary leading shapes.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, TWO_PI)


def rear_axle_point(
    x: np.ndarray, y: np.ndarray, theta: np.ndarray, axle_offset: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(x_bar, y_bar) = centre of mass minus a along the heading [m]."""
    return x - axle_offset * np.cos(theta), y - axle_offset * np.sin(theta)


def distance_bearing(
    leader_pose: np.ndarray, follower_pose: np.ndarray, axle_offset: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """d_ij [m] and psi_ij [rad] from poses [..., 3] = (x, y, theta)."""
    xb, yb = rear_axle_point(
        leader_pose[..., 0], leader_pose[..., 1], leader_pose[..., 2], axle_offset
    )
    dx = xb - follower_pose[..., 0]
    dy = yb - follower_pose[..., 1]
    distance = np.hypot(dx, dy)
    bearing = wrap_angle(leader_pose[..., 2] - np.arctan2(dy, dx))
    return distance, bearing


def slot_position(
    leader_pose: np.ndarray,
    distance: np.ndarray,
    bearing: np.ndarray,
    axle_offset: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Follower centre of mass at (distance, bearing) from the leader: inverse of
    :func:`distance_bearing`."""
    xb, yb = rear_axle_point(
        leader_pose[..., 0], leader_pose[..., 1], leader_pose[..., 2], axle_offset
    )
    direction = leader_pose[..., 2] - bearing  # direction from follower to leader point
    return xb - distance * np.cos(direction), yb - distance * np.sin(direction)


def relative_rates(
    distance: np.ndarray,
    bearing: np.ndarray,
    heading_diff: np.ndarray,
    v_follower: np.ndarray,
    w_follower: np.ndarray,
    v_leader: np.ndarray,
    w_leader: np.ndarray,
    axle_offset: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (5): (d_dot, psi_dot) with phi = psi - theta_ij."""
    phi = bearing - heading_diff
    d_dot = (
        -v_follower * np.cos(phi)
        + axle_offset * w_follower * np.sin(phi)
        + v_leader * np.cos(bearing)
    )
    psi_dot = (
        v_follower * np.sin(phi)
        + axle_offset * w_follower * np.cos(phi)
        - v_leader * np.sin(bearing)
    ) / distance + w_leader
    return d_dot, psi_dot
