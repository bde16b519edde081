"""Compile (or load from numba's on-disk cache) the compiled paths before timing them.

The first use of each compiled function in a process compiles it, or loads it from the
cache in ``__pycache__`` when an earlier process compiled it. :func:`warm_up` pays that
once, on a tiny batch, so a benchmark or a training run measures only steady-state steps.
"""

from __future__ import annotations

import time

import numpy as np

from formation_env.compiled import jit


def warm_up(controller: str | None = "ppc") -> float:
    """Run one env step of the default scenario on the compiled path (physics only when
    ``controller`` is None; with the named controller's compiled env step otherwise);
    returns the wall time [s] (0.0 without numba)."""
    if not jit.AVAILABLE:
        return 0.0
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    t0 = time.perf_counter()
    mode = "torque" if controller is None else "residual"
    sim = FormationSim(get_preset("obstacles", **{"action.mode": mode}), batch_size=1,
                       controller=controller, fast=True)
    sim.reset(0)
    sim.step(np.zeros((1, sim.num_followers, 2)))
    return time.perf_counter() - t0


__all__ = ["warm_up"]
