"""A PRIVILEGED planner: the ceiling of the learning study, never a controller.

It acts in the same interface as a learned reference-shaping policy (``action.mode =
"reference"``: an action (B, F, 2) in [-1, 1] offsets the desired distance and bearing
the PPC inner loop tracks, :mod:`formation_env.reference`) but is allowed to see what no
follower senses: the simulator's whole state (every obstacle, every robot, the leader's
future path, future faults and disturbances, the noise streams). It plans by simulating:
every ``replan_every`` env steps it copies each real episode into the slots of a planning
simulator (:mod:`training.suite.replica`, bit for bit), rolls out M candidate offset sequences
of ``horizon`` env steps there as one batch, scores them and applies the first
``replan_every`` actions of the best. It answers "is this task solvable in this
interface, and how much headroom has learning?"; its results are labelled
:data:`PLANNER_LABEL` and ``"privileged": True``.

**Search (CEM).** Per episode a mean sequence (H, F, 2) (iteration 0: the previous best
plan shifted by ``replan_every`` steps, its last action held; zeros at the start) and a
standard deviation per knot (K = ceil(H / knot_every) knots, ``init_std`` at iteration
0). A sampled candidate is ``clip(mean + std * noise, -1, 1)`` with the noise held over
each knot (``shape = "hold"``) or linearly interpolated between knots (``"linear"``); the
reference lag (time constant, rate limits) smooths either. A share
(``constant_fraction``) of the samples has one noise value over the whole horizon: the
offsets' rate limits (by default 0.05 m/s and 0.1 rad/s) make a large offset a matter of
seconds of sustained command. Iteration 0 also scores the zero sequence (the PPC
itself) and the shifted previous plan, later iterations the best so far, so the chosen
plan is never worse than the PPC *by the planner's own score over the horizon*. The
``elites`` cheapest candidates set the next mean and per-knot std (floored at
``min_std``). ``init_std = min_std = 0`` makes every candidate the zero plan:
then the planner is exactly the PPC. Sampling uses one ``numpy`` Generator per episode,
seeded ``[planner_seed, episode seed]``: results do not depend on the batch.

**Cost** of a candidate: the sum over its rollout's env steps and followers of

    w_slot * slot + w_robot_collision * [robot collision] + w_obstacle_collision *
    [obstacle hit] + w_disconnect * [tree edge lost] + w_clearance * max(0,
    clearance_margin - clearance) + w_proximity * max(0, R_m + proximity_margin - nearest
    robot distance) + w_torque_variation * (the applied torque's total variation over
    the step's sub-steps, both wheels [N m])

plus ``w_action_change * |a_t - a_{t-1}|^2`` (from the action applied last) and
:data:`DIVERGED_COST` if the rollout diverged. ``slot`` [m] is the world-frame distance
to the nominal slot, ``sqrt(e_d^2 + 4 d d_des sin^2(e_psi / 2))`` with d = d_des + e_d
(:func:`formation_env.metrics.slot_error`), the study's headline; the indicators are the
StepOutput's ``collision``, ``obstacle_collision``, ``connected``; clearance [m] is its
``obstacle_clearance``, distances come from its ``poses``, the torque variation from the
planning simulator's episode statistics. Units: metres per follower-step.

The weights follow the study's order: a collision or a lost edge fails an episode
whatever its slot error, so each costs 1000 per follower-step, far above any slot error
(a few m); the torque term (0.01 m per N m: ~0.005 per follower-step for the PPC's
~5 N m/s, ~7 for the 7000 N m/s bursts of overlapping robots) mirrors the study's
``torque_variation``. Measured without it (4 episodes per task), the planner bought
slot error with offset paths that drove the PPC into funnel violations and torque
bursts (obstacle-behind seed 3: 3368 N m/s against the PPC's 10); with 50 per collision
and 0.05 per N m it preferred driving through an obstacle to the chatter of a robot
collision (obstacles-simultaneous: 4 of 4 obstacle hits, 0 robot collisions).

**Defaults** (:class:`PlannerSettings`, :mod:`training.suite.planner_settings`): H = 300 env
steps (15 s at 0.05 s), M = 64, 3 CEM iterations, replanning every 25 steps (1.25 s), knots
of 25 steps. The horizon is long because the interface is slow: at the offsets' rate limits
a 1 m distance offset takes 20 s and the 0.7 rad bearing offset that clears an obstacle
sitting on a slot takes 7 s, so a planner that looks 2-5 s ahead sees a collision only once
it can no longer avoid it (measured on ``obstacles-simultaneous``: H = 40, 100 and 200
steps still collided on seed 0, H = 300 did not). Cost of the defaults: 3 * 300 / 25 = 36
planning steps of batch M per real env step; measured with 4 episodes planned together (256
planning slots) on a shared 2-core machine, 30-50 s of wall time per 30-s episode, ~70 s
per 40-s one (the PPC alone: ~0.1 s).

**Measured** (defaults, validation seeds 0-15, next to the PPC on the same seeds): on
``obstacle-behind`` robot collisions 7 -> 0 of 16 (success 9 -> 13 of 16; the three
failures keep the PPC's slot-error RMS of 1.0-1.15 m, above the 1.0 m bound), slot error
0.692 -> 0.682 m; on ``faults-heavy`` slot error 0.621 -> 0.612 m at twice the torque
variation (5.3 -> 11.2 N m/s); on ``obstacles-simultaneous`` collision episodes 16 -> 13 of
16 (robot 16 -> 5, obstacle 4 -> 10) and the three collision-free episodes keep a
slot-error RMS of 1.35-1.54 m: in this interface that task's success is out of reach of
the ceiling. The cost weights and horizon were chosen on seeds 0-3 of these three tasks.

:func:`evaluate_planner` runs a task's held-out episodes like
:func:`training.evaluation.evaluate.evaluate` and returns a result of the same shape;
``python -m training.suite.planner --task NAME`` runs it from the shell (:func:`main`).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.metrics import slot_error
from formation_env.presets import resolve
from formation_env.tasks import get_task
from training.evaluation.episodes import Recorder, controller_diagnostics, episode_row, has_funnels
from training.evaluation.statistics import summarize
from training.suite.planner_settings import SHAPES, PlannerSettings
from training.suite.replica import Replicator

PLANNER_LABEL = "privileged-planner"
DIVERGED_COST = 1e6
"""Cost of a rollout in which the closed loop diverged (the simulator's ``diverged``)."""


def knot_noise(noise: np.ndarray, horizon: int, knot_every: int, shape: str) -> np.ndarray:
    """Knot values (..., K, F, 2) -> per-step values (..., horizon, F, 2): each knot held
    for ``knot_every`` steps (``"hold"``) or linear from knot to knot (``"linear"``; the
    last knot held)."""
    k = noise.shape[-3]
    if shape == "hold":
        return np.repeat(noise, knot_every, axis=-3)[..., :horizon, :, :]
    pos = np.arange(horizon) / knot_every
    lo = np.minimum(np.floor(pos).astype(np.int64), k - 1)
    hi = np.minimum(lo + 1, k - 1)
    w = (pos - lo)[:, None, None]
    return noise[..., lo, :, :] * (1.0 - w) + noise[..., hi, :, :] * w


class RecedingHorizonPlanner:
    """Plans the reference offsets of every environment of ``sim`` (module docstring).

    Args:
        sim: the real episodes (reference mode, reset; batch B); only read here.
        seeds: (B,) the episode seeds (seed the sampling).
        settings: :class:`PlannerSettings`.

    Attributes:
        replica: the planning simulator of batch B * M (slots b * M .. b * M + M - 1 plan
            episode b).
        plan: (B, H, F, 2) the current best plans; ``last_action`` (B, F, 2) the action
            applied last.
        log: one dict per replan: ``time`` [s], ``best``, ``zero``, ``previous`` and
            ``seed`` (B,) the costs of the chosen, the zero, the shifted previous and the
            seed policy's plan (NaN without one), and
            ``mismatch`` (max |re-scored best - its recorded cost|, 0 when replication is
            exact).
    """

    def __init__(self, sim: FormationSim, seeds: Sequence[int], settings: PlannerSettings) -> None:
        if sim.config.action.mode != "reference":
            raise ValueError("planner: the simulator must run action.mode = 'reference'")
        self.sim, self.settings = sim, settings
        s = settings
        self.b, self.f = sim.batch_size, sim.num_followers
        self.seeds = np.asarray(seeds, dtype=np.int64).reshape(self.b)
        self.replica = Replicator(sim, self.b * s.candidates)
        self.owner = np.repeat(np.arange(self.b), s.candidates)
        self.knots = -(-s.horizon // s.knot_every)
        self.rngs = [np.random.default_rng([s.planner_seed, int(x)]) for x in self.seeds]
        self.seed_plan = None  # (H, F, 2) the seed policy's constant offset, or None
        if s.seed_policy:
            from training.evaluation.offset_policy import read_policy_file, start_pairs

            pairs = np.asarray(start_pairs(read_policy_file(s.seed_policy), sim.config))
            self.seed_plan = np.broadcast_to(pairs, (s.horizon, self.f, 2)).copy()
        self.plan = np.zeros((self.b, s.horizon, self.f, 2))
        self.last_action = np.zeros((self.b, self.f, 2))
        self.pending = 0  # actions of the current plan already applied
        self.fresh = True  # no plan yet
        self.log: list[dict[str, Any]] = []

    def restart(self, b: int, seed: int) -> None:
        """Episode ``b`` was restarted with ``seed`` (a discarded re-run after an early end):
        its plan, last action and generator start afresh."""
        self.seeds[b] = seed
        self.rngs[b] = np.random.default_rng([self.settings.planner_seed, int(seed)])
        self.plan[b] = 0.0 if self.seed_plan is None else self.seed_plan
        self.last_action[b] = 0.0

    def act(self) -> np.ndarray:
        """The action (B, F, 2) for the next real env step (replanning when due)."""
        if self.fresh or self.pending >= self.settings.replan_every:
            self.replan()
        a = self.plan[:, self.pending].copy()
        self.pending += 1
        self.last_action = a
        return a

    def shifted(self) -> np.ndarray:
        """(B, H, F, 2) the current plans shifted by the steps applied, the last held
        (before the first plan: the seed policy's offset, else zeros)."""
        if self.fresh:
            if self.seed_plan is not None:
                return np.broadcast_to(self.seed_plan, self.plan.shape).copy()
            return np.zeros_like(self.plan)
        k = self.pending
        tail = np.repeat(self.plan[:, -1:], k, axis=1)
        return np.concatenate([self.plan[:, k:], tail], axis=1)

    def rollout(self, snapshot: Any, seqs: np.ndarray) -> np.ndarray:
        """Costs (B, M) of sequences (B, M, h, F, 2), rolled out from ``snapshot``."""
        s = self.settings
        rep = self.replica
        rep.restore(snapshot)
        sim = rep.sim
        n, h = self.b * s.candidates, seqs.shape[2]
        flat = seqs.reshape(n, h, self.f, 2)
        cost = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        radius = sim.config.sensing.collision_radius
        variation = sim.require_state().stats.torque_variation.sum(axis=2)  # (n, F) [N m]
        for t in range(h):  # a rollout that ended stays where it is (not stepped)
            out = sim.step(np.ascontiguousarray(flat[:, t]), active=None if alive.all() else alive)
            now = sim.require_state().stats.torque_variation.sum(axis=2)
            c = self.step_cost(out, radius, now - variation)
            variation = now
            cost += np.where(alive, c, 0.0)
            ended = out.terminated | out.truncated
            cost += np.where(alive & out.diverged, DIVERGED_COST, 0.0)
            alive &= ~ended
        prev = np.concatenate([self.last_action[self.owner][:, None], flat[:, :-1]], axis=1)
        cost += s.w_action_change * ((flat - prev) ** 2).sum(axis=(1, 2, 3))
        return cost.reshape(self.b, s.candidates)

    def step_cost(self, out: Any, radius: float, torque_change: np.ndarray) -> np.ndarray:
        """One env step's cost (n,) of every slot from its StepOutput, the collision radius
        R_m [m] and the step's torque variation (n, F) [N m] (module docstring)."""
        s = self.settings
        slot = slot_error(out.distance, out.distance - out.distance_error, out.bearing_error)
        c = s.w_slot * slot.sum(axis=1)
        c = c + s.w_robot_collision * out.collision.sum(axis=1)
        c = c + s.w_obstacle_collision * out.obstacle_collision.sum(axis=1)
        c = c + s.w_disconnect * (~out.connected).sum(axis=1)
        if s.w_clearance > 0.0:
            short = np.maximum(s.clearance_margin - out.obstacle_clearance, 0.0)
            c = c + s.w_clearance * short.sum(axis=1)
        if s.w_proximity > 0.0 and out.poses is not None:
            xy = out.poses[..., :2]
            gap = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
            n_rob = gap.shape[1]
            gap[:, np.arange(n_rob), np.arange(n_rob)] = np.inf
            near = gap[:, 1:].min(axis=2)  # (n, F) nearest robot of each follower [m]
            c = c + s.w_proximity * np.maximum(radius + s.proximity_margin - near, 0.0).sum(1)
        if s.w_torque_variation > 0.0:
            c = c + s.w_torque_variation * torque_change.sum(axis=1)
        return np.where(np.isfinite(c), c, DIVERGED_COST)

    def replan(self) -> None:
        """Choose new plans for every episode by CEM in the planning simulator."""
        s = self.settings
        st = self.sim.require_state()
        remaining = int(self.sim.config.sim.max_steps - st.steps.min())
        h = max(1, min(s.horizon, remaining))
        snapshot = self.replica.snapshot(self.owner)
        mean = self.shifted()
        std = np.full((self.b, self.knots, self.f, 2), s.init_std)
        best = mean.copy()
        best_cost = np.full(self.b, np.inf)
        zero_cost = prev_cost = seed_cost = np.full(self.b, np.nan)
        mismatch = 0.0
        for it in range(s.iterations):
            seeded = it == 0 and self.seed_plan is not None
            special = (3 if seeded else 2) if it == 0 else 1
            noise = np.stack(
                [
                    rng.standard_normal((s.candidates - special, self.knots, self.f, 2))
                    for rng in self.rngs
                ]
            )
            n_const = int(round(s.constant_fraction * noise.shape[1]))
            noise[:, :n_const] = noise[:, :n_const, :1]  # one value over the horizon
            steps = knot_noise(noise * std[:, None], s.horizon, s.knot_every, s.shape)
            seqs = np.clip(mean[:, None] + steps, -1.0, 1.0)
            lead = [np.zeros_like(mean), mean] if it == 0 else [best]
            if seeded:
                assert self.seed_plan is not None  # (seeded says so; for the type checker)
                lead.append(np.broadcast_to(self.seed_plan, mean.shape))
            seqs = np.concatenate([x[:, None] for x in lead] + [seqs], axis=1)
            costs = self.rollout(snapshot, seqs[:, :, :h])
            if it == 0:
                zero_cost, prev_cost = costs[:, 0].copy(), costs[:, 1].copy()
                if seeded:
                    seed_cost = costs[:, 2].copy()
            else:
                mismatch = max(mismatch, float(np.max(np.abs(costs[:, 0] - best_cost))))
            pick = np.argmin(costs, axis=1)
            rows = np.arange(self.b)
            better = costs[rows, pick] < best_cost
            best[better] = seqs[rows, pick][better]
            best_cost = np.where(better, costs[rows, pick], best_cost)
            order = np.argsort(costs, axis=1, kind="stable")[:, : s.elites]
            elite = np.take_along_axis(seqs, order[:, :, None, None, None], axis=1)
            mean = elite.mean(axis=1)
            spread = elite.std(axis=1)  # (B, H, F, 2) -> per knot
            pad = self.knots * s.knot_every - s.horizon
            spread = np.concatenate([spread, np.repeat(spread[:, -1:], pad, axis=1)], axis=1)
            std = np.maximum(
                spread.reshape(self.b, self.knots, s.knot_every, self.f, 2).mean(axis=2), s.min_std
            )
        self.plan = best
        self.pending = 0
        self.fresh = False
        self.log.append(
            {
                "time": float(st.time.min()),
                "best": best_cost,
                "zero": zero_cost,
                "previous": prev_cost,
                "seed": seed_cost,
                "mismatch": mismatch,
            }
        )


def _config(task: Any, overrides: Mapping[str, Any] | None) -> tuple[EnvConfig, str, Any]:
    """(the scenario in reference mode, its label, the task or None)."""
    if isinstance(task, str):
        try:
            t = get_task(task)
        except ValueError:
            t = None
        if t is not None:
            cfg = t.config(**dict(overrides or {}))
            return cfg.replace(**{"action.mode": "reference"}), t.name, t
    cfg = resolve(task)
    if overrides:
        cfg = cfg.replace(**dict(overrides))
    return (
        cfg.replace(**{"action.mode": "reference"}),
        task if isinstance(task, str) else cfg.name,
        None,
    )


def run_planned_episodes(
    cfg: EnvConfig, seeds: Sequence[int], settings: PlannerSettings, record: bool = False
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], Any]:
    """One batch of planned episodes (all of ``seeds`` together): their rows
    (:func:`training.evaluation.episodes.episode_row`, seed order), per-episode planner diagnostics
    and, with ``record``, the recording of the first
    (:class:`training.evaluation.episodes.Recorder`)."""
    seeds = [int(x) for x in seeds]
    sim = FormationSim(cfg, batch_size=len(seeds), controller=settings.controller)
    sim.reset(np.asarray(seeds, dtype=np.int64))
    planner = RecedingHorizonPlanner(sim, seeds, settings)
    funnels = has_funnels(sim)
    recorder = Recorder(sim) if record else None
    rows: list[dict[str, Any] | None] = [None] * len(seeds)
    finished = np.zeros(len(seeds), dtype=bool)
    for _ in range(cfg.sim.max_steps):
        out = sim.step(planner.act())
        if recorder is not None:
            recorder.add(out)
        done = out.terminated | out.truncated
        new = done & ~finished
        diag = controller_diagnostics(sim) if funnels and new.any() else None
        for b in map(int, np.flatnonzero(new)):
            mz = None
            if diag is not None and "max_abs_z" in diag:
                mz = np.asarray(diag["max_abs_z"][b]).max(axis=0).tolist()
            viol = bool(out.funnel_violation[b].any()) if funnels else None
            rows[b] = episode_row(sim, b, seeds[b], bool(out.terminated[b]), viol, mz)
            if b == 0 and recorder is not None:
                recorder.finished = True
        finished |= new
        if finished.all():
            break
        if done.any():  # an episode ended early: re-run it, discarded, so the batch steps
            sim.reset(np.asarray(seeds, dtype=np.int64)[done], mask=done)
            for b in map(int, np.flatnonzero(done)):
                planner.restart(b, seeds[b])
    if not finished.all():
        raise RuntimeError(f"planned episodes did not end within {cfg.sim.max_steps} steps")
    diagnostics = []
    for b, seed in enumerate(seeds):
        best = np.array([e["best"][b] for e in planner.log])
        zero = np.array([e["zero"][b] for e in planner.log])
        diagnostics.append(
            {
                "seed": seed,
                "replans": len(planner.log),
                "improved_replans": int(np.sum(best < zero)),
                "mean_best_cost": float(best.mean()),
                "mean_zero_cost": float(zero.mean()),
                "never_above_zero": bool(np.all(best <= zero)),
                "max_rescore_mismatch": float(max(e["mismatch"] for e in planner.log)),
            }
        )
    return (
        [r for r in rows if r is not None],
        diagnostics,
        recorder.result() if recorder is not None else None,
    )


def evaluate_planner(
    task: Any,
    episodes: int | None = None,
    seed: int | None = None,
    batch_size: int = 4,
    overrides: Mapping[str, Any] | None = None,
    record: bool = False,
    progress: bool = False,
    **settings: Any,
) -> dict[str, Any]:
    """Evaluate the privileged planner on a task (or a scenario) like
    :func:`training.evaluation.evaluate.evaluate`: episode k uses seed ``seed + k``.

    Args:
        task: a task name (:mod:`formation_env.tasks`: its scenario, judged settings and
            held-out seeds), or a preset name, config file, dict or EnvConfig.
        episodes: K (default: the task's); seed: S (default: the task's; 0 otherwise).
        batch_size: real episodes planned together (each with its own M slots of the
            planning simulator; results do not depend on it).
        overrides: dotted scenario overrides; the action mode is always ``reference``.
        record: also return ``result["record"]``, the time series of episode 0.
        progress: a line per batch on stderr.
        **settings: fields of :class:`PlannerSettings` (e.g. ``horizon=40``).

    Returns:
        ``{"policy": "privileged-planner", "privileged": True, "scenario", "task",
        "episodes", "seed", "action_mode": "reference", "controller", "planner": settings,
        "wall_time_s", "wall_time_per_episode_s", ...summary (training.evaluation.statistics
        .summarize)..., "per_episode": rows, "planner_diagnostics": per episode}``.
    """
    rung_overrides: dict[str, Any] = {}
    if settings.get("seed_policy"):
        from training.evaluation.offset_policy import read_policy_file

        rung = read_policy_file(settings["seed_policy"])
        if rung["controller"] != settings.get("controller", "ppc"):
            raise ValueError(
                f"planner: seed_policy {settings['seed_policy']} runs controller "
                f"{rung['controller']!r}, the planner "
                f"{settings.get('controller', 'ppc')!r}"
            )
        rung_overrides = dict(rung["scenario_overrides"])
    cfg, label, t = _config(task, {**rung_overrides, **dict(overrides or {})})
    if episodes is None:
        episodes = t.episodes if t is not None else 1
    if seed is None:
        seed = t.seed if t is not None else 0
    k, s0 = int(episodes), int(seed)
    if k < 1:
        raise ValueError(f"episodes must be an integer >= 1; got {episodes!r}")
    if s0 < 0:
        raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1; got {batch_size!r}")
    conf = PlannerSettings(**settings)
    seeds = [s0 + i for i in range(k)]
    rows: list[dict[str, Any]] = []
    diagnostics: list[dict[str, Any]] = []
    recording = None
    start = time.perf_counter()
    for i in range(0, k, batch_size):
        chunk = seeds[i : i + batch_size]
        t0 = time.perf_counter()
        chunk_rows, chunk_diag, rec = run_planned_episodes(cfg, chunk, conf, record and i == 0)
        rows.extend(chunk_rows)
        diagnostics.extend(chunk_diag)
        recording = rec if rec is not None else recording
        if progress:
            print(
                f"[planner] {label}: seeds {chunk[0]}..{chunk[-1]} in "
                f"{time.perf_counter() - t0:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    wall = time.perf_counter() - start
    result: dict[str, Any] = {
        "policy": PLANNER_LABEL,
        "privileged": True,
        "scenario": label,
        "task": t.name if t is not None else None,
        "episodes": k,
        "seed": s0,
        "action_mode": "reference",
        "controller": conf.controller,
        "controller_overrides": {},
        "policy_scenario_overrides": rung_overrides,
        "ignored_model_overrides": {},
        "planner": conf.to_dict(),
        "batch_size": batch_size,
        "wall_time_s": wall,
        "wall_time_per_episode_s": wall / k,
    }
    result.update(summarize(rows))
    result["per_episode"] = rows
    result["planner_diagnostics"] = diagnostics
    if recording is not None:
        recording["policy"] = PLANNER_LABEL
        result["record"] = recording
    return result


def _setting(text: str) -> tuple[str, Any]:
    """``name=value`` of a :class:`PlannerSettings` field, the value parsed as its type."""
    name, sep, value = text.partition("=")
    types_ = {f.name: f.type for f in dataclasses.fields(PlannerSettings)}
    if not sep or name not in types_:
        raise ValueError(f"--set needs name=value with name one of {sorted(types_)}; got {text!r}")
    kind = str(types_[name])
    try:
        return name, int(value) if kind == "int" else float(value) if kind == "float" else value
    except ValueError:
        raise ValueError(
            f"--set {name} must be a{'n integer' if kind == 'int' else ' number'}; got {value!r}"
        ) from None


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.suite.planner --task NAME [--episodes K] [--seed S] [--set
    horizon=300 ...] [--out results.json]``: evaluate the planner, print the headline,
    write the results document (:func:`training.evaluation.results.results_document`)."""
    import argparse

    from training.evaluation.results import results_document

    p = argparse.ArgumentParser(
        prog="python -m training.suite.planner", description=__doc__.splitlines()[0]
    )
    p.add_argument("--task", required=True, help="task name (formation_env.tasks)")
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE", help="a PlannerSettings field"
    )
    p.add_argument("--out", default=None, help="results JSON path")
    args = p.parse_args(argv)
    from formation_env.tasks import TASKS

    if args.task not in TASKS:
        p.error(f"--task must be one of {tuple(TASKS)}; got {args.task!r}")
    if (
        (args.episodes is not None and args.episodes < 1)
        or args.batch_size < 1
        or (args.seed is not None and args.seed < 0)
    ):
        p.error("--episodes and --batch-size must be >= 1, --seed >= 0")
    if args.out:
        try:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            p.error(f"--out {args.out}: cannot create its folder ({e})")
    try:
        settings = dict(_setting(x) for x in args.set)
    except ValueError as e:
        p.error(str(e))
    res = evaluate_planner(
        args.task, args.episodes, args.seed, batch_size=args.batch_size, progress=True, **settings
    )
    head = (
        "success_rate",
        "slot_error_rms",
        "robot_collision_episodes",
        "obstacle_collision_episodes",
        "connectivity_rate",
        "distance_error_rms",
        "bearing_error_rms",
        "torque_variation",
        "wall_time_per_episode_s",
    )
    for key in head:
        print(f"{key:28s} {res[key]}")
    if args.out:
        from training.common.jsonio import write_json

        write_json(results_document([res], _config(args.task, None)[0]), args.out)
    return 0


__all__ = [
    "DIVERGED_COST",
    "PLANNER_LABEL",
    "SHAPES",
    "PlannerSettings",
    "RecedingHorizonPlanner",
    "evaluate_planner",
    "knot_noise",
    "main",
    "run_planned_episodes",
]


if __name__ == "__main__":
    raise SystemExit(main())
