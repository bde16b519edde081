"""Per-follower observation vector and shaped reward.

Observation (float32, clipped to [-OBS_LIMIT, OBS_LIMIT]); index: meaning (scale):

    0  distance error d - d_des (1 m)        1  sin(bearing error)     2  cos(bearing error)
    3  sin(heading diff theta_ij)            4  cos(theta_ij)
    5  own v (1 m/s)                         6  own omega (1 rad/s)
    7  leader v (1 m/s, 0 if no message)     8  leader omega (1 rad/s, 0 if no message)
    9  connected (0/1)                       10 distance d / D
    11 desired distance d_des / D            12 desired bearing psi_des / (pi/2)
    13 inner-loop torque right / tau_max     14 inner-loop torque left / tau_max
    15 + 5k .. 19 + 5k, per obstacle slot k < K (nearest first):
       mask, surface distance / D, sin(bearing), cos(bearing), radius / D

Everything is what the follower senses (the :class:`Sensing` record) plus the inner
loop's own output; no fault truth and no true parameters.
"""

from __future__ import annotations

import numpy as np

from formation_env.config import EnvConfig
from formation_env.geometry import wrap_angle
from formation_env.sensing import Sensing

OBS_LIMIT = 10.0
BASE_FEATURES = 15
OBSTACLE_FEATURES = 5


def observation_size(config: EnvConfig) -> int:
    return BASE_FEATURES + OBSTACLE_FEATURES * config.sensing.max_obstacles


def observe(config: EnvConfig, s: Sensing, inner_torque: np.ndarray) -> np.ndarray:
    """(B, F, observation_size) float32."""
    D = config.sensing.comm_range
    tau = config.action.torque_limit
    e_d = s.distance - s.desired_distance
    e_psi = wrap_angle(s.bearing - s.desired_bearing)
    base = np.stack([
        e_d, np.sin(e_psi), np.cos(e_psi), np.sin(s.heading_diff), np.cos(s.heading_diff),
        s.v, s.omega, s.leader_v, s.leader_omega, s.connected.astype(float), s.distance / D,
        s.desired_distance / D, s.desired_bearing / (np.pi / 2),
        inner_torque[..., 0] / tau, inner_torque[..., 1] / tau,
    ], axis=-1)
    mask = s.obstacle_mask.astype(float)
    obst = np.stack([
        mask, s.obstacle_distance / D, np.sin(s.obstacle_bearing) * mask,
        np.cos(s.obstacle_bearing) * mask, s.obstacle_radius / D,
    ], axis=-1).reshape(s.distance.shape + (-1,))
    out = np.concatenate([base, obst], axis=-1)
    return np.clip(out, -OBS_LIMIT, OBS_LIMIT).astype(np.float32)


def reward(config: EnvConfig, distance_error: np.ndarray, bearing_error: np.ndarray,
           torque_sq_mean: np.ndarray, torque_variation: np.ndarray) -> np.ndarray:
    """(B, F) shaped tracking reward (see :class:`~formation_env.config.RewardConfig`).

    ``torque_sq_mean``: (B, F) mean over the env step's sub-steps and both wheels of
    (tau / tau_max)^2 of the commanded torque; ``torque_variation``: (B, F) total variation
    of the commanded torque over the env step divided by tau_max, mean of both wheels.
    """
    rc = config.reward
    track = 0.5 * np.exp(-(distance_error / rc.distance_scale) ** 2) \
        + 0.5 * np.exp(-(bearing_error / rc.bearing_scale) ** 2)
    return rc.w_track * track - rc.w_torque * torque_sq_mean - rc.w_smooth * torque_variation
