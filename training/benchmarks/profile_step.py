"""cProfile of FormationSim.step (top functions by own time), then the per-piece timing
that ``formation bench --only profile`` reports (compiled path, PPC).

    python -m training.benchmarks.profile_step [--preset default] [--batch 1] [--steps 300]
        [--controller ppc|none] [--path auto|fast|numpy] [--top 25]

cProfile sees each compiled call (and the fused env step) as one function and slows
Python-heavy code more than compiled code: use it for the Python around the kernels, the
per-piece table (:func:`training.benchmarks.profile_bench.component_times`) for the
kernels, and the benchmarks for rates. Not part of the test run.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys

import numpy as np

from training.benchmarks.common import make_sim, run_steps
from training.benchmarks.profile_bench import component_times


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--preset", default="default")
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--controller", default="ppc")
    p.add_argument("--path", choices=("auto", "fast", "numpy"), default="auto")
    p.add_argument("--top", type=int, default=25)
    args = p.parse_args(argv)

    from formation_env.compiled import jit
    from formation_env.presets import get_preset
    from formation_env.warmup import warm_up

    warm_up()
    controller = None if args.controller == "none" else args.controller
    fast = {"auto": None, "fast": True, "numpy": False}[args.path]
    sim = make_sim(get_preset(args.preset), args.batch, controller, fast)
    sim.reset(np.arange(args.batch))
    run_steps(sim, 2)
    prof = cProfile.Profile()
    prof.enable()
    wall = run_steps(sim, args.steps, collect=False)
    prof.disable()
    print(
        f"{args.preset}, B = {args.batch}, {args.steps} env steps, fast = "
        f"{getattr(sim, 'fast', False)}: {wall:.2f} s under the profiler"
    )
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
    if controller == "ppc" and jit.AVAILABLE:
        res = component_times(args.preset, args.batch, min_time=1.0)
        for key, value in res.items():
            if key.endswith("_us"):
                print(f"{value:10.1f} us per env step  {key[:-3]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
