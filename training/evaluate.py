"""Evaluation of reference controllers and learned policies on a scenario (contract.md).

:func:`evaluate` is a pure function of ``(policy, scenario, episodes, seed)``: episode k
uses episode seed ``seed + k`` for every policy, whatever the batch size, and all
episodes run as one batch through :class:`~formation_env.core.FormationSim` by default
(no Python loop over environments inside a step). Because every episode depends only on
its own seed, batched, one-at-a-time and distributed evaluation give the same
per-episode numbers (``per_episode`` in the result) and so the same summary.

Policies
--------
- ``"ppc"``, ``"ppc-nonadaptive"``, ``"ppc-printed"``, ``"classical"``,
  ``"potential-field"``: the env in ``residual`` mode with that inner-loop controller and
  a zero action, so a reference controller and a learned residual policy run on exactly
  the same machinery.
- ``"zero"``: ``torque`` mode with a zero action (the commanded torque is 0; the applied
  torque is then only the faults' bias).
- a path to a saved stable-baselines3 PPO model (``.zip``), loaded lazily, or to an RLlib
  checkpoint folder written by ``formation train --backend rllib`` (its shared follower
  RLModule, needs the ``ray`` extra; sidecar ``<folder>.json``). Its sidecar
  ``<model>.json`` (see :func:`read_model_metadata`) decides the action mode and the inner
  controller; without a sidecar, ``residual`` + ``ppc`` is assumed. The policy acts on
  per-follower observations with parameter sharing: observations (B * F, obs) -> actions
  (B * F, 2), deterministic.
- an :class:`~formation_env.controller.InnerController` instance (residual mode, zero
  action): for tests and user extensions.

Metrics (per episode, then over episodes; every name pinned in contract.md)
------------------------------------------------------------------------
- ``distance_error_rms`` [m], ``bearing_error_rms`` [rad]: RMS over all followers and
  every physics sub-step of the steady-state window (t > duration / 2 of the *scheduled*
  episode, accumulated by the simulator at the physics rate), then the mean over
  episodes. An episode that terminates early (collision) contributes the part of the
  window it reached; one that ended before the window has no tracking error and is left
  out of these two means (``window_episodes`` counts the episodes that entered it) - it
  is counted in ``collision_episodes`` instead, never hidden.
- ``connectivity_rate``: fraction of episodes in which every tree edge stayed connected
  (d_ij < D) at every simulated physics sub-step.
- ``collision_episodes``: episodes with any robot-robot collision OR obstacle collision
  (clearance < 0); also ``robot_collision_episodes``, ``obstacle_collision_episodes`` and
  ``collision_rate``. ``early_terminations`` counts episodes that ended before the time
  limit.
- ``min_obstacle_clearance`` [m]: minimum over episodes (and followers and sub-steps) of
  distance to obstacle centre - radius - R_m; ``null`` for scenarios without obstacles.
- ``funnel_violation_rate``: fraction of episodes in which the inner controller reported
  any |z| >= 1 (its sticky ``funnel_violation`` flag); ``null`` when the inner loop has no
  funnels (classical, potential field, zero, pure torque-mode policies).
- ``max_abs_z``: per channel (distance, bearing, heading, linear_velocity,
  angular_velocity), the maximum over episodes and followers of the controller's running
  max |z| (when it provides ``diagnostics()``), else ``null``.
- ``torque_rms`` [N m]: RMS of the applied torque (after faults) over both wheels, all
  followers and every simulated physics sub-step, mean over episodes.
- ``torque_variation`` [N m/s]: total variation of the applied torque at the physics rate
  divided by the simulated time, averaged over wheels and followers, mean over episodes.
  It counts every jump of the applied torque between sub-steps, including the steps
  caused by fault onsets and ends (the simulator does not count a jump from rest at the
  episode's first sub-step).
- ``peak_torque`` [N m]: maximum |applied torque| over episodes.
- ``diverged_episodes``: episodes the simulator ended because the closed loop blew up
  numerically (its ``diverged`` flag; e.g. the printed PPC law), or whose state became
  non-finite. They count in ``early_terminations``; a mean that would include a
  non-finite value is written as ``null``, never silently averaged over the rest.
- ``<metric>_ci95 = [lo, hi]``: for means (errors, torques) a percentile bootstrap over
  episodes (2000 resamples, fixed generator seed 0, so the interval is reproducible); for
  rates (connectivity, collision, funnel violation) the Wilson score interval, which
  stays honest at 0 % and 100 %. ``ci_method`` in every result says so.

Non-finite numbers are written to JSON as ``null``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from baselines import CONTROLLERS
from formation_env.config import ACTION_MODES, EnvConfig, to_dict
from formation_env.core import FormationSim
from formation_env.formation import desired
from formation_env.presets import resolve

REFERENCE_POLICIES: tuple[str, ...] = tuple(CONTROLLERS)
"""Policy names that mean: residual mode, that inner controller, zero action (every
controller of :func:`baselines.make_controller`)."""
POLICY_NAMES = (*REFERENCE_POLICIES, "zero")
Z_CHANNELS = ("distance", "bearing", "heading", "linear_velocity", "angular_velocity")
"""Names of the PPC's five normalised errors z1..z5 (eq. (9))."""
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
CI_METHOD = {
    "means": f"percentile bootstrap over episodes ({BOOTSTRAP_RESAMPLES} resamples, "
             f"generator seed {BOOTSTRAP_SEED})",
    "rates": "Wilson score interval",
}
MEAN_METRICS = ("distance_error_rms", "bearing_error_rms", "torque_rms", "torque_variation")
RATE_METRICS = ("connectivity_rate", "collision_rate", "funnel_violation_rate")
SIDECAR_KEYS = ("action_mode", "controller", "controller_overrides", "scenario",
                "scenario_overrides", "vecnormalize", "deterministic")
