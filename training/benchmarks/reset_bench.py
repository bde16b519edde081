"""Time of a reset, the default preset beside the presets with obstacles.

    formation bench --only reset      (in the report of a run)
    python -m training.benchmarks.reset_bench [--quick] [--json FILE]

Not part of the test run. For each preset: the median over seeds of a PettingZoo
``env.reset(seed=s)`` (PPC inner loop; what a user waits for), of ``FormationSim.reset``
(batch 1) and of ``scenario.sample_batch`` alone (the episode's random draws, the
obstacles' nominal leader track included), after a warm-up reset; presets interleaved
seed by seed, so load changes hit them alike.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from training.benchmarks.common import ppc_or_none, script_main
from training.benchmarks.repeats import spread

PRESETS = (
    "default",
    "obstacles",
    "faults-heavy",
    "obstacles-simultaneous",
    "obstacle-behind",
    "obstacle-inboard",
)
TARGET_MS = 5.0


def run(quick: bool = False) -> dict[str, Any]:
    import formation_env
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset
    from formation_env.scenario import sample_batch

    controller = ppc_or_none()
    seeds = range(10 if quick else 40)
    envs = {p: formation_env.parallel_env(p, controller=controller) for p in PRESETS}
    sims = {p: FormationSim(get_preset(p), batch_size=1, controller=controller) for p in PRESETS}
    times: dict[str, dict[str, list[float]]] = {
        p: {"env": [], "sim": [], "sample": []} for p in PRESETS
    }
    for p in PRESETS:  # warm-up: compiled kernels, first allocations
        envs[p].reset(seed=0)
        sims[p].reset(np.array([0]))
    for s in seeds:
        for p in PRESETS:
            t0 = time.perf_counter()
            envs[p].reset(seed=1000 + s)
            t1 = time.perf_counter()
            sims[p].reset(np.array([1000 + s]))
            t2 = time.perf_counter()
            sample_batch(sims[p].config, np.array([1000 + s]))
            t3 = time.perf_counter()
            times[p]["env"].append(t1 - t0)
            times[p]["sim"].append(t2 - t1)
            times[p]["sample"].append(t3 - t2)
    rows = [
        {
            "preset": p,
            "obstacles_on_paths": len(get_preset(p).obstacles.on_paths),
            **{f"{k}_ms": 1e3 * float(np.median(v)) for k, v in times[p].items()},
        }
        for p in PRESETS
    ]
    return {"controller": controller, "seeds": len(seeds), "rows": rows}


def target_rows(res: dict[str, Any]) -> list[list[Any]]:
    worst = max(r["env_ms"] for r in res["rows"] if r["obstacles_on_paths"])
    return [["obstacle-preset env.reset [ms] (slowest preset)", worst, "<= 5", worst <= TARGET_MS]]


def markdown(res: dict[str, Any]) -> str:
    lines = [
        f"### Reset (median of {res['seeds']} seeds, batch 1, controller {res['controller']})",
        "",
        "| preset | path obstacles | env.reset [ms] | FormationSim.reset [ms] "
        "| sample_batch [ms] |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['preset']} | {r['obstacles_on_paths']} | {spread(r, 'env_ms', '.2f')} | "
        f"{spread(r, 'sim_ms', '.2f')} | {spread(r, 'sample_ms', '.2f')} |"
        for r in res["rows"]
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    return script_main(__doc__, run, markdown, argv)


if __name__ == "__main__":
    sys.exit(main())
