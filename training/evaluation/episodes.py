"""Running episodes: one per seed, batched, with one row of metrics per episode.

:func:`run_episodes` steps every episode of a chunk of seeds as one batch of
:class:`~formation_env.core.FormationSim` and takes each episode's row
(:func:`per_episode_keys`) the moment it ends; the metrics of a row are those of
:func:`formation_env.metrics.episode_metrics` plus the seed, how the episode ended and
what the inner controller reports about its funnels, one for each row of the metrics table
:data:`formation_env.metric_table.METRICS` (:func:`ordered_row` refuses any other).
:class:`Recorder` keeps the time series of the first seed's episode for the figures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.config import EnvConfig
from formation_env.core import FormationSim
from formation_env.formation import desired
from formation_env.metric_table import metric_names
from formation_env.metrics import episode_metrics
from training.evaluation.policies import PolicySpec, make_sim

ROW_KEYS = ("seed",)
"""The keys of a per-episode row that are no metric (they come first)."""


def per_episode_keys() -> tuple[str, ...]:
    """The keys of a per-episode row, in the order they are written: :data:`ROW_KEYS`, then
    every row of :data:`formation_env.metric_table.METRICS` (read now)."""
    return (*ROW_KEYS, *metric_names())


PER_EPISODE_KEYS = per_episode_keys()
"""The keys of a per-episode row, in the order they are written (:func:`per_episode_keys`)."""


def ordered_row(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` in the order of :func:`per_episode_keys`; ValueError naming every value of it
    that the metrics table does not know, or every row of the table that it lacks."""
    keys = per_episode_keys()
    unknown = [k for k in row if k not in keys]
    if unknown:
        raise ValueError(
            f"per-episode value(s) {', '.join(unknown)} without a row in the metrics table "
            "formation_env.metric_table.METRICS: add one for each (unit, description, how it "
            "is aggregated and printed)"
        )
    missing = [k for k in keys if k not in row]
    if missing:
        runner = (*ROW_KEYS, *metric_names("runner"))
        by = {k: "the episode runner, training.evaluation.episodes.episode_row" for k in runner}
        named = [
            f"{k} (computed by {by.get(k, 'formation_env.metrics.episode_metrics')})"
            for k in missing
        ]
        raise ValueError(
            f"metrics table row(s) without a value in the episode's row: {'; '.join(named)}"
        )
    return {key: row[key] for key in keys}


def episode_row(
    sim: FormationSim, b: int, seed: int, terminated: bool, violation: Any, max_abs_z: Any
) -> dict[str, Any]:
    """The row of environment ``b``'s episode that just ended (keys :func:`per_episode_keys`;
    ValueError naming any key that :func:`formation_env.metrics.episode_metrics` or this
    runner produces without a row in the metrics table, or a row that neither produces)."""
    st = sim.require_state()
    row = {
        **episode_metrics(st.stats, st.time, st.followers, b, sim.config.success.slot_error),
        "seed": int(seed),
        "terminated": bool(terminated),
        "funnel_violation": violation,
        "max_abs_z": max_abs_z,
    }
    return ordered_row(row)


def has_funnels(sim: FormationSim) -> bool:
    """Whether the inner controller reports diagnostics (the PPC family's funnels)."""
    return sim.uses_controller and callable(getattr(sim.controller, "diagnostics", None))


def controller_diagnostics(sim: FormationSim) -> dict[str, Any]:
    """The inner controller's ``diagnostics()``; only where :func:`has_funnels` holds (the
    :class:`~formation_env.controller.InnerController` protocol does not declare it)."""
    controller: Any = sim.controller
    return controller.diagnostics()


class Recorder:
    """Time series of batch index 0 at the env-step rate (see
    :func:`training.evaluation.evaluate.evaluate`)."""

    def __init__(self, sim: FormationSim) -> None:
        self.sim = sim
        self.rows: dict[str, list[np.ndarray]] = {}
        self.finished = False

    def _add(self, key: str, value: Any) -> None:
        self.rows.setdefault(key, []).append(np.array(value, dtype=float, copy=True))

    def add(self, out: Any) -> None:
        if self.finished:
            return
        sim, st = self.sim, self.sim.require_state()
        poses, vel = sim.robot_arrays()
        t = st.time[:1]
        d_des, p_des, _, _ = desired(sim.config.formation, t)
        self._add("time", t[0])
        self._add("poses", poses[0])
        self._add("velocities", vel[0])
        self._add("desired_distance", d_des[0])
        self._add("desired_bearing", p_des[0])
        for key in (
            "distance",
            "bearing",
            "distance_error",
            "bearing_error",
            "connected",
            "obstacle_clearance",
            "fault_effectiveness",
            "fault_bias",
            "funnel_violation",
            "cost",
            "collision",
            "obstacle_collision",
        ):
            self._add(key, getattr(out, key)[0])
        self._add("algebraic_connectivity", out.algebraic_connectivity[0])
        self._add("inner_torque", st.inner_torque[0])
        self._add("commanded_torque", st.commanded_torque[0])
        self._add("applied_torque", st.applied_torque[0])
        if has_funnels(sim):
            diag = controller_diagnostics(sim)
            for key, val in diag.items():
                arr = np.asarray(val)
                if arr.ndim >= 1 and arr.shape[0] == sim.batch_size:
                    self._add(f"diag_{key}", arr[0])

    def result(self) -> dict[str, Any]:
        sim = self.sim
        st = sim.require_state()
        cfg = sim.config
        rec: dict[str, Any] = {k: np.stack(v) for k, v in self.rows.items()}
        rec.update(
            parents=np.asarray(sim.parents),
            obstacles=np.asarray(st.episode.obstacles[0]),
            comm_range=cfg.sensing.comm_range,
            collision_radius=cfg.sensing.collision_radius,
            axle_offset=cfg.model.robot.axle_offset,
            env_dt=cfg.sim.env_dt,
            torque_limit=cfg.action.torque_limit,
            duration=cfg.sim.duration,
            seed=int(st.episode.seeds[0]),
            scenario=cfg.name,
            has_funnels=has_funnels(sim),
        )
        return rec