INTERFACE_PREFIXES = ("action.", "observation.", "sensing.max_obstacles",
                      "sensing.max_neighbors", "sim.env_dt")
"""Sidecar scenario overrides that define a learned policy's interface (action scaling
and saturation, observation layout, policy period) and are therefore imposed on the
evaluated scenario; all other training overrides (episode length, faults, ...) describe
the training task, not the policy, and are ignored (listed in the result)."""


# --------------------------------------------------------------------------- policies
@dataclasses.dataclass
class PolicySpec:
    """How to run one policy.

    Attributes:
        label: name in the results (the policy name or the model path as given).
        action_mode: ``"torque"``, ``"residual"`` or ``"reference"``.
        controller: inner loop for residual mode: None (zero), a baseline name, or an
            InnerController instance.
        controller_overrides: fields of the controller's config (``make_controller``).
        scenario_overrides: dotted config overrides the policy needs (from a sidecar).
        ignored_overrides: sidecar overrides not imposed (training-task settings).
        act: observations (B, F, obs) float32 -> actions (B, F, 2) in [-1, 1]; None means
            the zero action.
    """

    label: str
    action_mode: str
    controller: Any = None
    controller_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    scenario_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    ignored_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    act: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def controller_name(self) -> str | None:
        if self.action_mode == "torque" or self.controller is None:
            return None
        if isinstance(self.controller, str):
            return self.controller
        return type(self.controller).__name__


def sidecar_path(model_path: str | Path) -> Path:
    """``model.zip`` -> ``model.json`` (the metadata written beside a saved model)."""
    p = Path(model_path)
    return p.with_suffix(".json") if p.suffix.lower() == ".zip" else Path(str(p) + ".json")


