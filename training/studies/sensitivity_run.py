"""One cell of the sensitivity map: a batch of episodes of one controller on one scenario.

:func:`run_cell` runs every episode of a cell as ONE :class:`~formation_env.core.FormationSim`
batch (the compiled path when numba is installed), episode k on seed ``seed + k``, with the
zero residual action and termination on collision switched off, so that every event is
counted over the whole episode. Per episode it reads the simulator's physics-rate
statistics (:func:`formation_env.metrics.episode_metrics`) and the controller's funnel
flags, and adds what the evaluation of :mod:`training.evaluation.evaluate` does not keep:

- ``tv_start`` / ``tv_late`` [N m/s]: the applied torque's total variation per wheel over
  the start window [0, ``START_WINDOW``] and over [``LATE_FROM``, end], from snapshots of
  the simulator's accumulated variation (so still at the physics rate);
- ``min_pair_distance`` [m]: the smallest centre distance of any two robots, sampled at
  the env-step rate (a diagnostic; collisions themselves are checked at every sub-step);
- with ``per_tick`` the commanded torque at every controller tick (``sim.env_dt`` is set
  to the controller period, which with the zero action leaves the closed loop unchanged)
  and its ``reversal_share``: the share of ticks at which the torque's increment changes
  sign (a chattering loop reverses at almost every tick, a smooth one rarely).

Objectives (1)-(3) of the paper, as counted here: (1) every tree edge connected
(d_ij < D) at every physics sub-step and no pair of robots (tree edge or not) closer than
R_m; (2) the prescribed performance: no |z_n| >= 1 (the PPC's sticky flag); (3) no
obstacle collision (clearance < 0). A cell ``holds`` when all three hold in every one of
its episodes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from baselines import make_controller
from formation_env.config import EnvConfig
from formation_env.core import FormationSim, controller_context
from formation_env.metrics import episode_metrics

START_WINDOW = 5.0
"""End of the start window [s] of ``tv_start``."""
LATE_FROM = 10.0
"""Start of the late window [s] of ``tv_late``."""
Z_CHANNELS = ("distance", "bearing", "heading", "linear_velocity", "angular_velocity")
REVERSAL_MIN_STEP = 1e-3
"""Torque increments below this [N m] count as no change in ``reversal_share``."""


@dataclass(frozen=True)
class Cell:
    """One grid cell: a scenario and a controller (by registered name) with overrides."""

    config: EnvConfig
    controller: str = "ppc"
    controller_overrides: Mapping[str, Any] = field(default_factory=dict)
    label: Mapping[str, Any] = field(default_factory=dict)


def _tv_window(
    total: np.ndarray, start: np.ndarray | None, t_from: float, t_to: float
) -> np.ndarray:
    """(F, 2) variation per wheel per second between a snapshot ``start`` taken at
    ``t_from`` and ``total`` at ``t_to`` [s] (NaN if the window was not reached)."""
    if start is None or not t_to > t_from:
        return np.full(total.shape, math.nan)
    return (total - start) / (t_to - t_from)


class _Episodes:
    """Per-environment bookkeeping of a cell's batch: snapshots and finished rows."""

    def __init__(self, sim: FormationSim, seeds: np.ndarray) -> None:
        self.sim, self.seeds = sim, seeds
        b = len(seeds)
        self.rows: list[dict[str, Any] | None] = [None] * b
        self.tv_start: list[np.ndarray | None] = [None] * b
        self.tv_late: list[np.ndarray | None] = [None] * b
        self.min_pair = np.full(b, np.inf)

    def observe(self, positions: np.ndarray, live: np.ndarray) -> None:
        """After a step: the pair distances and the window snapshots of live environments."""
        st = self.sim.require_state()
        d = np.linalg.norm(positions[:, :, None, :] - positions[:, None, :, :], axis=-1)
        iu = np.triu_indices(d.shape[1], 1)
        pair = d[:, iu[0], iu[1]].min(axis=1) if len(iu[0]) else np.full(len(d), np.inf)
        self.min_pair = np.where(live, np.minimum(self.min_pair, pair), self.min_pair)
        for b in np.flatnonzero(live):
            t = float(st.time[b])
            if self.tv_start[b] is None and t >= START_WINDOW - 1e-9:
                self.tv_start[b] = st.stats.torque_variation[b].copy()
            if self.tv_late[b] is None and t >= LATE_FROM - 1e-9:
                self.tv_late[b] = st.stats.torque_variation[b].copy()

    def finish(self, b: int, terminated: bool) -> None:
        st = self.sim.require_state()
        ctrl = self.sim.controller
        row = episode_metrics(
            st.stats, st.time, st.followers, b, self.sim.config.success.slot_error
        )
        diagnose = getattr(ctrl, "diagnostics", None)
        diag = diagnose() if callable(diagnose) else None
        if diag is not None and "max_abs_z" in diag:
            row["funnel_violation"] = bool(np.asarray(diag["funnel_violation"][b]).any())
            row["max_abs_z"] = np.asarray(diag["max_abs_z"][b]).max(axis=0).tolist()
        else:
            row["funnel_violation"], row["max_abs_z"] = None, None
        total = st.stats.torque_variation[b]
        end = float(st.time[b])
        snap = self.tv_start[b]
        row["tv_start"] = (
            _tv_window(snap, np.zeros_like(total), 0.0, START_WINDOW)
            if snap is not None
            else np.full(total.shape, math.nan)
        )
        row["tv_late"] = _tv_window(total, self.tv_late[b], LATE_FROM, end)
        row["min_pair_distance"] = float(self.min_pair[b])
        row["seed"], row["terminated"] = int(self.seeds[b]), bool(terminated)
        self.rows[b] = row


