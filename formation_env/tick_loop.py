"""The controller ticks and physics sub-steps of one env step of
:class:`~formation_env.core.FormationSim`, when no compiled env step runs them
(:mod:`formation_env.fast_step`): per tick a fresh :class:`~formation_env.sensing.Sensing`
record, the inner controller and its command, then the numpy sub-steps
(:mod:`formation_env.substeps`) or one compiled physics block
(:func:`formation_env.compiled.physics.run_physics`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from formation_env.compiled.env_step import ResidualArgs
from formation_env.compiled.physics import run_physics
from formation_env.metrics import StepEvents
from formation_env.sensing import Sensing
from formation_env.substeps import substep

if TYPE_CHECKING:
    from formation_env.engine import Simulator


def _residual_at(residual: ResidualArgs, fraction: float) -> np.ndarray:
    """The residual torque (B, F, 2) [N m] of a tick (compiled.env_step.command_into
    computes the same)."""
    start, end, linear = residual
    return start + (end - start) * fraction if linear else end


def write_offsets(sensing: Sensing, path: tuple[np.ndarray, np.ndarray] | None, k: int) -> None:
    """Write tick ``k`` of an offset path (reference.offset_path) into the record's offset
    fields, in place (compiled.env_step.reference_into on the compiled path); nothing
    outside reference mode (``path`` None)."""
    if path is None:
        return
    offset, rate = path[0][k], path[1][k]
    sensing.distance_offset[...] = offset[..., 0]
    sensing.bearing_offset[...] = offset[..., 1]
    sensing.distance_offset_rate[...] = rate[..., 0]
    sensing.bearing_offset_rate[...] = rate[..., 1]


def step_ticks(
    simulator: Simulator,
    a: np.ndarray,
    events: StepEvents,
    residual: ResidualArgs | None,
    path: tuple[np.ndarray, np.ndarray] | None,
    physics: Any,
    ranges: list[tuple[int, int]] | None = None,
) -> None:
    """The controller ticks and physics sub-steps of one env step of ``simulator`` under
    the action ``a`` (B, F, 2) (torque mode) or the ``residual`` of an inner loop, with
    the reference ``path`` (reference mode: offsets and rates (n_ticks + 1, B, F, 2),
    :func:`formation_env.reference.offset_path`), accumulating ``events``: numpy
    sub-steps, or with ``physics`` (the compiled record, ``fast_step.physics_args``) one
    compiled physics call per tick (per env step without an inner loop). ``ranges``: the
    compiled physics advances only these runs ``(lo, hi)`` of environments; the numpy
    sub-steps and the controller compute every row (the caller restores the others,
    :class:`formation_env.active.Frozen`)."""
    st = simulator.require_state()
    cfg = simulator.config
    sim, act = cfg.sim, cfg.action
    tau_max = act.torque_limit
    n_ticks = sim.substeps // sim.controller_every
    if not simulator.uses_controller:
        command_fixed = tau_max * a
        if act.saturate:
            command_fixed = np.clip(command_fixed, -tau_max, tau_max)
    block = (
        (sim.controller_every if simulator.uses_controller else sim.substeps)
        if physics is not None
        else 1
    )
    for sub in range(0, sim.substeps, block):
        if residual is not None and sub % sim.controller_every == 0:
            # at sub == 0 the record made at the end of the last step (or at reset)
            # describes exactly this state
            sensing = (
                simulator.last_sensing
                if sub == 0 and simulator.last_sensing is not None
                else simulator.sense_now()
            )
            k = sub // sim.controller_every
            write_offsets(sensing, path, k)
            st.inner_torque = np.asarray(
                simulator.controller.step(sensing, sim.controller_dt), dtype=np.float64
            )
            command = st.inner_torque + _residual_at(residual, (k + 1) / n_ticks)
            if act.saturate:
                command = np.clip(command, -tau_max, tau_max)
        elif not simulator.uses_controller:
            command = command_fixed
        if physics is not None:
            run_physics(physics, command, block, ranges=ranges)
            continue
        command = substep(cfg, simulator.parents, st, command, events)


__all__ = ["step_ticks", "write_offsets"]
