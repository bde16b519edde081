"""Episode statistics and the metrics read from them: one home for every metric.

The simulator accumulates, at the physics rate, the arrays of :class:`EpisodeStats` (and
per env step those of :class:`StepEvents`), and at the env-step rate the slot errors
(:func:`fold_slot_errors`, called once per step by ``formation_env/core.py`` on both
engines); :func:`episode_metrics` turns one episode's statistics into the numbers an
evaluation reports. The table :data:`formation_env.metric_table.METRICS` holds, per metric,
its unit, a one-line description, how an evaluation aggregates it over episodes and how
``formation eval`` prints it; the per-episode rows, the summary and the printed table of
:mod:`training` iterate it. A new metric therefore touches this module (its accumulator,
its formula), adds one row to that table and, if it needs a new physics-rate accumulator,
the two sub-step loops that fill the arrays (``formation_env/substeps.py`` and its compiled
mirror ``formation_env/compiled/physics.py``); one read from the end-of-step values needs
neither.

Definitions (per episode; an evaluation then averages over episodes):

- ``distance_error_rms`` [m], ``bearing_error_rms`` [rad]: RMS over all followers and every
  physics sub-step of the steady-state window (t > duration / 2 of the scheduled episode,
  :func:`window_start`) of the error to the nominal desired distance and bearing; NaN when
  the episode ended before the window (``window_substeps`` = 0);
- ``slot_error_rms`` [m], ``slot_error_max`` [m]: the world-frame distance between a
  follower's centre of mass and its *slot*, the point at the nominal desired distance
  d_des and bearing psi_des from its leader (no policy reference offset): from the true
  distance d = d_des + e_d and the bearing error e_psi, by the law of cosines,
  ``slot^2 = e_d^2 + 4 d d_des sin^2(e_psi / 2)`` (:func:`slot_error`). Sampled at the
  env-step rate (the end-of-step true values every step computes; engine-independent,
  :func:`fold_slot_errors`) over the same window; RMS over followers and window steps,
  and max over them; both NaN when the window was not reached. Unlike the two RMS above it
  cannot be held by trading one coordinate for the other: a wing follower mirrored to the
  wrong side of its leader at the right distance has e_d = 0 but a slot error of
  2 d_des |sin psi_des| (4.2 m at d_des = 3 m, psi_des = +-45 deg);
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
  numerically, or its state is not finite;
- ``success``: the formation was held safely: no robot collision, no obstacle collision,
  connected throughout, not diverged, and ``slot_error_rms`` at most the scenario's
  ``success.slot_error`` (false when the window was not reached). Its default is
  ``SUCCESS_SLOT_ERROR``; the benchmark tasks without obstacles on the slots (``default``,
  ``chain-4``, ``large``) judge with 0.25 m (``formation_env.tasks``).

Why the default ``SUCCESS_SLOT_ERROR`` = 1.0 m (a third of the 3 m spacing), measured with
the PPC on the 32 held-out episodes of every task of :mod:`formation_env.tasks`: where it holds the
formation its slot-error RMS is 0.05-0.10 m without obstacles (``default``, ``chain-4``)
and 0.33-0.98 m in its collision-free episodes with obstacles (``faults-heavy``,
``obstacle-behind``). There the nominal slot runs through an obstacle inside the window,
so every collision-free policy must leave it: the clearance of the ideal formation's slot
paths alone forces a slot-error RMS above 0.25 m (8 % of the spacing) in 17/32, 32/32 and
32/32 episodes of ``faults-heavy``, ``obstacle-behind`` and ``obstacles-simultaneous``,
and a bound that tight would fail every safe policy there. Where the formation is
abandoned the slot-error RMS is 1.3 m and more: one wing follower of three turned to
bearing 0 gives 1.33 m, turned past its leader
to the other side 1.66 m (at an unchanged distance-error RMS of 0.025 m), the lost chains
of ``large`` 2.6-8.5 m. Temporary detours and a permanent offset of similar RMS are not
told apart: ``slot_error_max`` and the RMS itself stay in every table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

SUCCESS_SLOT_ERROR = 1.0
"""[m] The default largest ``slot_error_rms`` of a successful episode (module docstring:
why); a scenario sets its own in ``success.slot_error``."""


def window_start(duration: float) -> float:
    """Start [s] of the steady-state window of an episode scheduled for ``duration`` [s]:
    a sample at time t (after its sub-step or env step) is in the window when t > this
    (duration / 2, less 1e-9 for the rounding of the accumulated time)."""
    return 0.5 * duration - 1e-9


def slot_error_sq(
    distance: np.ndarray, desired_distance: np.ndarray, bearing_error: np.ndarray
) -> np.ndarray:
    """Squared world-frame distance [m^2] from a follower to its slot, elementwise (any
    shape): ``e_d^2 + 4 d d_des sin^2(e_psi / 2)`` with ``distance`` d [m] the true d_ij,
    ``desired_distance`` d_des [m] and ``bearing_error`` e_psi [rad], e_d = d - d_des (the
    law of cosines in the triangle leader rear-axle point, follower, slot; this form has no
    cancellation at small errors). A fresh array."""
    e_d = distance - desired_distance
    out = np.sin(0.5 * bearing_error)
    out *= out
    out *= distance
    out *= 4.0 * desired_distance
    out += e_d * e_d
    return out


def slot_error(
    distance: np.ndarray, desired_distance: np.ndarray, bearing_error: np.ndarray
) -> np.ndarray:
    """World-frame distance [m] from a follower to its slot (:func:`slot_error_sq`)."""
    return np.sqrt(slot_error_sq(distance, desired_distance, bearing_error))


@dataclass
class EpisodeStats:
    """Running per-episode accumulators (arrays over (B, F) unless noted): the physics-rate
    ones from the sub-step loops, the ``steady_s*`` slot ones from :func:`fold_slot_errors`.
    Saved and restored field by field (``formation_env/state_io.py``); updated in place."""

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
    steady_steps: np.ndarray  # (B,) env steps ending in the steady-state window
    steady_slot_sq: np.ndarray  # (B, F) sum of slot error^2 over them [m^2]
    steady_slot_sq_max: np.ndarray  # (B, F) max slot error^2 over them [m^2] (0 before any)

    @staticmethod
    def zeros(b: int, f: int) -> EpisodeStats:
        return EpisodeStats(
            substeps=np.zeros(b, dtype=np.int64),
            torque_sq_sum=np.zeros((b, f, 2)),
            torque_variation=np.zeros((b, f, 2)),
            steady_substeps=np.zeros(b, dtype=np.int64),
            steady_distance_sq=np.zeros((b, f)),
            steady_bearing_sq=np.zeros((b, f)),
            min_clearance=np.full((b, f), np.inf),
            ever_disconnected=np.zeros((b, f), bool),
            ever_collided=np.zeros((b, f), bool),
            ever_obstacle_hit=np.zeros((b, f), bool),
            peak_torque=np.zeros((b, f)),
            diverged=np.zeros(b, bool),
            steady_steps=np.zeros(b, dtype=np.int64),
            steady_slot_sq=np.zeros((b, f)),
            steady_slot_sq_max=np.zeros((b, f)),
        )

    def fold(self, events: StepEvents) -> None:
        """Add one env step's events to the episode's."""
        self.ever_collided |= events.collided
        self.ever_obstacle_hit |= events.obstacle_hit
        self.ever_disconnected |= ~events.connected_all
        self.min_clearance = np.minimum(self.min_clearance, events.min_clear)
        self.diverged |= events.diverged


def fold_slot_errors(
    stats: EpisodeStats,
    time: np.ndarray,
    duration: float,
    distance: np.ndarray,
    desired_distance: np.ndarray,
    bearing_error: np.ndarray,
    mask: np.ndarray | None = None,
) -> None:
    """Add one env step's end-of-step slot errors (:func:`slot_error`) to the window
    accumulators of the environments whose ``time`` (B,) [s] is in the steady-state window
    of a ``duration`` [s] episode (:func:`window_start`) and, with ``mask`` (B,), where it
    is True (the environments that took the step); ``distance``, ``desired_distance`` [m]
    and ``bearing_error`` [rad] are (B, F). The one code path of both engines: the
    simulator calls it once per env step with the values its step output reports."""
    in_window = time > window_start(duration)
    if mask is not None:
        in_window &= mask
    inside = np.count_nonzero(in_window)  # (cheaper than any()/all() at B = 1)
    if inside == 0:
        return
    sq = slot_error_sq(distance, desired_distance, bearing_error)
    if inside < in_window.shape[0]:
        sq[~in_window] = 0.0
    stats.steady_slot_sq += sq
    np.maximum(stats.steady_slot_sq_max, sq, out=stats.steady_slot_sq_max)
    stats.steady_steps += in_window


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
    def zeros(b: int, f: int) -> StepEvents:
        connected, min_clear = np.empty((b, f), bool), np.empty((b, f))
        connected.fill(True)  # (np.ones and np.full cost several times np.zeros at B = 1)
        min_clear.fill(np.inf)
        return StepEvents(
            np.zeros((b, f), bool),
            np.zeros((b, f), bool),
            connected,
            min_clear,
            np.zeros((b, f)),
            np.zeros((b, f)),
            np.zeros(b, bool),
        )

    @property
    def cost(self) -> np.ndarray:
        """(B, F) constraints violated this step: robot collision, obstacle, connectivity,
        plus 1 where the closed loop diverged."""
        return (
            self.collided.astype(np.int64)
            + self.obstacle_hit
            + (~self.connected_all)
            + self.diverged[:, None]
        )


def episode_metrics(
    stats: EpisodeStats,
    time: np.ndarray,
    followers: np.ndarray,
    b: int,
    success_slot_error: float = SUCCESS_SLOT_ERROR,
) -> dict[str, Any]:
    """The metrics of environment ``b``'s episode (module docstring); ``time`` (B,) [s] and
    ``followers`` (B, F, 5) are the simulator's state at its end; ``success_slot_error``
    [m] the success bound (the scenario's ``success.slot_error``)."""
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
    n_steps = int(s.steady_steps[b])
    if n_steps > 0:
        slot_rms = math.sqrt(float(s.steady_slot_sq[b].sum()) / (f * n_steps))
        slot_max = math.sqrt(float(s.steady_slot_sq_max[b].max()))
    else:
        slot_rms = slot_max = math.nan
    robot = bool(s.ever_collided[b].any())
    obstacle = bool(s.ever_obstacle_hit[b].any())
    connected = not bool(s.ever_disconnected[b].any())
    diverged = bool(s.diverged[b]) or not bool(np.all(np.isfinite(followers[b])))
    return {
        "duration": duration,
        "robot_collision": robot,
        "obstacle_collision": obstacle,
        "collision": robot or obstacle,
        "connected": connected,
        "window_substeps": n_win,
        "distance_error_rms": d_rms,
        "bearing_error_rms": p_rms,
        "slot_error_rms": slot_rms,
        "slot_error_max": slot_max,
        "min_obstacle_clearance": float(s.min_clearance[b].min()),
        "torque_rms": math.sqrt(float(s.torque_sq_sum[b].sum()) / (2 * f * max(n_sub, 1))),
        "torque_variation": float(s.torque_variation[b].sum()) / (2 * f * max(duration, 1e-12)),
        "peak_torque": float(s.peak_torque[b].max()),
        "diverged": diverged,
        "success": is_success(robot, obstacle, connected, diverged, slot_rms, success_slot_error),
    }


def is_success(
    robot_collision: bool,
    obstacle_collision: bool,
    connected: bool,
    diverged: bool,
    slot_error_rms: float,
    bound: float = SUCCESS_SLOT_ERROR,
) -> bool:
    """An episode's ``success`` (module docstring): safe, connected, finite, and its
    ``slot_error_rms`` [m] at most ``bound`` [m] (NaN, no window: False)."""
    return (
        not robot_collision
        and not obstacle_collision
        and connected
        and not diverged
        and bool(slot_error_rms <= bound)
    )


__all__ = [
    "SUCCESS_SLOT_ERROR",
    "EpisodeStats",
    "StepEvents",
    "episode_metrics",
    "fold_slot_errors",
    "is_success",
    "slot_error",
    "slot_error_sq",
    "window_start",
]
