"""``profile``: where the time of FormationSim.step goes: each compiled piece (sensing,
PPC, physics, observation) timed alone per env step, beside the whole step tick by tick
and fused; batch 1, the PPO default (64 x 3) and a large batch."""

from __future__ import annotations

from typing import Any

import numpy as np

from training.benchmarks.common import (
    best_wall,
    gc_off,
    has_fast,
    make_sim,
    ppc_available,
    run_steps,
    table,
)
from training.benchmarks.repeats import spread

PIECES = (
    ("sensing (compiled.sensing), all ticks + end of step", "sensing_us"),
    ("inner controller (ppc_kernel), all ticks", "controller_us"),
    ("physics blocks (compiled.physics)", "physics_us"),
    ("observation", "observation_us"),
    ("rest: Python between them, statistics, reward", "rest_us"),
    ("whole step, tick by tick from Python", "tick_by_tick_step_us"),
    ("whole step, fused (compiled.env_step)", "fused_step_us"),
)
"""(row label, key) of the report's table."""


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
        sim = make_sim(cfg, batch, "ppc", True)
        if not fused:
            sim.controller.compiled_env_step = lambda: None  # tick by tick from Python
        sim.reset(np.arange(batch))
        run_steps(sim, 2)
        return sim

    out: dict[str, Any] = {
        "preset": preset,
        "batch": batch,
        "followers": cfg.num_followers,
        "ticks_per_step": ticks,
    }
    with gc_off():
        fused = fresh(True)
        out["fused_step_us"] = 1e6 * best_wall(lambda: run_steps(fused, 1, collect=False), min_time)
        sim = fresh(False)
        out["tick_by_tick_step_us"] = 1e6 * best_wall(
            lambda: run_steps(sim, 1, collect=False), min_time
        )
        sensing = sim.last_sensing
        out["sensing_us"] = 1e6 * (ticks + 1) * best_wall(sim.sense_now, min_time)
        ctrl = fresh(False).controller
        out["controller_us"] = (
            1e6 * ticks * best_wall(lambda: ctrl.step(sensing, sim_cfg.controller_dt), min_time)
        )
        shape = (batch, cfg.num_followers)
        phys_sim = fresh(False)
        st = phys_sim.state
        args = physics_args(
            cfg,
            phys_sim.parents,
            st,
            episode_arrays(st.episode),
            StepEvents.zeros(*shape),
            zero_persists=True,
        )
        command = np.zeros(shape + (2,))
        out["physics_us"] = (
            1e6
            * ticks
            * best_wall(lambda: run_physics(args, command, sim_cfg.controller_every), min_time)
        )
        inner = np.zeros(shape + (2,))
        out["observation_us"] = 1e6 * best_wall(
            lambda: observe(cfg, sensing, inner, fast=True), min_time
        )
    pieces = ("sensing_us", "controller_us", "physics_us", "observation_us")
    out["rest_us"] = out["tick_by_tick_step_us"] - sum(out[k] for k in pieces)
    return out


def run(quick: bool = False) -> dict[str, Any]:
    if not (ppc_available() and has_fast()):
        return {"note": "needs baselines and numba"}
    t = 0.3 if quick else 1.0
    runs = [
        component_times("default", 1, t),
        component_times("default", 64, t),
        component_times("large", 256 if quick else 1024, 2 * t),
    ]
    return {"controller": "ppc", "runs": runs}


def markdown(res: dict[str, Any]) -> str | None:
    runs = res.get("runs")
    if not runs:
        return None
    rows = [[label, *[spread(r, key) for r in runs]] for label, key in PIECES]
    return "\n".join(
        [
            "### Where the time of an env step goes (us per env step, compiled path, "
            "controller ppc; each piece timed alone on the same state)",
            "",
            table(["piece", *[f"{r['preset']} B = {r['batch']}" for r in runs]], rows),
        ]
    )
