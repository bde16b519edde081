"""``formation bench [--quick] [--json FILE] [--doc FILE]``: the performance benchmarks.

Every number is measured in the same run on the same machine, so compare ratios within
one run (the absolute rates move with machine load; the load average is recorded).
Sections (``--only`` picks some):

``compile``   cold start of the numba kernels up to a first PPC env step (empty cache, in a
              subprocess) and warm load.
``single``    one PettingZoo env, default scenario, PPC inner loop (controller=None when
              ``baselines`` is not importable, and the report says so): simulated seconds
              per wall second and env steps/s.
``batched``   the batched core: robot-sub-steps/s (physics + controller) against batch size
              and followers (3, 16), the compiled and the numpy path, the physics alone,
              beside a bare numpy RK4 kernel of the same 5-state model.
``profile``   where the time of FormationSim.step goes: each compiled piece (sensing,
              PPC, physics, observation) timed alone per env step, beside the whole step
              tick by tick and fused; batch 1, the PPO default (64 x 3) and a large batch.
``scaling``   cost per robot-sub-step against followers (3 .. 64) and obstacles (0 .. 64).
``float32``   the bare kernel in float32 against float64: speed and trajectory error.
``sb3``       the SB3 vec env (steps/s) and the share of PPO training wall time in the env.
``memory``    peak RSS over a long batched run (10^6 env steps; 10^5 with --quick), in a
              subprocess so earlier sections do not count.
``render``, ``figures``, ``reset``, ``vmas``: the scripts ``benchmarks/render_bench.py``
              (rgb_array frames/s), ``figures_bench.py`` (the demo's figures and GIF),
              ``reset_bench.py`` (resets per preset) and ``vmas_compare.py`` (beside VMAS,
              only with the optional vmas extra), run from a source tree.

``--doc docs/performance.md`` rewrites the block between ``<!-- bench:begin -->`` and
``<!-- bench:end -->`` with the tables of this run.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import gc
import importlib
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

SECTIONS = ("compile", "single", "batched", "profile", "scaling", "float32", "sb3", "vmas",
            "memory", "render", "figures", "reset")
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"

# Targets of the performance issue (2-core CPU machine).
TARGET_BATCHED = 5e6  # robot-sub-steps/s, physics + PPC, large batch
TARGET_BARE_RATIO = 0.5  # physics + PPC >= half the bare numpy kernel rate
TARGET_REALTIME = 100.0  # single default episode, PPC at its default rate
TARGET_ENV_SHARE = 0.20  # of PPO training wall time


# --------------------------------------------------------------------------- helpers
def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _load() -> float:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:  # pragma: no cover
        return float("nan")


def _version(module: str) -> str | None:
    try:
        from importlib.metadata import version

        return version(module)
    except Exception:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except Exception:
        return None


def machine_info() -> dict[str, Any]:
    """Machine, interpreter and package versions."""
    import formation_env

    return {
        "cpu": _cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
        "python": platform.python_version(), "formation_env": formation_env.__version__,
        "git_commit": _git_commit(),
        "packages": {name: _version(name) for name in (
            "numpy", "numba", "torch", "stable-baselines3", "gymnasium", "pettingzoo", "vmas")},
        "kernel_threads": _kernel_threads(), "load_average_start": _load(),
    }


def _kernel_threads() -> int | None:
    from formation_env.compiled import jit

    return jit.THREADS if jit.AVAILABLE else None


def _ppc_available() -> bool:
    try:
        import baselines.ppc  # noqa: F401
    except Exception:
        return False
    return True


def _has_fast() -> bool:
    from formation_env.compiled import jit

    return jit.AVAILABLE


def _make_sim(cfg: Any, batch: int, controller: Any, fast: bool | None) -> Any:
    """FormationSim on the compiled (fast=True) or numpy (False) path; None = default."""
    from formation_env.core import FormationSim

    if fast is None:
        return FormationSim(cfg, batch_size=batch, controller=controller)
    return FormationSim(cfg, batch_size=batch, controller=controller, fast=fast)


def _paths() -> list[tuple[str, bool | None]]:
    """(label, fast flag) of the paths to measure."""
    if _has_fast():
        return [("fast", True), ("numpy", False)]
    return [("numpy", None)]


@contextlib.contextmanager
def _gc_off(collect: bool = True) -> Iterator[None]:
    if collect:
        gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def _run_steps(sim: Any, steps: int, seed0: int = 10_000, collect: bool = True) -> float:
    """Wall time of ``steps`` env steps of ``sim`` with zero actions (done environments are
    reset in between; resets are included, as in training)."""
    action = np.zeros((sim.batch_size, sim.num_followers, 2))
    next_seed = seed0
    with _gc_off(collect):
        t0 = time.perf_counter()
        for _ in range(steps):
            done = sim.state.done
            if done.any():
                n = int(done.sum())
                sim.reset(np.arange(next_seed, next_seed + n), mask=done.copy())
                next_seed += n
            sim.step(action)
        return time.perf_counter() - t0


def _measure(sim: Any, min_time: float, min_steps: int = 2) -> tuple[int, float]:
    """(env steps, wall time) of stepping ``sim`` until at least ``min_time`` seconds and
    ``min_steps`` steps have passed (growing chunks, so the clock is read rarely)."""
    steps, wall, chunk = 0, 0.0, 1
    while wall < min_time or steps < min_steps:
        wall += _run_steps(sim, chunk, seed0=10_000 + steps * sim.batch_size)
        steps += chunk
        chunk = min(2 * chunk, 64)
    return steps, wall


# --------------------------------------------------------------------------- compile
_COMPILE_CHILD = """
import json, time
import numpy as np
t0 = time.perf_counter()
from formation_env.compiled import jit
from formation_env.core import FormationSim
from formation_env.presets import get_preset
from formation_env.warmup import warm_up
t1 = time.perf_counter()
w = warm_up(None)  # the physics alone
t2 = time.perf_counter()
sim = FormationSim(get_preset("obstacles"), batch_size=1, controller="ppc")
sim.reset(0)  # compiled sensing and observation
sim.step(np.zeros((1, sim.num_followers, 2)))  # compiled PPC and the fused env step
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "warm_up_s": w, "first_step_s": t3 - t2,
                  "available": jit.AVAILABLE}))
