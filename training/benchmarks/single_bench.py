"""``single``: one PettingZoo env, default scenario, PPC inner loop (controller=None when
``baselines`` is not importable, and the report says so): simulated seconds per wall
second and env steps/s."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from training.benchmarks.common import gc_off, paths, ppc_or_none, table, with_engine
from training.benchmarks.repeats import cell


def run(quick: bool = False) -> dict[str, Any]:
    """PettingZoo ParallelEnv, default scenario, PPC inner loop at its default rate."""
    import formation_env

    controller = ppc_or_none()
    note = None if controller else "baselines.ppc not importable: controller=None (zero torque)"
    env = formation_env.parallel_env("default", controller=controller)
    cfg = env.config
    steps = 200 if quick else cfg.sim.max_steps * 2
    zero = {a: np.zeros(2, np.float32) for a in env.possible_agents}
    rows = []
    for label, fast in paths():
        with_engine(env, fast, controller)
        env.reset(seed=0)
        for _ in range(5):  # warm-up (first controller and kernel calls)
            env.step(zero)
        env.reset(seed=0)
        n, seed = 0, 0
        with gc_off():
            t0 = time.perf_counter()
            while n < steps:
                if not env.agents:
                    seed += 1
                    env.reset(seed=seed)
                env.step(zero)
                n += 1
            wall = time.perf_counter() - t0
        rows.append(
            {
                "path": label,
                "env_steps": n,
                "wall_s": wall,
                "env_steps_per_s": n / wall,
                "realtime_factor": n * cfg.sim.env_dt / wall,
            }
        )
    env.close()
    return {
        "scenario": "default",
        "controller": controller,
        "note": note,
        "controller_dt": cfg.sim.controller_dt,
        "physics_dt": cfg.sim.physics_dt,
        "env_dt": cfg.sim.env_dt,
        "rows": rows,
    }


def markdown(res: dict[str, Any]) -> str:
    parts = ["### Single environment (PettingZoo, default scenario)", ""]
    if res.get("note"):
        parts += [f"Note: {res['note']}", ""]
    parts += [
        table(
            ["path", "env steps", "env steps/s", "real-time factor"],
            [
                [r["path"], r["env_steps"], cell(r, "env_steps_per_s"), cell(r, "realtime_factor")]
                for r in res["rows"]
            ],
        )
    ]
    return "\n".join(parts)
