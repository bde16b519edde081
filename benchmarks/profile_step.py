"""cProfile of FormationSim.step: the top functions by own time, and the grouped breakdown.

    python benchmarks/profile_step.py [--preset default] [--batch 1] [--steps 300]
        [--controller ppc|none] [--path auto|fast|numpy] [--top 25]

The grouped table is the one ``formation bench --only profile`` reports (library time is
charged to the project functions that called it, in proportion to the time spent through
each call edge). cProfile slows Python-heavy code more than compiled code: use it to see
where the time goes, and the benchmarks for rates.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from training import bench  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--controller", default="ppc")
    p.add_argument("--path", choices=("auto", "fast", "numpy"), default="auto")
    p.add_argument("--top", type=int, default=25)
    args = p.parse_args()
    from formation_env import kernels
    from formation_env.presets import get_preset

    kernels.warm_up()
    controller = None if args.controller == "none" else args.controller
    fast = {"auto": None, "fast": True, "numpy": False}[args.path]
    sim = bench._make_sim(get_preset(args.preset), args.batch, controller, fast)
    sim.reset(np.arange(args.batch))
    bench._run_steps(sim, 2)
    prof = cProfile.Profile()
    prof.enable()
    wall = bench._run_steps(sim, args.steps, collect=False)
    prof.disable()
    print(f"{args.preset}, B = {args.batch}, {args.steps} env steps, fast = "
          f"{getattr(sim, 'fast', False)}: {wall:.2f} s under the profiler")
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
    res = bench.profile_breakdown(args.preset, args.batch, args.steps, controller)
    for label, share in sorted(res["share"].items(), key=lambda kv: -kv[1]):
        print(f"{100 * share:5.1f} %  {label}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
