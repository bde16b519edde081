"""The physics block alone: compiled kernel vs the numpy sub-step loop, same state.

    python -m training.benchmarks.kernel_vs_numpy [--preset large] [--batch 256]
        [--substeps 2] [--calls 50]

Times the compiled physics (``formation_env.compiled.physics``; one call = one controller
tick of physics) against the numpy sub-steps (``formation_env.substeps``) on identical
copies, through :mod:`training.benchmarks.physics_blocks` (the blocks
``tests/env/test_kernels.py`` checks against each other), and reports the largest difference
of the follower states after the run (the fast path's accuracy). Not part of the test run.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--preset", default="large")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--substeps", type=int, default=2)
    p.add_argument("--calls", type=int, default=50)
    args = p.parse_args(argv)

    from formation_env.core import FormationSim
    from formation_env.presets import get_preset
    from formation_env.warmup import warm_up
    from training.benchmarks.physics_blocks import accumulators, kernel_block, reference_block

    print(f"compile/load: {warm_up(None):.2f} s")
    cfg = get_preset(args.preset)
    b, f = args.batch, cfg.num_followers
    rng = np.random.default_rng(0)
    commands = rng.uniform(-10, 10, (args.calls, b, f, 2))
    results = {}
    blocks: tuple[tuple[str, Callable[..., Any]], ...] = (
        ("numpy", reference_block),
        ("kernel", kernel_block),
        ("kernel, threads", functools.partial(kernel_block, parallel=True)),
    )
    for label, block in blocks:
        sim = FormationSim(cfg, batch_size=b)
        sim.reset(np.arange(b))
        acc = accumulators(b, f)
        t0 = time.perf_counter()
        for command in commands:
            block(sim, command, args.substeps, acc)
        wall = time.perf_counter() - t0
        assert sim.state is not None
        results[label] = sim.state.followers.copy()
        rate = b * f * args.substeps * args.calls / wall
        print(f"{label:16s} {rate:10.3g} robot-sub-steps/s")
    diff = np.abs(results["numpy"] - results["kernel"]).max()
    print(
        f"max |follower state difference| numpy vs kernel: {diff:.3g}; kernel vs threads: "
        f"{np.abs(results['kernel'] - results['kernel, threads']).max():.3g}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
