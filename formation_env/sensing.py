"""What a follower can measure: the sensing record handed to inner-loop controllers.

Every array is over ``(batch, follower)`` (shape ``(B, F)``) unless noted; obstacle
arrays add a trailing slot axis ``K`` (the ``K`` nearest obstacles in range, nearest
first, padded with zeros where ``obstacle_mask`` is False).

Nothing here is hidden truth: no fault state and no true dynamic parameters. Leader
fields (``leader_v``, ``leader_omega``, ``leader_obstacle_*``) are zero when the leader's
message was not received (``leader_message`` False); the relative pose to the leader
(``distance``, ``bearing``, ``heading_diff``) is the last value measured in range when
``connected`` is False (a sensor cannot see beyond range D). The ``*_offset`` fields
carry the outer policy's reference shaping (``reference`` action mode; zero otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Sensing:
    """One follower-local measurement, batched.

    Units: metres, radians, seconds; angles wrapped to (-pi, pi].
    """

    time: np.ndarray
    """(B,) simulation time [s]."""
    distance: np.ndarray
    """d_ij: leader rear-axle point to follower centre of mass [m]."""
    bearing: np.ndarray
    """psi_ij: 0 = directly behind the leader's rear-axle point, +pi/2 on its left [rad]."""
    heading_diff: np.ndarray
    """theta_ij = theta_i - theta_j (leader minus follower heading) [rad]."""
    v: np.ndarray
    """Own linear velocity (rear-axle point) [m/s]."""
    omega: np.ndarray
    """Own angular velocity [rad/s]."""
    leader_v: np.ndarray
    """Leader's linear velocity [m/s] (0 when no message)."""
    leader_omega: np.ndarray
    """Leader's angular velocity [rad/s] (0 when no message)."""
    connected: np.ndarray
    """bool: d_ij < D, the leader is in communication and sensing range."""
    leader_message: np.ndarray
    """bool: the leader's message (its v, omega and obstacle sensing) was received."""
    obstacle_distance: np.ndarray
    """(B, F, K) distance from the follower's centre of mass to the obstacle surface [m]."""
    obstacle_bearing: np.ndarray
    """(B, F, K) direction of the obstacle centre in the follower's body frame [rad]."""
    obstacle_radius: np.ndarray
    """(B, F, K) obstacle radius [m]."""
    obstacle_mask: np.ndarray
    """(B, F, K) bool: slot holds an obstacle within range D."""
    leader_obstacle_distance: np.ndarray
    """(B, F, K) the leader's own obstacle sensing, relayed (leader's body frame)."""
    leader_obstacle_bearing: np.ndarray
    """(B, F, K) [rad], leader's body frame."""
    leader_obstacle_radius: np.ndarray
    """(B, F, K) [m]."""
    leader_obstacle_mask: np.ndarray
    """(B, F, K) bool; all False when no message."""
    neighbor_distance: np.ndarray
    """(B, F, Kn) centre distance to the nearest other robots within range D (any robot,
    its own leader included), nearest first [m]."""
    neighbor_bearing: np.ndarray
    """(B, F, Kn) their direction in the follower's body frame [rad]."""
    neighbor_mask: np.ndarray
    """(B, F, Kn) bool: slot holds a robot within range."""
    desired_distance: np.ndarray
    """d_ij,d(t) [m] (nominal formation, before any obstacle modification)."""
    desired_bearing: np.ndarray
    """psi_ij,d(t) [rad]."""
    desired_distance_rate: np.ndarray
    """d/dt d_ij,d [m/s]."""
    desired_bearing_rate: np.ndarray
    """d/dt psi_ij,d [rad/s]."""
    distance_offset: np.ndarray
    """Offset of the desired distance commanded by the policy in ``reference`` action mode
    [m] (zero otherwise): a controller that tracks a reference tracks
    ``desired_distance + distance_offset`` (:mod:`formation_env.reference`)."""
    bearing_offset: np.ndarray
    """Offset of the desired bearing [rad] (zero outside ``reference`` mode), added after
    any modification of the bearing the controller makes itself (e.g. obstacle avoidance)."""
    distance_offset_rate: np.ndarray
    """d/dt distance_offset [m/s]."""
    bearing_offset_rate: np.ndarray
    """d/dt bearing_offset [rad/s]."""

    @property
    def batch_size(self) -> int:
        return int(self.distance.shape[0])

    @property
    def num_followers(self) -> int:
        return int(self.distance.shape[1])

    def select(self, mask: np.ndarray) -> Sensing:
        """The record restricted to the environments where ``mask`` (B,) is True."""
        out = {}
        for f in fields(self):
            out[f.name] = getattr(self, f.name)[mask]
        return Sensing(**out)

    @classmethod
    def from_fields(cls, values: dict[str, np.ndarray]) -> Sensing:
        """``Sensing(**values)`` without the frozen dataclass's field-by-field
        ``object.__setattr__`` (10 us against 1 us: the simulator builds a record every env
        step); ``values`` must name every field, nothing else (TypeError otherwise)."""
        if values.keys() != _FIELD_NAMES:
            raise TypeError(
                f"Sensing fields: missing {sorted(_FIELD_NAMES - values.keys())}, "
                f"unknown {sorted(values.keys() - _FIELD_NAMES)}"
            )
        record = object.__new__(cls)
        record.__dict__.update(values)
        return record


_FIELD_NAMES = frozenset(f.name for f in fields(Sensing))