def read_model_metadata(model_path: str | Path) -> dict[str, Any]:
    """The sidecar of a saved model, with defaults.

    The sidecar ``<model>.json`` (``model.zip`` -> ``model.json``; ``model.zip.json`` is
    accepted too) is a mapping::

        {"action_mode": "residual" | "reference" | "torque",  # default "residual"
         "controller": "ppc" | ... | null,            # inner loop, default "ppc"
         "controller_overrides": {...},               # optional make_controller fields
         "scenario": "default",                       # optional, the training scenario (informational)
         "scenario_overrides": {"action.residual_scale": 0.2, ...},  # optional, dotted or nested
         "vecnormalize": "vecnormalize.pkl",          # optional, relative to the sidecar
         "deterministic": true}                       # optional

    Of ``scenario_overrides`` only the keys that define the policy's interface
    (:data:`INTERFACE_PREFIXES`: ``action.*`` except the mode, ``sensing.max_obstacles``,
    ``sim.env_dt``) are imposed on the evaluated scenario (the caller's own overrides
    still win); the rest describe the training task and are ignored. Unknown keys are
    errors.
    """
    candidates = [sidecar_path(model_path), Path(str(model_path) + ".json")]
    meta: dict[str, Any] = {}
    for c in candidates:
        if c.is_file():
            meta = json.loads(c.read_text())
            if not isinstance(meta, dict):
                raise ValueError(f"{c}: model metadata must be a JSON object")
            unknown = sorted(set(meta) - set(SIDECAR_KEYS))
            if unknown:
                raise ValueError(f"{c}: unknown key(s) {unknown}; allowed: {list(SIDECAR_KEYS)}")
            meta = {**meta, "_path": str(c)}
            break
    out = {"action_mode": "residual", "controller": "ppc", "controller_overrides": {},
           "scenario_overrides": {}, "vecnormalize": None, "deterministic": True, **meta}
    if out["action_mode"] not in ACTION_MODES:
        raise ValueError(f"model metadata action_mode must be one of {ACTION_MODES}; "
                         f"got {out['action_mode']!r}")
    return out