def run_cell(
    cell: Cell, episodes: int, seed: int, per_tick: bool = False, per_episode: bool = False
) -> dict[str, Any]:
    """Run the cell's ``episodes`` episodes (seeds ``seed`` ..) in one batch; the summary of
    :func:`summarize_cell`, plus ``ticks`` (T, B, F, 2) commanded torques with ``per_tick``
    and ``per_episode`` (each episode's seed and events) with ``per_episode``."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1; got {episodes}")
    cfg = cell.config.replace(**{"termination.on_collision": False, "action.mode": "residual"})
    if per_tick:
        cfg = cfg.replace(**{"sim.env_dt": cfg.sim.controller_dt})
    ctrl = make_controller(
        cell.controller, controller_context(cfg), **dict(cell.controller_overrides)
    )
    t0 = time.perf_counter()
    sim = FormationSim(cfg, batch_size=episodes, controller=ctrl)
    seeds = np.arange(seed, seed + episodes, dtype=np.int64)
    sim.reset(seeds)
    book = _Episodes(sim, seeds)
    zero = np.zeros((episodes, cfg.num_followers, 2))
    live = np.ones(episodes, dtype=bool)
    ticks: list[np.ndarray] = []
    for _ in range(cfg.sim.max_steps):
        out = sim.step(zero, active=None if live.all() else live)  # an ended one stays put
        st = sim.require_state()
        if per_tick:
            ticks.append(np.where(live[:, None, None], st.commanded_torque, np.nan))
        positions = sim.robot_arrays()[0][..., :2]
        book.observe(positions, live)
        ended = out.terminated | out.truncated
        done = ended & live
        for b in np.flatnonzero(done):
            book.finish(int(b), bool(out.terminated[b]))
        live &= ~done
        if not live.any():
            break
    rows = [r for r in book.rows if r is not None]
    result = summarize_cell(rows)
    result["wall_s"] = time.perf_counter() - t0
    if per_episode:
        result["per_episode"] = [
            {
                "seed": r["seed"],
                "robot_collision": r["robot_collision"],
                "obstacle_collision": r["obstacle_collision"],
                "disconnected": not r["connected"],
                "funnel_violation": bool(r["funnel_violation"]),
                "min_clearance": r["min_obstacle_clearance"],
            }
            for r in rows
        ]
    if per_tick:
        tau = np.stack(ticks)  # (T, B, F, 2)
        result["reversal_share"] = reversal_share(tau, cfg.sim.controller_dt)
        result["ticks"] = tau
    return result


def reversal_share(
    tau: np.ndarray,
    dt: float,
    windows: tuple[tuple[float, float], ...] = ((0.0, START_WINDOW), (LATE_FROM, math.inf)),
) -> dict[str, float]:
    """Mean over wheels and episodes of the share of ticks at which the torque increment
    changes sign (|increments| >= REVERSAL_MIN_STEP), per time window (``"0-5"``, ...)."""
    d = np.diff(tau, axis=0)
    d = np.where(np.abs(d) >= REVERSAL_MIN_STEP, d, 0.0)
    flip = (d[1:] * d[:-1]) < 0  # (T - 2, B, F, 2); NaN compares False
    t = (np.arange(flip.shape[0]) + 2) * dt
    out = {}
    for lo, hi in windows:
        sel = (t > lo) & (t <= hi)
        key = f"{lo:g}-{hi:g}" if math.isfinite(hi) else f"{lo:g}-end"
        out[key] = float(flip[sel].mean()) if sel.any() else math.nan
    return out


def _mean(values: list[float]) -> float:
    x = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(x)) if len(x) == len(values) and x else math.nan


def summarize_cell(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts and means over a cell's episodes (module docstring)."""
    n = len(rows)
    viol = [r["funnel_violation"] for r in rows]
    has_funnels = all(v is not None for v in viol)
    out: dict[str, Any] = {
        "episodes": n,
        "connected": int(sum(r["connected"] for r in rows)),
        "robot_collision": int(sum(r["robot_collision"] for r in rows)),
        "obstacle_collision": int(sum(r["obstacle_collision"] for r in rows)),
        "funnel_violation": int(sum(bool(v) for v in viol)) if has_funnels else None,
        "diverged": int(sum(r["diverged"] for r in rows)),
    }
    ok = [
        r["connected"]
        and not r["robot_collision"]
        and not r["obstacle_collision"]
        and not (has_funnels and r["funnel_violation"])
        for r in rows
    ]
    out["episodes_ok"] = int(sum(ok))
    out["holds"] = bool(all(ok))
    if has_funnels:
        mz = np.max(np.asarray([r["max_abs_z"] for r in rows], dtype=float), axis=0)
        out["max_abs_z"] = {k: float(v) for k, v in zip(Z_CHANNELS, mz, strict=True)}
    else:
        out["max_abs_z"] = None
    clear = min(r["min_obstacle_clearance"] for r in rows)
    out["min_clearance"] = clear if math.isfinite(clear) else None
    out["min_pair_distance"] = float(min(r["min_pair_distance"] for r in rows))
    for key in ("distance_error_rms", "bearing_error_rms", "torque_variation", "torque_rms"):
        out[key] = _mean([r[key] for r in rows])
    out["peak_torque"] = float(max(r["peak_torque"] for r in rows))
    starts = np.asarray([r["tv_start"] for r in rows], dtype=float)  # (n, F, 2)
    lates = np.asarray([r["tv_late"] for r in rows], dtype=float)
    out["tv_start"] = float(np.mean(starts)) if np.all(np.isfinite(starts)) else math.nan
    out["tv_start_worst_wheel"] = float(np.max(starts)) if np.all(np.isfinite(starts)) else math.nan
    out["tv_late"] = float(np.mean(lates)) if np.all(np.isfinite(lates)) else math.nan
    out["seeds"] = [int(rows[0]["seed"]), int(rows[-1]["seed"])] if rows else []
    return out


__all__ = ["Cell", "LATE_FROM", "START_WINDOW", "reversal_share", "run_cell", "summarize_cell"]
