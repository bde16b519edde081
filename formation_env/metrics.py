"""Episode statistics and the metrics read from them: one home for every metric.

The simulator accumulates, at the physics rate, the arrays of :class:`EpisodeStats` (and
per env step those of :class:`StepEvents`); :func:`episode_metrics` turns one episode's
statistics into the numbers an evaluation reports. A new metric therefore touches this
module (its accumulator, its formula) and, if it needs a new physics-rate accumulator, the
two sub-step loops that fill the arrays (``formation_env/substeps.py`` and its compiled
mirror ``formation_env/compiled/physics.py``).

Definitions (per episode; an evaluation then averages over episodes):

- ``distance_error_rms`` [m], ``bearing_error_rms`` [rad]: RMS over all followers and every
  physics sub-step of the steady-state window (t > duration / 2 of the scheduled episode)
  of the error to the nominal desired distance and bearing; NaN when the episode ended
  before the window (``window_substeps`` = 0);
- ``connected``: every tree edge d_ij < D at every sub-step;
- ``robot_collision``: any pair of robots (tree edge or not) closer than R_m (centres) at a
  sub-step; ``obstacle_collision``: a clearance (centre distance - radius - R_m) below 0;
  ``collision``: either;
- ``min_obstacle_clearance`` [m] (+inf without obstacles);
- ``torque_rms`` [N m]: RMS of the applied torque (after faults) over wheels, followers and
  sub-steps; ``torque_variation`` [N m/s]: its total variation between sub-steps divided by
  the simulated time, averaged over wheels and followers (the jump from rest at the first
  sub-step is not counted); ``peak_torque`` [N m]: max |applied torque|;
- ``diverged``: the simulator stopped the episode because the closed loop blew up
  numerically, or its state is not finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class EpisodeStats:
    """Running per-episode accumulators (arrays over (B, F) unless noted)."""

    substeps: np.ndarray  # (B,) physics sub-steps so far
    torque_sq_sum: np.ndarray  # (B, F, 2) sum of applied torque^2 [N^2 m^2]
    torque_variation: np.ndarray  # (B, F, 2) sum |delta applied torque| [N m]
    steady_substeps: np.ndarray  # (B,) sub-steps in the steady-state window
    steady_distance_sq: np.ndarray  # (B, F) sum of distance error^2 in the window
    steady_bearing_sq: np.ndarray  # (B, F) sum of bearing error^2 in the window
    min_clearance: np.ndarray  # (B, F) min obstacle clearance [m]
    ever_disconnected: np.ndarray  # (B, F) bool
    ever_collided: np.ndarray  # (B, F) bool, robot-robot
    ever_obstacle_hit: np.ndarray  # (B, F) bool
    peak_torque: np.ndarray  # (B, F) max |applied torque| [N m]
    diverged: np.ndarray  # (B,) bool: the closed loop blew up numerically

    @staticmethod
    def zeros(b: int, f: int) -> "EpisodeStats":
        return EpisodeStats(
            substeps=np.zeros(b, dtype=np.int64), torque_sq_sum=np.zeros((b, f, 2)),
            torque_variation=np.zeros((b, f, 2)), steady_substeps=np.zeros(b, dtype=np.int64),
            steady_distance_sq=np.zeros((b, f)), steady_bearing_sq=np.zeros((b, f)),
            min_clearance=np.full((b, f), np.inf), ever_disconnected=np.zeros((b, f), bool),
            ever_collided=np.zeros((b, f), bool), ever_obstacle_hit=np.zeros((b, f), bool),
            peak_torque=np.zeros((b, f)), diverged=np.zeros(b, bool))

    def fold(self, events: "StepEvents") -> None:
        """Add one env step's events to the episode's."""
        self.ever_collided |= events.collided
        self.ever_obstacle_hit |= events.obstacle_hit
        self.ever_disconnected |= ~events.connected_all
        self.min_clearance = np.minimum(self.min_clearance, events.min_clear)
        self.diverged |= events.diverged


@dataclass
class StepEvents:
    """One env step's accumulators over its sub-steps, (B, F) unless noted: any robot
    collision, any obstacle hit, connected at every sub-step, min clearance [m], the sums
    of the wheel mean of (tau_cmd / tau_max)^2 and of |delta tau_cmd| / tau_max (the
    reward's torque terms), and ``diverged`` (B,)."""

    collided: np.ndarray
    obstacle_hit: np.ndarray
    connected_all: np.ndarray
    min_clear: np.ndarray
    cmd_sq: np.ndarray
    cmd_var: np.ndarray
    diverged: np.ndarray

    @staticmethod
    def zeros(b: int, f: int) -> "StepEvents":
        connected, min_clear = np.empty((b, f), bool), np.empty((b, f))
        connected.fill(True)  # (np.ones and np.full cost several times np.zeros at B = 1)
        min_clear.fill(np.inf)
        return StepEvents(np.zeros((b, f), bool), np.zeros((b, f), bool), connected, min_clear,
                          np.zeros((b, f)), np.zeros((b, f)), np.zeros(b, bool))

    @property
    def cost(self) -> np.ndarray:
        """(B, F) constraints violated this step: robot collision, obstacle, connectivity,
        plus 1 where the closed loop diverged."""
        return self.collided.astype(np.int64) + self.obstacle_hit + (~self.connected_all) \
            + self.diverged[:, None]


def episode_metrics(stats: EpisodeStats, time: np.ndarray, followers: np.ndarray, b: int
                    ) -> dict[str, Any]:
    """The metrics of environment ``b``'s episode (module docstring); ``time`` (B,) [s] and
    ``followers`` (B, F, 5) are the simulator's state at its end."""
    s = stats
    f = followers.shape[1]
    duration = float(time[b])
    n_sub = int(s.substeps[b])
    n_win = int(s.steady_substeps[b])
    if n_win > 0:
        d_rms = math.sqrt(float(s.steady_distance_sq[b].sum()) / (f * n_win))
        p_rms = math.sqrt(float(s.steady_bearing_sq[b].sum()) / (f * n_win))
    else:
        d_rms = p_rms = math.nan
    robot = bool(s.ever_collided[b].any())
    obstacle = bool(s.ever_obstacle_hit[b].any())
    return {
        "duration": duration,
        "robot_collision": robot,
        "obstacle_collision": obstacle,
        "collision": robot or obstacle,
        "connected": not bool(s.ever_disconnected[b].any()),
        "window_substeps": n_win,
        "distance_error_rms": d_rms,
        "bearing_error_rms": p_rms,
        "min_obstacle_clearance": float(s.min_clearance[b].min()),
        "torque_rms": math.sqrt(float(s.torque_sq_sum[b].sum()) / (2 * f * max(n_sub, 1))),
        "torque_variation": float(s.torque_variation[b].sum()) / (2 * f * max(duration, 1e-12)),
        "peak_torque": float(s.peak_torque[b].max()),
        "diverged": bool(s.diverged[b]) or not bool(np.all(np.isfinite(followers[b]))),
    }


__all__ = ["EpisodeStats", "StepEvents", "episode_metrics"]