def _load_sb3(path: Path, meta: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    try:
        from stable_baselines3 import PPO
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("evaluating a saved model needs stable-baselines3: "
                          "pip install 'formation-env[train]'") from exc
    model = PPO.load(str(path), device="cpu")
    normalizer = None
    if meta.get("vecnormalize"):
        import pickle

        vn_path = Path(meta["_path"]).parent / meta["vecnormalize"] if "_path" in meta \
            else Path(meta["vecnormalize"])
        with open(vn_path, "rb") as fh:
            normalizer = pickle.load(fh)  # a VecNormalize without its venv
    deterministic = bool(meta.get("deterministic", True))

    def act(obs: np.ndarray) -> np.ndarray:
        b, f, n = obs.shape
        flat = obs.reshape(b * f, n)
        if normalizer is not None:
            flat = normalizer.normalize_obs(flat).astype(np.float32)
        actions, _ = model.predict(flat, deterministic=deterministic)
        return np.clip(np.asarray(actions, dtype=np.float64).reshape(b, f, 2), -1.0, 1.0)

    return act


def _load_rllib(path: Path, meta: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """An RLlib checkpoint folder (``formation train --backend rllib``): its shared
    follower RLModule, (B, F, obs) -> (B, F, 2) (see :mod:`training.rllib_backend`)."""
    from training.rllib_backend import load_policy

    return load_policy(path, deterministic=bool(meta.get("deterministic", True)))


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, val in data.items():
        name = f"{prefix}{key}"
        if isinstance(val, Mapping):
            out.update(_flatten(val, name + "."))
        else:
            out[name] = val
    return out


def split_model_overrides(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(interface overrides imposed at evaluation, training-task overrides ignored), both
    dotted; ``action.mode`` is never taken from here (``action_mode`` decides)."""
    flat = _flatten(overrides)
    keep = {k: v for k, v in flat.items() if k != "action.mode"
            and any(k == p or (p.endswith(".") and k.startswith(p)) for p in INTERFACE_PREFIXES)}
    return keep, {k: v for k, v in flat.items() if k not in keep}


def make_policy(policy: Any, controller_overrides: Mapping[str, Any] | None = None) -> PolicySpec:
    """A policy name, a saved-model path or an InnerController -> :class:`PolicySpec`."""
    ov = dict(controller_overrides or {})
    if isinstance(policy, PolicySpec):
        return policy
    if isinstance(policy, str) and policy in REFERENCE_POLICIES:
        return PolicySpec(label=policy, action_mode="residual", controller=policy,
                          controller_overrides=ov)
    if isinstance(policy, str) and policy == "zero":
        return PolicySpec(label="zero", action_mode="torque")
    if isinstance(policy, (str, Path)) and str(policy).lower().endswith(".json"):
        from training.offset_policy import is_policy_file, offset_actions, read_policy_file

        if not is_policy_file(policy):
            raise ValueError(f"policy file {str(policy)!r} not found or not a constant-offset "
                             "policy (formation calibrate writes them)")
        data = read_policy_file(policy)
        return PolicySpec(label=str(policy), action_mode="reference",
                          controller=data["controller"], controller_overrides=ov,
                          act=offset_actions(float(data["distance"]), float(data["outward"])))
    if isinstance(policy, (str, Path)):
        path = Path(policy)
        rllib = path.is_dir() and (path / "rllib_checkpoint.json").is_file()
        if not rllib and (path.suffix.lower() != ".zip" or not path.is_file()):
            raise ValueError(f"policy must be one of {POLICY_NAMES}, the path of a saved "
                             f"model (.zip) or an RLlib checkpoint folder; got {str(policy)!r}"
                             + ("" if path.suffix.lower() != ".zip" else " (file not found)"))
        meta = read_model_metadata(path)
        interface, ignored = split_model_overrides(meta["scenario_overrides"])
        return PolicySpec(label=str(policy), action_mode=meta["action_mode"],
                          controller=meta["controller"] if meta["action_mode"] != "torque" else None,
                          controller_overrides={**meta["controller_overrides"], **ov},
                          scenario_overrides=interface, ignored_overrides=ignored,
                          act=_load_rllib(path, meta) if rllib else _load_sb3(path, meta))
    if all(hasattr(policy, a) for a in ("reset", "step", "funnel_violation")):
        return PolicySpec(label=type(policy).__name__, action_mode="residual", controller=policy)
    raise ValueError(f"policy must be one of {POLICY_NAMES}, a saved model path (.zip) or an "
                     f"InnerController; got {policy!r}")


def policy_config(spec: PolicySpec, config: EnvConfig,
                  overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """The scenario as this policy runs it: sidecar overrides, the action mode, then the
    caller's overrides."""
    cfg = config
    if spec.scenario_overrides:
        cfg = cfg.replace(**spec.scenario_overrides)
    if cfg.action.mode != spec.action_mode:
        cfg = cfg.replace(**{"action.mode": spec.action_mode})
    if overrides:
        cfg = cfg.replace(**dict(overrides))
        if cfg.action.mode != spec.action_mode:
            raise ValueError(f"overrides set action.mode = {cfg.action.mode!r} but policy "
                             f"{spec.label!r} runs in {spec.action_mode!r} mode")
    return cfg


def _make_sim(spec: PolicySpec, cfg: EnvConfig, batch: int) -> FormationSim:
    if spec.action_mode == "torque" or spec.controller is None:
        return FormationSim(cfg, batch_size=batch, controller=None)
    if isinstance(spec.controller, str) and spec.controller_overrides:
        from baselines import make_controller
        from formation_env.core import controller_context

        built = make_controller(spec.controller, controller_context(cfg),
                                **spec.controller_overrides)
        return FormationSim(cfg, batch_size=batch, controller=built)
    return FormationSim(cfg, batch_size=batch, controller=spec.controller)


# --------------------------------------------------------------------------- episodes
_PER_EPISODE_KEYS = (
    "seed", "duration", "terminated", "robot_collision", "obstacle_collision", "collision",
    "connected", "window_substeps", "distance_error_rms", "bearing_error_rms",
    "min_obstacle_clearance", "torque_rms", "torque_variation", "peak_torque",
    "funnel_violation", "max_abs_z", "diverged",
)


def _episode_row(sim: FormationSim, b: int, seed: int, terminated: bool, violation: Any,
                 max_abs_z: Any) -> dict[str, Any]:
    st = sim.require_state()
    s = st.stats
    f = sim.num_followers
    duration = float(st.time[b])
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
        "seed": int(seed),
        "duration": duration,
        "terminated": bool(terminated),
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
        "funnel_violation": violation,
        "max_abs_z": max_abs_z,
        "diverged": bool(np.asarray(getattr(s, "diverged", np.zeros(sim.batch_size, bool)))[b])
        or not bool(np.all(np.isfinite(st.followers[b]))),
    }


def _has_funnels(sim: FormationSim) -> bool:
    return sim.uses_controller and callable(getattr(sim.controller, "diagnostics", None))


class _Recorder:
    """Time series of batch index 0 at the env-step rate (see :func:`evaluate`)."""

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
        for key in ("distance", "bearing", "distance_error", "bearing_error", "connected",
                    "obstacle_clearance", "fault_effectiveness", "fault_bias",
                    "funnel_violation", "cost", "collision", "obstacle_collision"):
            self._add(key, getattr(out, key)[0])
        self._add("algebraic_connectivity", out.algebraic_connectivity[0])
        self._add("inner_torque", st.inner_torque[0])
        self._add("commanded_torque", st.commanded_torque[0])
        self._add("applied_torque", st.applied_torque[0])
        if _has_funnels(sim):
            diag = getattr(sim.controller, "diagnostics")()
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
            parents=np.asarray(sim.parents), obstacles=np.asarray(st.episode.obstacles[0]),
            comm_range=cfg.sensing.comm_range, collision_radius=cfg.sensing.collision_radius,
            axle_offset=cfg.model.robot.axle_offset, env_dt=cfg.sim.env_dt,
            torque_limit=cfg.action.torque_limit, duration=cfg.sim.duration,
            seed=int(st.episode.seeds[0]), scenario=cfg.name,
            has_funnels=_has_funnels(sim),
        )
        return rec


def run_episodes(spec: PolicySpec, cfg: EnvConfig, seeds: Sequence[int],
                 batch_size: int | None = None, record: bool = False,
                 progress: bool = False) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """Run one episode per seed; per-episode rows (in seed order) and, with ``record``,
    the time series of the first seed's episode.

    Seeds are split into consecutive chunks of ``batch_size`` (default: all in one
    batch). When an episode of a batch ends early, its statistics are taken at that
    moment; the slot is then restarted (its further results are discarded) so that the
    rest of the batch can keep stepping.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("episodes must be >= 1")
    bs = len(seeds) if batch_size is None else int(batch_size)
    if bs < 1:
        raise ValueError(f"batch_size must be >= 1; got {batch_size!r}")
    rows: list[dict[str, Any]] = []
    recording: dict[str, Any] | None = None
    max_steps = cfg.sim.max_steps
    chunks = [seeds[i:i + bs] for i in range(0, len(seeds), bs)]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max_steps * len(chunks), desc=spec.label, unit="step", leave=False,
                   disable=None)
    try:
        for ci, chunk in enumerate(chunks):
            sim = _make_sim(spec, cfg, len(chunk))
            chunk_seeds = np.asarray(chunk, dtype=np.int64)
            obs = sim.reset(chunk_seeds)
            funnels = _has_funnels(sim)
            recorder = _Recorder(sim) if (record and ci == 0) else None
            finished = np.zeros(len(chunk), dtype=bool)
            chunk_rows: list[dict[str, Any] | None] = [None] * len(chunk)
            zero = np.zeros((len(chunk), sim.num_followers, 2))
            step = 0
            while not finished.all():
                action = zero if spec.act is None else spec.act(obs)
                out = sim.step(action)
                step += 1
                if step > max_steps:  # every episode truncates at max_steps at the latest
                    raise RuntimeError(f"episodes did not end within {max_steps} steps")
                if recorder is not None:
                    recorder.add(out)
                done = out.terminated | out.truncated
                new = done & ~finished
                if new.any():
                    diag = getattr(sim.controller, "diagnostics")() if funnels else None
                    for b in map(int, np.flatnonzero(new)):
                        mz = None
                        if diag is not None and "max_abs_z" in diag:
                            mz = np.asarray(diag["max_abs_z"][b]).max(axis=0).tolist()
                        viol = bool(out.funnel_violation[b].any()) if funnels else None
                        chunk_rows[b] = _episode_row(sim, b, chunk[b], bool(out.terminated[b]),
                                                     viol, mz)
                        if b == 0 and recorder is not None:
                            recorder.finished = True
                    finished |= new
                if done.any() and not finished.all():
                    obs = sim.reset(chunk_seeds[done], mask=done)  # discarded re-runs
                else:
                    obs = out.observation
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.update(max_steps - step)
            if recorder is not None:
                recording = recorder.result()
            rows.extend(r for r in chunk_rows if r is not None)
    finally:
        if bar is not None:
            bar.close()
    return rows, recording


# --------------------------------------------------------------------------- summary
def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> list[float]:
    """95 % Wilson score interval of a proportion."""
    if n <= 0:
        return [math.nan, math.nan]
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return [lo, hi]


def bootstrap_interval(values: Sequence[float]) -> list[float]:
    """95 % percentile-bootstrap interval of the mean (finite values only)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if x.size == 0:
        return [math.nan, math.nan]
    if x.size == 1:
        return [float(x[0]), float(x[0])]
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))
    means = x[idx].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return [float(lo), float(hi)]


