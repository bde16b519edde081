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

Optional features follow, in this order (:func:`extra_features`):

- ``observation.neighbors``: per neighbour slot j < Kn (nearest other robot first): mask,
  centre distance / D, sin(bearing), cos(bearing) (body frame; zeros in empty slots);
- ``reference`` action mode: the current offsets, distance / reference_distance and
  bearing / reference_bearing (0 when that maximum is 0), and with
  ``reference_command = "increment"`` the commanded offsets, scaled the same way;
- ``observation.controller_state``: the inner controller's ``features()`` (the PPC:
  z1..z5, funnel widths rho_1..rho_5, rho_hat right/left, zeta_hat right/left / tau_max).

Everything is what the follower senses (the :class:`Sensing` record) plus the inner
loop's own output and state and the policy's own offsets; no fault truth and no true
parameters.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formation_env.compiled import jit
from formation_env.compiled.observation import ObserveInputs, observe_block
from formation_env.config import EnvConfig
from formation_env.geometry import wrap_angle
from formation_env.metrics import slot_error_sq
from formation_env.sensing import Sensing

OBS_LIMIT = 10.0
BASE_FEATURES = 15
OBSTACLE_FEATURES = 5
DISTANCE_ERROR_FEATURE = 0
"""Index of d - d_des [m] in the observation vector."""
BEARING_ERROR_FEATURES = slice(1, 3)
"""sin and cos of the bearing error."""
DESIRED_BEARING_FEATURE = 12
"""Index of psi_des / (pi / 2) (its sign is the side of the follower's slot)."""


NEIGHBOR_FEATURES = 4
REFERENCE_FEATURES = 2


def base_size(config: EnvConfig) -> int:
    """Length of the base layout (the sensed features and the K obstacle slots)."""
    return BASE_FEATURES + OBSTACLE_FEATURES * config.sensing.max_obstacles


def observation_size(config: EnvConfig, controller_features: int = 0) -> int:
    """Length of a follower's observation vector; ``controller_features``: the inner
    controller's ``feature_size`` when ``observation.controller_state`` is on."""
    n = base_size(config)
    if config.observation.neighbors:
        n += NEIGHBOR_FEATURES * config.sensing.max_neighbors
    if config.action.mode == "reference":
        n += REFERENCE_FEATURES * (2 if config.action.reference_command == "increment" else 1)
    if config.observation.controller_state:
        n += controller_features
    return n


def extra_features(
    config: EnvConfig,
    s: Sensing,
    reference_offset: np.ndarray,
    reference_target: np.ndarray,
    controller: Any,
    out: np.ndarray,
) -> None:
    """Write the optional features (module docstring) into ``out[..., base_size:]``
    (B, F, obs) float32, in place; ``reference_offset`` and ``reference_target`` (B, F, 2)
    [m, rad]; ``controller`` offers ``features()`` (B, F, n) when
    ``observation.controller_state`` is on."""
    i = base_size(config)
    parts: list[np.ndarray] = []
    if config.observation.neighbors:
        mask = s.neighbor_mask.astype(float)
        parts.append(
            np.stack(
                [
                    mask,
                    s.neighbor_distance / config.sensing.comm_range,
                    np.sin(s.neighbor_bearing) * mask,
                    np.cos(s.neighbor_bearing) * mask,
                ],
                axis=-1,
            ).reshape(s.distance.shape + (-1,))
        )
    if config.action.mode == "reference":
        act = config.action
        scale = np.array([act.reference_distance, act.reference_bearing])
        parts.append(
            np.divide(reference_offset, scale, out=np.zeros_like(reference_offset), where=scale > 0)
        )
        if act.reference_command == "increment":
            parts.append(
                np.divide(
                    reference_target, scale, out=np.zeros_like(reference_target), where=scale > 0
                )
            )
    if config.observation.controller_state and controller is not None:
        parts.append(np.asarray(controller.features(), dtype=float))
    for part in parts:
        n = int(part.shape[-1])
        out[..., i : i + n] = np.clip(part, -OBS_LIMIT, OBS_LIMIT)
        i += n


