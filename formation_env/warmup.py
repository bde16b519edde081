"""Compile (or load from numba's on-disk cache) the compiled paths ahead of a run.

The first use of each compiled function in a process compiles it, or loads it from the
cache in ``__pycache__`` (or ``NUMBA_CACHE_DIR``) when an earlier process compiled it: the
first run after an install pays ~35 s of compiling on a 2-core machine, later processes
~0.3 s of loading. :func:`warm_up` pays that up front, on a tiny batch, so that a benchmark
or a training run measures only steady-state steps and a demo can say where its time
went; ``formation warmup`` runs it from the command line (e.g. in an image build, after
``pip install``).
"""

from __future__ import annotations

import time

import numpy as np

from formation_env.compiled import jit


def warm_up(controller: str | None = "ppc") -> float:
    """Run one env step of an obstacle scenario on the compiled path (physics only when
    ``controller`` is None; with the named controller's compiled env step otherwise), its
    lambda_2 and its infos; returns the wall time [s] (0.0 without numba)."""
    if not jit.AVAILABLE:
        return 0.0
    from formation_env.adapters.info import step_arrays
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    t0 = time.perf_counter()
    mode = "torque" if controller is None else "residual"
    sim = FormationSim(
        get_preset("obstacles", **{"action.mode": mode}),
        batch_size=1,
        controller=controller,
        fast=True,
    )
    sim.reset(0)
    out = sim.step(np.zeros((1, sim.num_followers, 2)))
    step_arrays(sim, out)  # the infos, lambda_2 among them
    return time.perf_counter() - t0


__all__ = ["warm_up"]