"""


def bench_compile() -> dict[str, Any]:
    """Cold start (empty numba cache) and warm start (cache filled) up to the first env
    step with the PPC (every compiled piece: physics, sensing, observation, PPC, fused
    step), each in a fresh interpreter with ``NUMBA_CACHE_DIR`` pointing to a temporary
    directory; ``*_physics_s`` is the physics kernel alone."""
    from formation_env.compiled import jit

    if not jit.AVAILABLE:
        return {"available": False, "note": "numba not installed: numpy path only"}
    out: dict[str, Any] = {"available": True}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            res = subprocess.run([sys.executable, "-c", _COMPILE_CHILD], env=env,
                                 capture_output=True, text=True, timeout=600)
            if res.returncode != 0:
                return {"available": True, "error": res.stderr[-2000:]}
            data = json.loads(res.stdout.strip().splitlines()[-1])
            out[f"{label}_physics_s"] = data["warm_up_s"]
            out[f"{label}_s"] = data["warm_up_s"] + data["first_step_s"]  # to a first PPC step
            out[f"{label}_import_s"] = data["import_s"]
    return out


# --------------------------------------------------------------------------- single env
def bench_single(quick: bool) -> dict[str, Any]:
    """PettingZoo ParallelEnv, default scenario, PPC inner loop at its default rate."""
    import formation_env

    controller = "ppc" if _ppc_available() else None
    note = None if controller else "baselines.ppc not importable: controller=None (zero torque)"
    env = formation_env.parallel_env("default", controller=controller)
    cfg = env.config
    steps = 200 if quick else cfg.sim.max_steps * 2
    zero = {a: np.zeros(2, np.float32) for a in env.possible_agents}
    rows = []
    for label, fast in _paths():
        if fast is not None:
            env.sim.set_fast(fast)
        env.reset(seed=0)
        for _ in range(5):  # warm-up (first controller and kernel calls)
            env.step(zero)
        env.reset(seed=0)
        n, seed = 0, 0
        with _gc_off():
            t0 = time.perf_counter()
            while n < steps:
                if not env.agents:
                    seed += 1
                    env.reset(seed=seed)
                env.step(zero)
                n += 1
            wall = time.perf_counter() - t0
        rows.append({"path": label, "env_steps": n, "wall_s": wall, "env_steps_per_s": n / wall,
                     "realtime_factor": n * cfg.sim.env_dt / wall})
    env.close()
    return {"scenario": "default", "controller": controller, "note": note,
            "controller_dt": cfg.sim.controller_dt, "physics_dt": cfg.sim.physics_dt,
            "env_dt": cfg.sim.env_dt, "rows": rows}


# --------------------------------------------------------------------------- bare kernel
def bare_kernel_rate(batch: int, followers: int, dtype: Any = np.float64,
                     min_time: float = 0.3) -> float:
    """Robot-steps/s of a bare batched RK4 step of the 5-state model in plain numpy:
    :func:`formation_env.dynamics.rk4_followers` with a held torque and a constant
    disturbance (no faults, leader, events, controller or accumulators)."""
    from formation_env.config import RobotParams
    from formation_env.dynamics import PlantCoefficients, plant_coefficients, rk4_followers

    nominal = plant_coefficients("printed", RobotParams())
    shape = (batch, followers)
    k = PlantCoefficients(**{name: np.full(shape, float(getattr(nominal, name)), dtype=dtype)
                             for name in nominal.__dataclass_fields__})
    rng = np.random.default_rng(0)
    state = rng.uniform(-1.0, 1.0, shape + (5,)).astype(dtype)
    torque = rng.uniform(-5.0, 5.0, shape + (2,)).astype(dtype)
    dist = np.full(shape + (2,), 0.3, dtype=dtype)
    t = np.zeros(batch, dtype=dtype)
    step = lambda s: rk4_followers(s, torque, lambda _t: dist, t, 0.005, k, 0.3)  # noqa: E731
    state = step(state)
    reps, wall = 0, 0.0
    with _gc_off():
        t0 = time.perf_counter()
        while wall < min_time or reps < 3:
            state = step(state)
            reps += 1
            wall = time.perf_counter() - t0
    return reps * batch * followers / wall


# --------------------------------------------------------------------------- batched core
def bench_batched(quick: bool) -> dict[str, Any]:
    """Robot-sub-steps/s of FormationSim.step (physics + controller) against batch size."""
    from formation_env.presets import get_preset

    controller = "ppc" if _ppc_available() else None
    batches = (1, 16, 256, 1024) if quick else (1, 4, 16, 64, 256, 1024, 4096)
    min_time = 0.3 if quick else 1.0  # seconds per measurement
    rows = []
    for preset in ("default", "large"):
        cfg = get_preset(preset)
        torque_cfg = cfg.replace(**{"action.mode": "torque"})
        f, n_sub = cfg.num_followers, cfg.sim.substeps
        for b in batches:
            robots = b * f
            row: dict[str, Any] = {"preset": preset, "followers": f, "batch": b, "robots": robots}
            for label, fast in _paths():
                for kind, c, ctrl in (("ppc", cfg, controller), ("physics", torque_cfg, None)):
                    sim = _make_sim(c, b, ctrl, fast)
                    sim.reset(np.arange(b))
                    _run_steps(sim, 1)
                    steps, wall = _measure(sim, min_time)
                    row[f"{label}_{kind}"] = robots * n_sub * steps / wall
                    del sim
            row["bare_numpy"] = bare_kernel_rate(b, f, min_time=0.15 if quick else 0.4)
            row["load"] = _load()
            rows.append(row)
            _log(f"  batched {preset} B={b}: " + ", ".join(
                f"{k}={v:.3g}" for k, v in row.items() if isinstance(v, float) and k != "load"))
    return {"controller": controller, "rows": rows}


# --------------------------------------------------------------------------- profile
def _best_wall(fn: Callable[[], Any], min_time: float, repeats: int = 5) -> float:
    """Smallest mean wall time per call of ``fn`` over ``repeats`` rounds of >= min_time/5."""
    best = math.inf
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            wall = time.perf_counter() - t0
            if wall >= min_time / repeats:
                break
        best = min(best, wall / n)
    return best


def component_times(preset: str, batch: int, min_time: float) -> dict[str, Any]:
    """Wall time per env step [us] of each compiled piece of FormationSim.step (fast path,
    PPC inner loop), measured alone on the same state, beside the whole step run tick by
    tick from Python and fused (one compiled call per env step). cProfile cannot see inside
    compiled code, so the pieces are timed directly; "rest" is the tick-by-tick step minus
    the pieces (Python glue, statistics, reward, robot arrays)."""
    from formation_env.compiled.physics import episode_arrays, run_physics
    from formation_env.fast_step import physics_args
    from formation_env.metrics import StepEvents
    from formation_env.observation import observe
    from formation_env.presets import get_preset

    cfg = get_preset(preset)
    sim_cfg = cfg.sim
    ticks = sim_cfg.substeps // sim_cfg.controller_every

    def fresh(fused: bool) -> Any:
        sim = _make_sim(cfg, batch, "ppc", True)
        if not fused:
            sim.controller.compiled_env_step = lambda: None  # tick by tick from Python
        sim.reset(np.arange(batch))
        _run_steps(sim, 2)
        return sim

    out: dict[str, Any] = {"preset": preset, "batch": batch, "followers": cfg.num_followers,
                           "ticks_per_step": ticks}
    with _gc_off():
        fused = fresh(True)
        out["fused_step_us"] = 1e6 * _best_wall(lambda: _run_steps(fused, 1, collect=False),
                                                min_time)
        sim = fresh(False)
        out["tick_by_tick_step_us"] = 1e6 * _best_wall(
            lambda: _run_steps(sim, 1, collect=False), min_time)
        sensing = sim.last_sensing
        out["sensing_us"] = 1e6 * (ticks + 1) * _best_wall(sim._sense, min_time)
        ctrl = fresh(False).controller
        out["controller_us"] = 1e6 * ticks * _best_wall(
            lambda: ctrl.step(sensing, sim_cfg.controller_dt), min_time)
        shape = (batch, cfg.num_followers)
        phys_sim = fresh(False)
        st = phys_sim.state
        args = physics_args(cfg, phys_sim.parents, st, episode_arrays(st.episode),
                            StepEvents.zeros(*shape), zero_persists=True)
        command = np.zeros(shape + (2,))
        out["physics_us"] = 1e6 * ticks * _best_wall(
            lambda: run_physics(args, command, sim_cfg.controller_every), min_time)
        inner = np.zeros(shape + (2,))
        out["observation_us"] = 1e6 * _best_wall(
            lambda: observe(cfg, sensing, inner, fast=True), min_time)
    pieces = ("sensing_us", "controller_us", "physics_us", "observation_us")
    out["rest_us"] = out["tick_by_tick_step_us"] - sum(out[k] for k in pieces)
    return out


def bench_profile(quick: bool) -> dict[str, Any]:
    if not (_ppc_available() and _has_fast()):
        return {"note": "needs baselines and numba"}
    t = 0.3 if quick else 1.0
    runs = [component_times("default", 1, t), component_times("default", 64, t),
            component_times("large", 256 if quick else 1024, 2 * t)]
    return {"controller": "ppc", "runs": runs}


# --------------------------------------------------------------------------- scaling
def _far_obstacles(count: int) -> Any:
    from formation_env.config import Obstacle, ObstacleConfig

    return ObstacleConfig(fixed=tuple(Obstacle(-200.0 - 3.0 * i, 200.0, 0.5) for i in range(count)))


def bench_scaling(quick: bool) -> dict[str, Any]:
    """ns per robot-sub-step against followers (wedge formation) and obstacles (placed
    far away, so every check runs but nothing ends the episode)."""
    from formation_env.presets import get_preset, wedge

    controller = "ppc" if _ppc_available() else None
    robots_target = 1024 if quick else 4096
    min_time = 0.3 if quick else 1.0
    base = get_preset("default")
    cases: list[tuple[str, int, int]] = [("followers", f, 0) for f in (3, 8, 16, 32, 64)]
    cases += [("obstacles", 16, k) for k in (0, 4, 16, 64)]
    rows = []
    for axis, f, k in cases:
        cfg = base.replace(formation=wedge(f), obstacles=_far_obstacles(k),
                           **{"faults.kind": "none"})
        b = max(1, robots_target // f)
        row: dict[str, Any] = {"axis": axis, "followers": f, "obstacles": k, "batch": b}
        for label, fast in _paths():
            for kind, c, ctrl in (("physics", cfg.replace(**{"action.mode": "torque"}), None),
                                  ("ppc", cfg, controller)):
                sim = _make_sim(c, b, ctrl, fast)
                sim.reset(np.arange(b))
                _run_steps(sim, 1)
                steps, wall = _measure(sim, min_time)
                row[f"{label}_{kind}_ns"] = 1e9 * wall / (b * f * c.sim.substeps * steps)
                del sim
        rows.append(row)
        _log(f"  scaling {axis} F={f} K={k} B={b}: " + ", ".join(
            f"{key}={v:.0f}" for key, v in row.items() if key.endswith("_ns")))
    return {"robots_per_batch": robots_target, "controller": controller, "rows": rows}


# --------------------------------------------------------------------------- float32
def bench_float32(quick: bool) -> dict[str, Any]:
    """Bare kernel speed in float32 vs float64, and the float32 trajectory error over a
    30 s episode (6000 RK4 steps) with a time-varying torque."""
    from formation_env.config import RobotParams
    from formation_env.dynamics import PlantCoefficients, plant_coefficients, rk4_followers

    b, f = (256, 16) if quick else (1024, 16)
    speed = {str(np.dtype(dt)): bare_kernel_rate(b, f, dt, 0.2 if quick else 0.5)
             for dt in (np.float64, np.float32, np.float64, np.float32)}  # interleaved, last wins
    nominal = plant_coefficients("printed", RobotParams())
    rng = np.random.default_rng(1)
    n, h, steps = 64, 0.005, 6000
    amp = rng.uniform(1.0, 10.0, (n, 2))
    freq = rng.uniform(0.2, 2.0, (n, 2))
    finals = {}
    for dt in (np.float64, np.float32):
        k = PlantCoefficients(**{name: np.full(n, float(getattr(nominal, name)), dtype=dt)
                                 for name in nominal.__dataclass_fields__})
        state = np.zeros((n, 5), dtype=dt)
        traj = []
        for s in range(steps):
            t = s * h  # time kept in float64 (a float32 clock drifts by ~1e-3 s over 30 s)
            torque = (amp * np.sin(freq * t)).astype(dt)
            state = rk4_followers(state, torque, lambda _t: np.zeros((n, 2), dt),
                                  np.full(n, t, dtype=dt), h, k, 0.3)
            if s % 100 == 99:
                traj.append(state.astype(np.float64))
        finals[str(np.dtype(dt))] = np.array(traj)
    err = finals["float32"] - finals["float64"]
    pos_err = float(np.max(np.hypot(err[..., 0], err[..., 1])))
    head_err = float(np.max(np.abs(err[..., 2])))
    travel = float(np.max(np.hypot(finals["float64"][-1, :, 0], finals["float64"][-1, :, 1])))
    return {"batch": b, "followers": f, "float64_robot_steps_per_s": speed["float64"],
            "float32_robot_steps_per_s": speed["float32"],
            "speedup": speed["float32"] / speed["float64"],
            "max_position_error_m": pos_err, "max_heading_error_rad": head_err,
            "max_distance_travelled_m": travel}


# --------------------------------------------------------------------------- SB3
def _timed_vec_env(venv: Any) -> Any:
    """A VecEnvWrapper that accumulates the wall time spent in reset/step_async/step_wait."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Timed(VecEnvWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.env_time = 0.0

        def reset(self) -> Any:
            t0 = time.perf_counter()
            obs = self.venv.reset()
            self.env_time += time.perf_counter() - t0
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            t0 = time.perf_counter()
            self.venv.step_async(actions)
            self.env_time += time.perf_counter() - t0

        def step_wait(self) -> Any:
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.env_time += time.perf_counter() - t0
            return out

    return Timed(venv)


