"""Helpers shared by the benchmark sections: the machine record, the simulator under
test, the timing loops, the report's tables and the command line of a section run alone.

Every number of one run is measured on the same machine in the same process (or a child
of it), so compare ratios within one run; the absolute rates move with the machine's
load, which is recorded (``load_average``).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from training.common.formatting import fmt_rate
from training.common.jsonio import dump_json
from training.common.provenance import git_head


# --------------------------------------------------------------------------- the machine
def log(msg: str) -> None:
    """A progress line on stderr (the report goes to stdout)."""
    print(msg, file=sys.stderr, flush=True)


def load_average() -> float:
    """The 1-minute load average (NaN where the platform has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:  # pragma: no cover
        return float("nan")


def version(module: str) -> str | None:
    """The installed version of distribution ``module``, or None."""
    try:
        from importlib.metadata import version as _version

        return _version(module)
    except Exception:
        return None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def kernel_threads() -> int | None:
    """Threads of the compiled kernels (None without numba)."""
    from formation_env.compiled import jit

    return jit.THREADS if jit.AVAILABLE else None


def machine_info() -> dict[str, Any]:
    """Machine, interpreter and package versions."""
    import formation_env

    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "formation_env": formation_env.__version__,
        "git_commit": git_head(timeout=5),
        "packages": {
            name: version(name)
            for name in (
                "numpy",
                "numba",
                "torch",
                "stable-baselines3",
                "gymnasium",
                "pettingzoo",
                "vmas",
            )
        },
        "kernel_threads": kernel_threads(),
        "load_average_start": load_average(),
    }


# --------------------------------------------------------------------------- what is measured
def ppc_available() -> bool:
    """Whether the PPC can be imported (``baselines``)."""
    try:
        import baselines.ppc  # noqa: F401
    except Exception:
        return False
    return True


def ppc_or_none() -> str | None:
    """The inner loop the benchmarks use: the PPC, or None (zero torque) without it."""
    return "ppc" if ppc_available() else None


def has_fast() -> bool:
    """Whether the compiled (numba) path is available."""
    from formation_env.compiled import jit

    return jit.AVAILABLE


def make_sim(cfg: Any, batch: int, controller: Any, fast: bool | None) -> Any:
    """FormationSim on the compiled (fast=True) or numpy (False) path; None = default."""
    from formation_env.core import FormationSim

    if fast is None:
        return FormationSim(cfg, batch_size=batch, controller=controller)
    return FormationSim(cfg, batch_size=batch, controller=controller, fast=fast)


def with_engine(env: Any, fast: bool | None, controller: Any) -> None:
    """Rebuild the simulator of an adapter ``env`` (``env.sim``: the adapters always
    build theirs with ``fast="auto"``) with the chosen engine: the compiled one when
    ``fast``, numpy when False, unchanged when None. The engine is chosen when a simulator
    is built, so a benchmark of both paths builds one of each."""
    if fast is None or env.sim.fast == fast:
        return
    from formation_env.core import FormationSim

    sim = env.sim
    env.sim = FormationSim(sim.config, sim.batch_size, controller, fast=fast)


def paths() -> list[tuple[str, bool | None]]:
    """(label, fast flag) of the paths to measure."""
    if has_fast():
        return [("fast", True), ("numpy", False)]
    return [("numpy", None)]


# --------------------------------------------------------------------------- timing
@contextlib.contextmanager
def gc_off(collect: bool = True) -> Iterator[None]:
    """The garbage collector off (after a collection) for a timed block."""
    if collect:
        gc.collect()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()


def run_steps(sim: Any, steps: int, seed0: int = 10_000, collect: bool = True) -> float:
    """Wall time of ``steps`` env steps of ``sim`` with zero actions (done environments are
    reset in between; resets are included, as in training)."""
    action = np.zeros((sim.batch_size, sim.num_followers, 2))
    next_seed = seed0
    with gc_off(collect):
        t0 = time.perf_counter()
        for _ in range(steps):
            done = sim.state.done
            if done.any():
                n = int(done.sum())
                sim.reset(np.arange(next_seed, next_seed + n), mask=done.copy())
                next_seed += n
            sim.step(action)
        return time.perf_counter() - t0


def measure(sim: Any, min_time: float, min_steps: int = 2) -> tuple[int, float]:
    """(env steps, wall time) of stepping ``sim`` until at least ``min_time`` seconds and
    ``min_steps`` steps have passed (growing chunks, so the clock is read rarely)."""
    steps, wall, chunk = 0, 0.0, 1
    while wall < min_time or steps < min_steps:
        wall += run_steps(sim, chunk, seed0=10_000 + steps * sim.batch_size)
        steps += chunk
        chunk = min(2 * chunk, 64)
    return steps, wall


def measure_new(
    cfg: Any, batch: int, controller: Any, fast: bool | None, min_time: float
) -> tuple[int, float]:
    """:func:`measure` of a new simulator (seeds 0 .. batch - 1, one env step taken first,
    so the timed steps run warm)."""
    sim = make_sim(cfg, batch, controller, fast)
    sim.reset(np.arange(batch))
    run_steps(sim, 1)
    return measure(sim, min_time)


def best_wall(fn: Callable[[], Any], min_time: float, repeats: int = 5) -> float:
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


# --------------------------------------------------------------------------- the report
def table(header: list[str], rows: list[list[Any]]) -> str:
    """A markdown table; every cell through :func:`training.common.formatting.fmt_rate`."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt_rate(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


# --------------------------------------------------------------------------- standalone use
def script_main(
    doc: str | None,
    run: Callable[..., dict[str, Any]],
    markdown: Callable[[dict[str, Any]], str],
    argv: list[str] | None = None,
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
    run_kwargs: Callable[[argparse.ArgumentParser, argparse.Namespace], dict[str, Any]]
    | None = None,
) -> int:
    """The command line of a section run on its own: ``[--quick] [--json FILE]`` (plus its
    own options), the section's markdown on stdout, its numbers as JSON."""
    p = argparse.ArgumentParser(description=(doc or "").split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    if add_arguments is not None:
        add_arguments(p)
    p.add_argument("--json", metavar="FILE")
    args = p.parse_args(argv)
    kwargs = run_kwargs(p, args) if run_kwargs is not None else {}
    res = run(args.quick, **kwargs)
    print(markdown(res))
    if args.json:
        dump_json(res, args.json)
    return 0


__all__ = [
    "best_wall",
    "cpu_model",
    "gc_off",
    "has_fast",
    "kernel_threads",
    "load_average",
    "log",
    "machine_info",
    "make_sim",
    "measure",
    "measure_new",
    "paths",
    "ppc_available",
    "ppc_or_none",
    "run_steps",
    "script_main",
    "table",
    "version",
]
