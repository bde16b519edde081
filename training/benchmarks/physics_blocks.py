"""The physics of one controller tick on either path, for comparing them on the same state.

:func:`reference_block` runs ``n_sub`` numpy sub-steps (``formation_env.substeps``, the
reference) and :func:`kernel_block` the same sub-steps through the compiled physics
(``formation_env.compiled.physics``), each under a held command and updating the step
statistics ``acc`` (:func:`accumulators`) in place. Used by
:mod:`training.benchmarks.kernel_vs_numpy` (their speed) and by
``tests/env/test_kernels.py`` (their agreement).
"""

from __future__ import annotations

import numpy as np

from formation_env.compiled.physics import episode_arrays, run_physics
from formation_env.core import FormationSim
from formation_env.fast_step import physics_args
from formation_env.metrics import StepEvents
from formation_env.substeps import substep


def accumulators(b: int, f: int) -> StepEvents:
    """Zeroed step statistics of ``b`` environments of ``f`` followers."""
    return StepEvents.zeros(b, f)


def reference_block(sim: FormationSim, command: np.ndarray, n_sub: int, acc: StepEvents) -> None:
    """``n_sub`` numpy sub-steps (formation_env.substeps, the reference) under a held
    command (with an inner loop: a command zeroed by a divergence stays zero until the
    block ends, as in the simulator's loop)."""
    assert sim.state is not None
    for _ in range(n_sub):
        used = substep(sim.config, sim.parents, sim.state, command, acc)
        if sim.uses_controller:
            command = used


def kernel_block(
    sim: FormationSim,
    command: np.ndarray,
    n_sub: int,
    acc: StepEvents,
    parallel: bool | None = None,
) -> None:
    """The same sub-steps by the compiled physics (formation_env.compiled.physics)."""
    assert sim.state is not None
    args = physics_args(
        sim.config,
        sim.parents,
        sim.state,
        episode_arrays(sim.state.episode),
        acc,
        zero_persists=sim.uses_controller,
    )
    run_physics(args, command, n_sub, parallel=parallel)


__all__ = ["accumulators", "kernel_block", "reference_block"]