def _training_defaults() -> dict[str, Any]:
    """The default run config of training/ppo.py (a copy of its values if not importable)."""
    try:
        from training.ppo import resolve_run_config

        return dict(resolve_run_config({}))
    except Exception:
        return {"env": {"scenario": "default", "action_mode": "residual", "controller": "ppc",
                        "num_envs": 64, "seed": 1_000_000, "scenario_overrides": {}},
                "normalize": {"reward": True},
                "ppo": {"n_steps": 256, "batch_size": 4096, "n_epochs": 5,
                        "learning_rate": 3.0e-4, "gamma": 0.99, "gae_lambda": 0.95,
                        "clip_range": 0.2, "ent_coef": 0.0, "vf_coef": 0.5,
                        "max_grad_norm": 0.5, "target_kl": None},
                "policy": {"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
                "train": {"torch_threads": 1, "device": "cpu"}}


def bench_sb3(quick: bool) -> dict[str, Any]:
    """FormationSB3VecEnv steps/s, and the env's share of a short PPO run's wall time on
    the default training config (training/ppo.py DEFAULTS: default scenario, residual
    mode with the PPC, 64 formations x 3 followers, PPO n_steps 256, batch 4096, 5 epochs;
    --quick: n_steps 64)."""
    try:
        import stable_baselines3  # noqa: F401
        import torch
    except ImportError:
        return {"available": False, "note": "stable-baselines3/torch not installed (train extra)"}
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from formation_env.adapters.sb3 import FormationSB3VecEnv

    cfg = _training_defaults()
    env_cfg = cfg["env"]
    controller = env_cfg["controller"] if _ppc_available() else None
    num_envs = int(env_cfg["num_envs"])
    ppo_kwargs = dict(cfg["ppo"])
    if quick:
        ppo_kwargs["n_steps"] = 64
    rows = []
    for label, fast in _paths():
        venv = FormationSB3VecEnv(env_cfg["scenario"], num_envs=num_envs, controller=controller,
                                  seed=int(env_cfg["seed"]),
                                  **{"action.mode": env_cfg["action_mode"]})
        if fast is not None:
            venv.sim.set_fast(fast)
        venv.reset()
        zeros = np.zeros((venv.num_envs, 2), np.float32)
        steps = 30 if quick else 120
        venv.step(zeros)
        with _gc_off():
            t0 = time.perf_counter()
            for _ in range(steps):
                venv.step(zeros)
            wall = time.perf_counter() - t0
        row = {"path": label, "num_envs": num_envs, "followers": venv.num_followers,
               "vec_steps_per_s": steps / wall, "env_steps_per_s": steps * num_envs / wall,
               "timesteps_per_s": steps * venv.num_envs / wall}
        # ---- a short PPO run on this env, env time measured under VecNormalize
        timed = _timed_vec_env(venv)
        train_env = VecNormalize(timed, norm_obs=False, norm_reward=True,
                                 gamma=cfg["ppo"]["gamma"]) if cfg["normalize"]["reward"] else timed
        torch.set_num_threads(int(cfg["train"]["torch_threads"]))
        try:  # the training code's own model builder (policy and PPO settings)
            from training.ppo import make_model

            model = make_model({**cfg, "ppo": ppo_kwargs}, train_env)
        except ImportError:
            model = PPO("MlpPolicy", train_env, seed=0, device="cpu", verbose=0,
                        policy_kwargs={"net_arch": cfg["policy"]["net_arch"]}, **ppo_kwargs)
        total = int(ppo_kwargs["n_steps"]) * venv.num_envs
        model.learn(total_timesteps=total)  # warm-up: first-call costs of torch and SB3
        timed.env_time = 0.0
        t0 = time.perf_counter()
        model.learn(total_timesteps=total, reset_num_timesteps=False)  # one rollout + update
        learn = time.perf_counter() - t0
        row.update({"ppo_timesteps": total, "ppo_wall_s": learn, "ppo_env_s": timed.env_time,
                    "env_share_of_training": timed.env_time / learn,
                    "ppo_timesteps_per_s": total / learn})
        rows.append(row)
        _log(f"  sb3 {label}: {row['env_steps_per_s']:.0f} env steps/s, env share "
             f"{row['env_share_of_training']:.2f}")
        del model, train_env, timed, venv
    return {"available": True, "controller": controller, "scenario": env_cfg["scenario"],
            "action_mode": env_cfg["action_mode"], "n_steps": ppo_kwargs["n_steps"],
            "batch_size": ppo_kwargs["batch_size"], "n_epochs": ppo_kwargs["n_epochs"],
            "torch_threads": int(cfg["train"]["torch_threads"]), "rows": rows}


# --------------------------------------------------------------------------- benchmarks/
_SCRIPTS = {"render": "render_bench", "figures": "figures_bench", "reset": "reset_bench",
            "vmas": "vmas_compare"}


def _script(section: str) -> Any:
    """The module ``benchmarks/<script>.py`` of the source tree, or None (not installed)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / "benchmarks" / f"{_SCRIPTS[section]}.py").is_file():
        return None
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module(f"benchmarks.{_SCRIPTS[section]}")


def bench_script(section: str, quick: bool) -> dict[str, Any]:
    mod = _script(section)
    if mod is None:
        return {"available": False, "note": "benchmarks/ not found (run from a source tree)"}
    return {"available": True, **mod.run(quick)}


# --------------------------------------------------------------------------- memory
def _rss_mb(field: str = "VmRSS") -> float:
    """Current RSS (``VmHWM``: this process's peak since it started) [MB], Linux."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def memory_child(total_env_steps: int) -> dict[str, Any]:
    """The long run (executed in a subprocess): default scenario, PPC, B = 256."""
    from formation_env.presets import get_preset

    controller = "ppc" if _ppc_available() else None
    b = 256
    sim = _make_sim(get_preset("default"), b, controller, None)
    sim.reset(np.arange(b))
    steps = int(math.ceil(total_env_steps / b))
    samples = []
    chunk = max(1, steps // 20)
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        _run_steps(sim, n, seed0=1_000_000 + done * b)
        done += n
        samples.append((done * b, _rss_mb()))
    wall = time.perf_counter() - t0
    peak = _rss_mb("VmHWM")  # ru_maxrss would include the parent's RSS at fork
    if math.isnan(peak):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    first = samples[0][1]
    return {"env_steps": steps * b, "batch": b, "wall_s": wall, "peak_rss_mb": peak,
            "rss_first_mb": first, "rss_last_mb": samples[-1][1],
            "rss_growth_mb": samples[-1][1] - first, "samples": samples,
            "fast": bool(getattr(sim, "fast", False)), "controller": controller}


def bench_memory(quick: bool) -> dict[str, Any]:
    n = 100_000 if quick else 1_000_000
    res = subprocess.run([sys.executable, "-m", "training.bench", "--memory-child", str(n)],
                         capture_output=True, text=True, timeout=7200,
                         cwd=str(Path(__file__).resolve().parent.parent))
    if res.returncode != 0:
        return {"error": res.stderr[-2000:]}
    return dict(json.loads(res.stdout.strip().splitlines()[-1]))


# --------------------------------------------------------------------------- summary
def summarise(results: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers (JSON top level) and the targets."""
    out: dict[str, Any] = {}
    single = results.get("single")
    if single:
        best = single["rows"][0]
        out["single_env_realtime_factor"] = best["realtime_factor"]
        out["single_env_steps_per_s"] = best["env_steps_per_s"]
        out["single_env_path"] = best["path"]
    batched = results.get("batched")
    if batched:
        rows = [r for r in batched["rows"] if r["followers"] == max(x["followers"] for x in batched["rows"])]
        big = max(rows, key=lambda r: r["batch"])
        path = "fast" if "fast_ppc" in big else "numpy"
        out["batched_robot_substeps_per_s"] = big[f"{path}_ppc"]
        out["batched_physics_only_robot_substeps_per_s"] = big[f"{path}_physics"]
        out["bare_kernel_robot_steps_per_s"] = big["bare_numpy"]
        out["batched_at"] = {"batch": big["batch"], "followers": big["followers"], "path": path}
        out["batched_over_bare"] = big[f"{path}_ppc"] / big["bare_numpy"]
    sb3 = results.get("sb3")
    if sb3 and sb3.get("available"):
        out["env_share_of_training"] = sb3["rows"][0]["env_share_of_training"]
        out["sb3_env_steps_per_s"] = sb3["rows"][0]["env_steps_per_s"]
    mem = results.get("memory")
    if mem and "peak_rss_mb" in mem:
        out["peak_rss_mb"] = mem["peak_rss_mb"]
        out["rss_growth_mb"] = mem["rss_growth_mb"]
    comp = results.get("compile")
    if comp and "cold_s" in comp:
        out["compile_cold_s"] = comp["cold_s"]
        out["compile_warm_s"] = comp["warm_s"]
    targets = {}
    if "batched_robot_substeps_per_s" in out:
        targets["batched_ge_5e6"] = out["batched_robot_substeps_per_s"] >= TARGET_BATCHED
        targets["batched_ge_half_bare"] = out["batched_over_bare"] >= TARGET_BARE_RATIO
    if "single_env_realtime_factor" in out:
        targets["single_ge_100x_realtime"] = out["single_env_realtime_factor"] >= TARGET_REALTIME
    if "env_share_of_training" in out:
        targets["env_le_20pct_of_training"] = out["env_share_of_training"] <= TARGET_ENV_SHARE
    if "rss_growth_mb" in out:
        targets["memory_flat"] = out["rss_growth_mb"] < 0.05 * out["peak_rss_mb"] + 5.0
    out["targets"] = targets
    return out


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isnan(x):
            return "-"
        if abs(x) >= 1e5:
            return f"{x:.2e}"
        if abs(x) >= 100:
            return f"{x:.0f}"
        return f"{x:.3g}"
    return str(x)


def _table(header: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def render_markdown(results: dict[str, Any]) -> str:
    """The result tables of one run (the block that ``--doc`` writes)."""
    m = results["machine"]
    s = results["summary"]
    parts = [f"Run of {results['date']} (`{results['command']}`), git `{m.get('git_commit') or '-'}`.",
             "",
             f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}; " +
             ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v) +
             f"; kernel threads {m.get('kernel_threads')}; load average {m['load_average_start']} at "
             f"start, {results.get('load_average_end')} at end.", ""]
    t = s.get("targets", {})
    head = [
        ["single default episode, real-time factor", s.get("single_env_realtime_factor"), ">= 100",
         t.get("single_ge_100x_realtime")],
        ["batched physics + PPC, robot-sub-steps/s", s.get("batched_robot_substeps_per_s"), ">= 5e6",
         t.get("batched_ge_5e6")],
        ["... over the bare numpy RK4 kernel (same run)", s.get("batched_over_bare"), ">= 0.5",
         t.get("batched_ge_half_bare")],
        ["env share of PPO training wall time", s.get("env_share_of_training"), "<= 0.20",
         t.get("env_le_20pct_of_training")],
        ["peak RSS over the long run [MB]", s.get("peak_rss_mb"), "flat", t.get("memory_flat")],
    ]
    for section in _SCRIPTS:
        res = results.get(section)
        if res and res.get("available"):
            head += _script(section).target_rows(res)
    parts += ["### Targets", "", _table(["quantity", "measured", "target", "met"], head), ""]
    if "batched_at" in s:
        parts += [f"Batched headline at B = {s['batched_at']['batch']}, F = "
                  f"{s['batched_at']['followers']} ({s['batched_at']['path']} path); bare kernel "
                  f"{_fmt(s.get('bare_kernel_robot_steps_per_s'))} robot-steps/s, physics alone "
                  f"{_fmt(s.get('batched_physics_only_robot_substeps_per_s'))}.", ""]
    comp = results.get("compile")
    if comp:
        if "cold_s" in comp:
            parts += [f"Compile, up to the first PPC env step: cold start (empty cache) "
                      f"{comp['cold_s']:.1f} s (the physics kernel alone "
                      f"{comp.get('cold_physics_s', float('nan')):.1f} s), warm start (cache "
                      f"filled) {comp['warm_s']:.2f} s.", ""]
        else:
            parts += [f"Compile: {comp.get('note') or comp.get('error')}", ""]
    single = results.get("single")
    if single:
        parts += ["### Single environment (PettingZoo, default scenario)", ""]
        if single.get("note"):
            parts += [f"Note: {single['note']}", ""]
        parts += [_table(["path", "env steps", "env steps/s", "real-time factor"],
                         [[r["path"], r["env_steps"], r["env_steps_per_s"], r["realtime_factor"]]
                          for r in single["rows"]]), ""]
    batched = results.get("batched")
    if batched:
        cols = [c for c in ("fast_ppc", "numpy_ppc", "fast_physics", "numpy_physics", "bare_numpy")
                if any(c in r for r in batched["rows"])]
        parts += ["### Batched core: robot-sub-steps/s (controller: "
                  f"{batched['controller']})", "",
                  "`*_ppc`: FormationSim.step with the PPC inner loop (sensing, controller, "
                  "physics, events, statistics); `*_physics`: torque mode, no inner loop; "
                  "`bare_numpy`: `dynamics.rk4_followers` alone (robot-steps/s).", "",
                  _table(["F", "B", *cols],
                         [[r["followers"], r["batch"], *[r.get(c) for c in cols]]
                          for r in batched["rows"]]), ""]
    prof = results.get("profile")
    if prof and prof.get("runs"):
        runs = prof["runs"]
        rows = [[label, *[_fmt(r[key]) for r in runs]] for label, key in (
            ("sensing (compiled.sensing), all ticks + end of step", "sensing_us"),
            ("inner controller (ppc_kernel), all ticks", "controller_us"),
            ("physics blocks (compiled.physics)", "physics_us"),
            ("observation", "observation_us"),
            ("rest: Python between them, statistics, reward", "rest_us"),
            ("whole step, tick by tick from Python", "tick_by_tick_step_us"),
            ("whole step, fused (compiled.env_step)", "fused_step_us"))]
        parts += ["### Where the time of an env step goes (us per env step, compiled path, "
                  "controller ppc; each piece timed alone on the same state)", "",
                  _table(["piece", *[f"{r['preset']} B = {r['batch']}" for r in runs]], rows),
                  ""]
    scaling = results.get("scaling")
    if scaling:
        cols = [c for c in ("fast_physics_ns", "numpy_physics_ns", "fast_ppc_ns", "numpy_ppc_ns")
                if any(c in r for r in scaling["rows"])]
        parts += [f"### Scaling: ns per robot-sub-step (about {scaling['robots_per_batch']} "
                  "robots per batch; wedge formation; obstacles far away, no faults)", "",
                  _table(["followers", "obstacles", "B", *cols],
                         [[r["followers"], r["obstacles"], r["batch"], *[r.get(c) for c in cols]]
                          for r in scaling["rows"]]), ""]
    f32 = results.get("float32")
    if f32:
        parts += ["### float32 vs float64 (bare numpy kernel)", "",
                  _table(["B x F", "float64 robot-steps/s", "float32 robot-steps/s", "speed-up",
                          "max position error after 30 s [m]", "max heading error [rad]"],
                         [[f"{f32['batch']} x {f32['followers']}", f32["float64_robot_steps_per_s"],
                           f32["float32_robot_steps_per_s"], f32["speedup"],
                           f32["max_position_error_m"], f32["max_heading_error_rad"]]]), ""]
    sb3 = results.get("sb3")
    if sb3:
        if sb3.get("available"):
            parts += [f"### SB3 vec env and PPO (scenario {sb3['scenario']}, {sb3['action_mode']} "
                      f"mode, controller {sb3['controller']}, PPO n_steps {sb3['n_steps']}, "
                      f"batch {sb3['batch_size']}, {sb3['n_epochs']} epochs, torch threads "
                      f"{sb3['torch_threads']})", "",
                      _table(["path", "formations", "env steps/s", "SB3 timesteps/s",
                              "PPO timesteps/s", "env share of PPO wall time"],
                             [[r["path"], r["num_envs"], r["env_steps_per_s"], r["timesteps_per_s"],
                               r["ppo_timesteps_per_s"], r["env_share_of_training"]]
                              for r in sb3["rows"]]), ""]
        else:
            parts += [f"SB3: {sb3.get('note')}", ""]
    mem = results.get("memory")
    if mem:
        if "peak_rss_mb" in mem:
            parts += [f"Memory: {mem['env_steps']:,} env steps (B = {mem['batch']}, PPC, "
                      f"fast = {mem['fast']}) in {mem['wall_s']:.0f} s; peak RSS "
                      f"{mem['peak_rss_mb']:.0f} MB; RSS {mem['rss_first_mb']:.0f} MB after the "
                      f"first 5 % and {mem['rss_last_mb']:.0f} MB at the end.", ""]
        else:
            parts += [f"Memory: error {mem.get('error')}", ""]
    for section in _SCRIPTS:
        res = results.get(section)
        if res:
            parts += [_script(section).markdown(res) if res.get("available")
                      else f"{section}: {res.get('note')}", ""]
    return "\n".join(parts)


def write_doc(path: Path, block: str) -> None:
    """Replace the text between the bench markers of ``path`` (append them if missing)."""
    text = path.read_text() if path.exists() else ""
    new = f"{BEGIN}\n{block}\n{END}"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        text = head + new + tail
    else:
        text = text + ("\n" if text and not text.endswith("\n") else "") + new + "\n"
    path.write_text(text)


# --------------------------------------------------------------------------- main
_RUNNERS: dict[str, Callable[[bool], dict[str, Any]]] = {
    "compile": lambda quick: bench_compile(), "single": bench_single, "batched": bench_batched,
    "profile": bench_profile,
    "scaling": bench_scaling, "float32": bench_float32, "sb3": bench_sb3, "memory": bench_memory,
    **{section: functools.partial(bench_script, section) for section in _SCRIPTS},
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="shorter runs (about 3 minutes)")
    p.add_argument("--json", metavar="FILE", help="write all results as JSON")
    p.add_argument("--doc", metavar="FILE", help="rewrite the results block of this markdown file")
    p.add_argument("--only", metavar="SECTIONS",
                   help=f"comma-separated subset of {','.join(SECTIONS)}")
    p.add_argument("--memory-child", type=int, metavar="N", help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.memory_child:
        print(json.dumps(memory_child(args.memory_child)))
        return 0
    sections = SECTIONS if not args.only else tuple(s.strip() for s in args.only.split(","))
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise SystemExit(f"formation bench: unknown section(s) {sorted(unknown)}; "
                         f"choose from {','.join(SECTIONS)}")
    argv_list = sys.argv[1:] if argv is None else list(argv)
    results: dict[str, Any] = {
        "command": "formation bench " + " ".join(argv_list),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "quick": bool(args.quick),
        "machine": machine_info(),
    }
    _log(f"machine: {json.dumps(results['machine'])}")
    from formation_env.warmup import warm_up

    warm_up()
    for name in sections:
        _log(f"== {name}")
        t0 = time.perf_counter()
        results[name] = _RUNNERS[name](bool(args.quick))
        results[name]["section_wall_s"] = time.perf_counter() - t0
        results[name]["load_average_end"] = _load()
    results["load_average_end"] = _load()
    results["summary"] = summarise(results)
    results.update({k: v for k, v in results["summary"].items() if k != "targets"})
    text = render_markdown(results)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2, default=float) + "\n")
        _log(f"wrote {args.json}")
    if args.doc:
        write_doc(Path(args.doc), text)
        _log(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