def _finished_rows(
    sim: FormationSim, out: Any, new: np.ndarray, chunk: Sequence[int], funnels: bool
) -> dict[int, dict[str, Any]]:
    """Rows of the episodes of ``chunk`` that ended at this step (``new``), by batch index."""
    diag = controller_diagnostics(sim) if funnels else None
    rows = {}
    for b in map(int, np.flatnonzero(new)):
        mz = None
        if diag is not None and "max_abs_z" in diag:
            mz = np.asarray(diag["max_abs_z"][b]).max(axis=0).tolist()
        viol = bool(out.funnel_violation[b].any()) if funnels else None
        rows[b] = episode_row(sim, b, chunk[b], bool(out.terminated[b]), viol, mz)
    return rows


def _run_chunk(
    spec: PolicySpec, cfg: EnvConfig, chunk: Sequence[int], record: bool, bar: Any
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """The episodes of one batch of seeds: their rows (seed order) and the recording of
    the first one (with ``record``)."""
    max_steps = cfg.sim.max_steps
    sim = make_sim(spec, cfg, len(chunk))
    chunk_seeds = np.asarray(chunk, dtype=np.int64)
    obs = sim.reset(chunk_seeds)
    funnels = has_funnels(sim)
    recorder = Recorder(sim) if record else None
    finished = np.zeros(len(chunk), dtype=bool)
    chunk_rows: list[dict[str, Any] | None] = [None] * len(chunk)
    zero = np.zeros((len(chunk), sim.num_followers, 2))
    step = 0
    while not finished.all():
        action = zero if spec.act is None else spec.act(obs)
        out = sim.step(action, active=~finished if finished.any() else None)
        step += 1
        if step > max_steps:  # every episode truncates at max_steps at the latest
            raise RuntimeError(f"episodes did not end within {max_steps} steps")
        if recorder is not None:
            recorder.add(out)
        done = out.terminated | out.truncated
        new = done & ~finished
        if new.any():
            for b, row in _finished_rows(sim, out, new, chunk, funnels).items():
                chunk_rows[b] = row
                if b == 0 and recorder is not None:
                    recorder.finished = True
            finished |= new
        obs = out.observation  # a finished slot keeps its last one (its action is ignored)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.update(max_steps - step)
    rows = [r for r in chunk_rows if r is not None]
    return rows, recorder.result() if recorder is not None else None


def run_episodes(
    spec: PolicySpec,
    cfg: EnvConfig,
    seeds: Sequence[int],
    batch_size: int | None = None,
    record: bool = False,
    progress: bool = False,
) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Run one episode per seed; per-episode rows (in seed order) and, with ``record``,
    the time series of the first seed's episode.

    Seeds are split into consecutive chunks of ``batch_size`` (default: all in one
    batch). When an episode of a batch ends early, its statistics are taken at that
    moment; the slot then stays as it is while the rest of the batch steps on
    (``FormationSim.step(..., active=)``: a finished slot is not advanced).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("episodes must be >= 1")
    bs = len(seeds) if batch_size is None else int(batch_size)
    if bs < 1:
        raise ValueError(f"batch_size must be >= 1; got {batch_size!r}")
    rows: list[dict[str, Any]] = []
    recording: dict[str, Any] | None = None
    chunks = [seeds[i : i + bs] for i in range(0, len(seeds), bs)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=cfg.sim.max_steps * len(chunks),
            desc=spec.label,
            unit="step",
            leave=False,
            disable=None,
        )
    try:
        for ci, chunk in enumerate(chunks):
            chunk_rows, rec = _run_chunk(spec, cfg, chunk, record and ci == 0, bar)
            if rec is not None:
                recording = rec
            rows.extend(chunk_rows)
    finally:
        if bar is not None:
            bar.close()
    return rows, recording


__all__ = [
    "PER_EPISODE_KEYS",
    "ROW_KEYS",
    "Recorder",
    "episode_row",
    "has_funnels",
    "ordered_row",
    "per_episode_keys",
    "run_episodes",
]