BOOL_FIELDS = frozenset({"connected", "obstacle_mask"})
"""The boolean fields of :class:`~formation_env.compiled.observation.ObserveInputs`."""


def observe(
    config: EnvConfig,
    s: Sensing,
    inner_torque: np.ndarray,
    fast: bool = False,
    size: int | None = None,
) -> np.ndarray:
    """(B, F, ``size``) float32 with the base layout filled (``size`` default: the base
    layout's length; :func:`extra_features` fills the rest). ``fast``: the compiled mirror
    :func:`formation_env.compiled.observation.observe_block` (same features; numba
    installed)."""
    n_base = base_size(config)
    size = n_base if size is None else size
    if fast and jit.AVAILABLE:
        c = jit.contiguous
        out = (np.empty if size == n_base else np.zeros)(
            s.distance.shape + (size,), dtype=np.float32
        )
        sensed = ObserveInputs(
            *(
                c(getattr(s, name), np.bool_ if name in BOOL_FIELDS else np.float64)
                for name in ObserveInputs._fields
            )
        )
        observe_block(
            OBS_LIMIT,
            float(config.sensing.comm_range),
            float(config.action.torque_limit),
            sensed,
            c(inner_torque),
            out,
        )
        return out
    D = config.sensing.comm_range
    tau = config.action.torque_limit
    e_d = s.distance - s.desired_distance
    e_psi = wrap_angle(s.bearing - s.desired_bearing)
    base = np.stack(
        [
            e_d,
            np.sin(e_psi),
            np.cos(e_psi),
            np.sin(s.heading_diff),
            np.cos(s.heading_diff),
            s.v,
            s.omega,
            s.leader_v,
            s.leader_omega,
            s.connected.astype(float),
            s.distance / D,
            s.desired_distance / D,
            s.desired_bearing / (np.pi / 2),
            inner_torque[..., 0] / tau,
            inner_torque[..., 1] / tau,
        ],
        axis=-1,
    )
    mask = s.obstacle_mask.astype(float)
    obst = np.stack(
        [
            mask,
            s.obstacle_distance / D,
            np.sin(s.obstacle_bearing) * mask,
            np.cos(s.obstacle_bearing) * mask,
            s.obstacle_radius / D,
        ],
        axis=-1,
    ).reshape(s.distance.shape + (-1,))
    out = np.concatenate([base, obst], axis=-1)
    out = np.clip(out, -OBS_LIMIT, OBS_LIMIT).astype(np.float32)
    if size == n_base:
        return out
    full = np.zeros(s.distance.shape + (size,), dtype=np.float32)
    full[..., :n_base] = out
    return full


def reward(
    config: EnvConfig,
    distance_error: np.ndarray,
    bearing_error: np.ndarray,
    torque_sq_mean: np.ndarray,
    torque_variation: np.ndarray,
    desired_distance: np.ndarray | None = None,
) -> np.ndarray:
    """(B, F) shaped tracking reward (see :class:`~formation_env.config.RewardConfig`).

    ``torque_sq_mean``: (B, F) mean over the env step's sub-steps and both wheels of
    (tau / tau_max)^2 of the commanded torque; ``torque_variation``: (B, F) total variation
    of the commanded torque over the env step divided by tau_max, mean of both wheels;
    ``desired_distance`` (B, F) [m]: the nominal d_des, needed by the slot term
    (``reward.w_slot`` > 0: ``w_slot exp(-(slot / slot_scale)^2)`` with the world-frame
    slot error of :func:`formation_env.metrics.slot_error`).
    """
    rc = config.reward
    track = 0.5 * np.exp(-((distance_error / rc.distance_scale) ** 2)) + 0.5 * np.exp(
        -((bearing_error / rc.bearing_scale) ** 2)
    )
    out = rc.w_track * track - rc.w_torque * torque_sq_mean - rc.w_smooth * torque_variation
    if rc.w_slot > 0.0:
        if desired_distance is None:
            raise ValueError("reward.w_slot > 0 needs the desired distance")
        slot_sq = slot_error_sq(desired_distance + distance_error, desired_distance, bearing_error)
        out = out + rc.w_slot * np.exp(-slot_sq / (rc.slot_scale * rc.slot_scale))
    return out
