"""Sensing alone: the compiled perception.sense (``fast=True``) vs the numpy path.

    python -m training.benchmarks.sense_kernel [--min-time 0.5] [--steps 3]

Per-call wall time of ``perception.sense`` on both paths at (B, F) = (1, 3), (64, 3),
(1024, 16), (64, 64), on a state reached by a few env steps of the PPC (calls
interleaved path by path, best of several repeats), the speed-up, and the largest
difference of the two records on that state. The compiled path at large batch splits the
environments over threads (B * F >= jit.PARALLEL_MIN_ROBOTS); its serial time is
printed beside. Not part of the test run; prints machine, package versions and the load
average, since the machine is shared (compare ratios within one run).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import functools
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from training.benchmarks.common import version


def _version(module: str) -> str:
    return version(module) or "not installed"


def _per_call(fn: Callable[[], Any], min_time: float, repeats: int = 5) -> float:
    """Best over ``repeats`` of the mean wall time of ``fn`` over >= min_time / repeats."""
    fn()
    n = 1
    while True:  # calls per repeat
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        wall = time.perf_counter() - t0
        if wall >= min_time / repeats:
            break
        n *= 2
    best = wall / n
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def _case(name: str, batch: int) -> tuple[str, Any]:
    from formation_env.presets import get_preset, wedge

    if name.startswith("wedge"):
        f = int(name[len("wedge") :])
        return f"default, wedge({f})", get_preset("default").replace(
            formation=wedge(f), **{"faults.kind": "none"}
        )
    return name, get_preset(name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--min-time", type=float, default=0.5, help="seconds per path and size")
    p.add_argument("--steps", type=int, default=3, help="env steps before measuring")
    args = p.parse_args(argv)

    from formation_env import perception
    from formation_env.compiled import jit
    from formation_env.compiled import sensing as perception_kernel
    from formation_env.core import FormationSim
    from formation_env.warmup import warm_up

    load0 = os.getloadavg()[0]
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"{platform.platform()}; Python {platform.python_version()}, numpy "
        f"{_version('numpy')}, numba {_version('numba')}; kernel threads {jit.THREADS}"
    )
    print(f"load average at start: {load0:.2f}")
    if not jit.AVAILABLE:
        print("numba unavailable (or FORMATION_ENV_DISABLE_NUMBA set): nothing to compare")
        return 1
    print(f"compile/load of the compiled paths: {warm_up():.2f} s")
    print()
    print(
        f"{'scenario':22s} {'B':>5s} {'F':>3s} {'numpy [us]':>11s} {'fast [us]':>10s} "
        f"{'serial [us]':>12s} {'speed-up':>9s} {'max diff':>9s}"
    )
    cases = [("default", 1), ("obstacles", 1), ("default", 64), ("large", 1024), ("wedge64", 64)]
    for name, b in cases:
        label, cfg = _case(name, b)
        sim = FormationSim(cfg, batch_size=b, controller="ppc")
        sim.reset(np.arange(b))
        for _ in range(args.steps):
            sim.step(np.zeros((b, cfg.num_followers, 2)))
        st = sim.state
        assert st is not None
        poses, vel = sim.robot_arrays()
        inputs = (cfg, st.time, poses, vel, st.episode.obstacles, sim.parents)
        held = copy.deepcopy(st.held)
        seeds, ticks = st.episode.seeds, st.ticks

        # this case's arguments bound now (the calls are timed in this iteration only)
        args_now = (*inputs, held, seeds, ticks)
        numpy_path = functools.partial(perception.sense, *args_now)
        fast_path = functools.partial(perception.sense, *args_now, fast=True)
        serial_path = functools.partial(perception_kernel.sense_compiled, *args_now, parallel=False)

        t_np = _per_call(numpy_path, args.min_time)
        t_fast = _per_call(fast_path, args.min_time)
        t_serial = _per_call(serial_path, args.min_time)
        ref = perception.sense(*inputs, copy.deepcopy(st.held), seeds, ticks)
        got = perception.sense(*inputs, copy.deepcopy(st.held), seeds, ticks, fast=True)
        diff = 0.0
        for field in dataclasses.fields(ref):
            x, y = getattr(ref, field.name), getattr(got, field.name)
            if x.dtype == bool:
                diff = max(diff, float(np.any(x != y)))
            elif x.size:
                diff = max(diff, float(np.max(np.abs(x - y) / (1.0 + np.abs(x)))))
        print(
            f"{label:22s} {b:5d} {cfg.num_followers:3d} {1e6 * t_np:11.1f} "
            f"{1e6 * t_fast:10.1f} {1e6 * t_serial:12.1f} {t_np / t_fast:8.1f}x "
            f"{diff:9.2g}",
            flush=True,
        )
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