def _mean(values: Sequence[float], include: Sequence[bool]) -> float:
    """Mean over the included episodes; NaN (JSON null) if any of them is not finite
    (a diverged simulation has no honest finite value) or none is included."""
    x = [float(v) for v, ok in zip(values, include) if ok]
    if not x or not all(math.isfinite(v) for v in x):
        return math.nan
    return float(np.mean(x))


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Metrics of contract.md from per-episode rows (see the module docstring)."""
    n = len(rows)
    col = {k: [r[k] for r in rows] for k in _PER_EPISODE_KEYS}
    out: dict[str, Any] = {}
    in_window = [w > 0 for w in col["window_substeps"]]
    for key in MEAN_METRICS:
        include = in_window if key in ("distance_error_rms", "bearing_error_rms") else [True] * n
        out[key] = _mean(col[key], include)
        vals = [v for v, ok in zip(col[key], include) if ok]
        out[f"{key}_ci95"] = bootstrap_interval(vals) if math.isfinite(out[key]) \
            else [math.nan, math.nan]
    out["window_episodes"] = int(sum(in_window))
    out["diverged_episodes"] = int(sum(col["diverged"]))
    connected = int(sum(col["connected"]))
    collisions = int(sum(col["collision"]))
    out["connectivity_rate"] = connected / n
    out["connectivity_rate_ci95"] = wilson_interval(connected, n)
    out["collision_episodes"] = collisions
    out["robot_collision_episodes"] = int(sum(col["robot_collision"]))
    out["obstacle_collision_episodes"] = int(sum(col["obstacle_collision"]))
    out["collision_rate"] = collisions / n
    out["collision_rate_ci95"] = wilson_interval(collisions, n)
    out["early_terminations"] = int(sum(col["terminated"]))
    out["mean_episode_duration"] = float(np.mean(col["duration"]))
    clear = float(np.min(col["min_obstacle_clearance"]))
    out["min_obstacle_clearance"] = clear if math.isfinite(clear) else None
    if any(v is None for v in col["funnel_violation"]):
        out["funnel_violation_rate"] = None
        out["funnel_violation_rate_ci95"] = None
    else:
        k = int(sum(col["funnel_violation"]))
        out["funnel_violation_rate"] = k / n
        out["funnel_violation_rate_ci95"] = wilson_interval(k, n)
    peaks = np.asarray(col["peak_torque"], dtype=float)
    out["peak_torque"] = float(peaks.max()) if np.all(np.isfinite(peaks)) else math.nan
    if any(v is None for v in col["max_abs_z"]):
        out["max_abs_z"] = None
    else:
        mz = np.max(np.asarray(col["max_abs_z"], dtype=float), axis=0)
        out["max_abs_z"] = {name: float(v) for name, v in zip(Z_CHANNELS, mz)}
    out["ci_method"] = dict(CI_METHOD)
    return out


# --------------------------------------------------------------------------- public API
def evaluate(policy: Any, scenario: Any, episodes: int, seed: int,
             batch_size: int | None = None, record: bool = False,
             overrides: Mapping[str, Any] | None = None,
             controller_overrides: Mapping[str, Any] | None = None,
             progress: bool = False) -> dict[str, Any]:
    """Evaluate ``policy`` on ``scenario`` for ``episodes`` episodes (seeds seed .. seed+K-1).

    Args:
        policy: a name of :data:`POLICY_NAMES`, a saved SB3 model path (.zip), an RLlib
            checkpoint folder, an InnerController, or a :class:`PolicySpec`.
        scenario: preset name, config file path, dict or EnvConfig.
        episodes: K >= 1.
        seed: S >= 0; episode k uses seed S + k.
        batch_size: environments stepped together (default: all K in one batch). The
            results do not depend on it.
        record: also return ``result["record"]``, time series of episode 0 at the env-step
            rate (numpy arrays; see :class:`_Recorder`): ``time`` (T,), ``poses`` (T, N, 3)
            of all robots (0 = root leader), ``velocities``, ``distance``, ``bearing``,
            their errors and desired values (T, F), ``connected``, ``obstacle_clearance``,
            ``fault_effectiveness``/``fault_bias`` (T, F, 2), ``inner_torque``,
            ``commanded_torque``, ``applied_torque`` (T, F, 2) [N m], and with a
            diagnosing controller ``diag_*`` (its diagnostics: ``diag_z``, ``diag_width``,
            ``diag_distance_lower``/``upper``, ``diag_bearing_filtered``,
            ``diag_effectiveness_estimate``, ``diag_bias_estimate``, ...), plus the static
            ``parents``, ``obstacles``, ``comm_range``, ``collision_radius``.
        overrides: dotted scenario overrides, e.g. ``{"sim.duration": 5.0}``.
        controller_overrides: fields of the inner controller's config.
        progress: show a tqdm progress bar (stderr).

    Returns:
        ``{"policy", "scenario", "episodes", "seed", "action_mode", "controller",
        ...metrics..., "per_episode": [...]}`` (+ ``"record"``).
    """
    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1; got {episodes!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
    spec = make_policy(policy, controller_overrides)
    base = resolve(scenario)
    cfg = policy_config(spec, base, overrides)
    seeds = [int(seed) + k for k in range(int(episodes))]
    rows, rec = run_episodes(spec, cfg, seeds, batch_size=batch_size, record=record,
                             progress=progress)
    result: dict[str, Any] = {
        "policy": spec.label,
        "scenario": scenario if isinstance(scenario, str) else cfg.name,
        "episodes": int(episodes),
        "seed": int(seed),
        "action_mode": spec.action_mode,
        "controller": spec.controller_name,
        "controller_overrides": dict(spec.controller_overrides),
        "policy_scenario_overrides": dict(spec.scenario_overrides),
        "ignored_model_overrides": dict(spec.ignored_overrides),
    }
    result.update(summarize(rows))
    result["per_episode"] = rows
    if rec is not None:
        rec["policy"] = spec.label
        result["record"] = rec
    return result


def git_commit(path: str | Path | None = None) -> str | None:
    """HEAD of the git checkout holding ``path`` (this package by default), with
    ``-dirty`` when tracked files are modified; None outside a checkout."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=where, capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def results_document(results: Sequence[Mapping[str, Any]], config: EnvConfig,
                     command: str | None = None) -> dict[str, Any]:
    """The results file: ``{"results", "version", "git_commit", "config", "command"}``
    (``record`` entries dropped; numbers made JSON-safe, non-finite -> null)."""
    from formation_env import __version__

    clean = [{k: v for k, v in r.items() if k != "record"} for r in results]
    doc = {
        "results": clean,
        "version": __version__,
        "git_commit": git_commit(),
        "config": to_dict(config),
        "command": command if command is not None else shlex.join(
            [os.path.basename(sys.argv[0]), *sys.argv[1:]]),
    }
    return jsonable(doc)


def evaluate_many(policies: Sequence[Any], scenario: Any, episodes: int, seed: int,
                  batch_size: int | None = None, record: bool = False,
                  overrides: Mapping[str, Any] | None = None,
                  controller_overrides: Mapping[str, Any] | None = None,
                  progress: bool = False, command: str | None = None
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Evaluate several policies on the same seeds: (results document, raw results with
    records)."""
    raw = [evaluate(p, scenario, episodes, seed, batch_size=batch_size, record=record,
                    overrides=overrides, controller_overrides=controller_overrides,
                    progress=progress) for p in policies]
    cfg = resolve(scenario)
    if overrides:
        cfg = cfg.replace(**dict(overrides))
    return results_document(raw, cfg, command), raw


def jsonable(obj: Any) -> Any:
    """Plain JSON data: numpy -> Python, tuples -> lists, non-finite floats -> None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(doc: Mapping[str, Any], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")
    return path


def save_record(record: Mapping[str, Any], path: str | Path) -> Path:
    """Write a recorded episode to ``.npz`` (arrays and scalars)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in record.items()}
    np.savez_compressed(path, **arrays)
    return path


def load_record(path: str | Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as data:
        return {k: (data[k].item() if data[k].ndim == 0 else data[k]) for k in data.files}


__all__ = ["POLICY_NAMES", "PolicySpec", "evaluate", "evaluate_many", "make_policy",
           "read_model_metadata", "results_document", "run_episodes", "sidecar_path",
           "summarize", "write_json", "save_record", "load_record", "bootstrap_interval",
           "wilson_interval"]
