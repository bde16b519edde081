"""The simulator's two engines, chosen once when a :class:`~formation_env.core.FormationSim`
is built: :class:`NumpyEngine` (the reference: numpy throughout) and
:class:`CompiledEngine` (numba: the physics, the sensing, and a controller's fused env step).

An engine does what differs between them in a step and at a reset; the core does the rest
in one path (the action, the inner loop's plan, the statistics, the step's outputs):

- ``robot_arrays(sim)``: poses (B, N, 3) and velocities (B, N, 2) of every robot (0 = the
  root leader) now;
- ``sense(sim, poses, vel)``: the :class:`~formation_env.sensing.Sensing` record of now (it
  updates the held measurement, ``sim.state.held``);
- ``advance(sim, a, events, residual, reference, mask)``: the physics sub-steps and the
  controller ticks of one env step (of only the environments where ``mask`` (B,) is True,
  when given), accumulating ``events``; returns the end-of-step robot arrays, the record of
  the end of the step and the commanded offsets reached (reference mode; else None);
- the end-of-step quantities, each a numpy function or its compiled mirror:
  ``observe(sim, sensing, inner_torque, size)`` the observations (B, F, size) float32,
  ``distance_bearing(sim, poses)`` the true distances [m] and bearings [rad] (B, F),
  ``fault_state(sim)`` the effectiveness and bias (B, F, 2) of now,
  ``follower_poses(sim, poses)`` each follower's pose and its leader's (B, F, 3),
  ``connectivity(positions, comm_range)`` lambda_2 of the range graph (B,);
- ``forget()``: drop what it caches between calls (a pickle carries none of it).

Both give the same results to rounding (``tests/env/test_golden.py`` runs recorded
episodes on both); each is bit for bit the same from run to run on one machine.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from formation_env.active import Frozen
from formation_env.compiled import jit
from formation_env.compiled.env_step import ReferenceArgs, ResidualArgs
from formation_env.compiled.faults import fault_state
from formation_env.compiled.geometry import distance_bearing_block
from formation_env.compiled.geometry import follower_poses as follower_poses_block
from formation_env.compiled.physics import EpisodeArrays, episode_arrays, robot_arrays
from formation_env.compiled.sensing import SensingBuffers, record
from formation_env.config import EnvConfig
from formation_env.events import algebraic_connectivity
from formation_env.fast_step import fused_step, physics_args, sense_buffers
from formation_env.geometry import distance_bearing, wrap_angle
from formation_env.leader import leader_velocity
from formation_env.metrics import StepEvents
from formation_env.observation import observe
from formation_env.perception import sense
from formation_env.reference import offset_path
from formation_env.sensing import Sensing
from formation_env.state import SimState
from formation_env.tick_loop import step_ticks, write_offsets


class Simulator(Protocol):
    """What an engine reads of the simulator that runs it
    (:class:`~formation_env.core.FormationSim`; the engines sit below the core and never
    import it)."""

    config: EnvConfig
    parents: np.ndarray
    axle_offset: float
    batch_size: int
    uses_controller: bool
    controller: Any
    last_sensing: Sensing | None
    resets: int

    def require_state(self) -> SimState: ...

    def robot_arrays(self) -> tuple[np.ndarray, np.ndarray]: ...

    def sense_now(
        self, poses: np.ndarray | None = None, vel: np.ndarray | None = None
    ) -> Sensing: ...


Advanced = tuple[np.ndarray, np.ndarray, Sensing, "np.ndarray | None"]
"""What :meth:`advance` returns: poses, velocities, the record and the offsets reached."""


def _offsets_path(
    sim: Simulator, reference: ReferenceArgs | None
) -> tuple[np.ndarray, np.ndarray] | None:
    """Reference mode on a tick-by-tick path: the commanded offsets and their rates at
    every tick of the step ((n_ticks + 1, B, F, 2) each, :func:`reference.offset_path`)."""
    if reference is None or not reference.enabled:
        return None
    sim_cfg = sim.config.sim
    n_ticks = sim_cfg.substeps // sim_cfg.controller_every
    return offset_path(
        reference.start,
        reference.target,
        reference.rates,
        reference.gain,
        sim_cfg.controller_dt,
        n_ticks,
    )


def _reached(
    reference: ReferenceArgs | None, path: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray | None:
    """The commanded offsets at the end of the step (None outside reference mode)."""
    if reference is None or not reference.enabled:
        return None
    return reference.current if path is None else path[0][-1]


class NumpyEngine:
    """The numpy reference engine: every sub-step (:mod:`formation_env.substeps`), every
    controller tick and the sensing in numpy, over the whole batch (a step over an active
    mask writes the inactive rows back, :class:`formation_env.active.Frozen`)."""

    compiled = False

    def robot_arrays(self, sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
        st = sim.require_state()
        v, w = leader_velocity(st.episode.leader, st.time)
        poses = np.concatenate([st.leader_pose[:, None, :], st.followers[:, :, :3]], axis=1)
        vel = np.concatenate(
            [np.stack([v, w], axis=-1)[:, None, :], st.followers[:, :, 3:]], axis=1
        )
        return poses, vel

    def sense(self, sim: Simulator, poses: np.ndarray, vel: np.ndarray) -> Sensing:
        st = sim.require_state()
        return sense(
            sim.config,
            st.time,
            poses,
            vel,
            st.episode.obstacles,
            sim.parents,
            st.held,
            st.episode.seeds,
            st.ticks,
        )

    def advance(
        self,
        sim: Simulator,
        a: np.ndarray,
        events: StepEvents,
        residual: ResidualArgs | None,
        reference: ReferenceArgs | None,
        mask: np.ndarray | None,
    ) -> Advanced:
        frozen = None if mask is None else Frozen(sim, ~mask)  # every row is computed
        return _by_ticks(sim, a, events, residual, reference, frozen, None, None)

    def observe(
        self, sim: Simulator, sensing: Sensing, inner_torque: np.ndarray, size: int
    ) -> np.ndarray:
        return observe(sim.config, sensing, inner_torque, fast=False, size=size)

    def distance_bearing(self, sim: Simulator, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return distance_bearing(poses[:, sim.parents], poses[:, 1:], sim.axle_offset)

    def fault_state(self, sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
        st = sim.require_state()
        eff, bias = st.episode.faults.evaluate(st.time)
        return eff, bias

    def follower_poses(self, sim: Simulator, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pose = poses.copy()  # (B, N, 3), robot 0 = root leader
        pose[..., 2] = wrap_angle(pose[..., 2])
        return pose[:, 1:], pose[:, sim.parents]

    def connectivity(self, positions: np.ndarray, comm_range: float) -> np.ndarray:
        return algebraic_connectivity(positions, comm_range, fast=False)

    def forget(self) -> None:
        pass


def _by_ticks(
    sim: Simulator,
    a: np.ndarray,
    events: StepEvents,
    residual: ResidualArgs | None,
    reference: ReferenceArgs | None,
    frozen: Frozen | None,
    physics: Any,
    ranges: list[tuple[int, int]] | None,
) -> Advanced:
    """A step tick by tick (:func:`formation_env.tick_loop.step_ticks`; ``physics``: the
    compiled physics record, None for numpy sub-steps), the ``frozen`` rows written back,
    then the robot arrays, a fresh record with the offsets of the step's end written in,
    and the offsets reached."""
    path = _offsets_path(sim, reference)
    step_ticks(sim, a, events, residual, path, physics, ranges)
    if frozen is not None:
        frozen.restore(sim, events)
    poses, vel = sim.robot_arrays()
    sensing = sim.sense_now(poses, vel)
    n_ticks = sim.config.sim.substeps // sim.config.sim.controller_every
    write_offsets(sensing, path, n_ticks)
    return poses, vel, sensing, _reached(reference, path)


class CompiledEngine:
    """The numba engine (:mod:`formation_env.compiled`): a controller offering
    ``compiled_env_step()`` runs the whole env step in one compiled call
    (:mod:`formation_env.fast_step`); any other controller ticks from Python between
    compiled physics blocks. A step over an active mask computes only the runs of active
    environments (the Python controller's rows are written back)."""

    compiled = True

    def __init__(self) -> None:
        self._episode: tuple[tuple[int, ...], EpisodeArrays] | None = None
        self._buffers: tuple[Sensing, SensingBuffers] | None = None

    def forget(self) -> None:
        self._episode = None
        self._buffers = None

    def episode_arrays(self, sim: Simulator) -> EpisodeArrays:
        """The episode data of the compiled kernels, built once per reset (keyed on the
        reset count and the identity of every source array: a partial reset writes new
        episodes into the same arrays, but the stacked plant coefficients are a copy)."""
        ep = sim.require_state().episode
        key = (
            sim.resets,
            id(ep),
            id(ep.leader),
            id(ep.faults),
            id(ep.disturbance),
            id(ep.plant),
            id(ep.obstacles),
        )
        if self._episode is None or self._episode[0] != key:
            self._episode = (key, episode_arrays(ep))
        return self._episode[1]

    def robot_arrays(self, sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
        st = sim.require_state()
        b, f = st.followers.shape[:2]
        poses, vel = np.empty((b, f + 1, 3)), np.empty((b, f + 1, 2))
        robot_arrays(
            0,
            b,
            jit.contiguous(st.time),
            jit.contiguous(st.leader_pose),
            jit.contiguous(st.followers),
            self.episode_arrays(sim).leader,
            poses,
            vel,
        )
        return poses, vel

    def sense(self, sim: Simulator, poses: np.ndarray, vel: np.ndarray) -> Sensing:
        buffers = sense_buffers(sim.config, sim.parents, sim.require_state(), poses, vel)
        s = record(sim.require_state().time, buffers)
        self._buffers = (s, buffers)  # the fused step starts from these
        return s

    def observe(
        self, sim: Simulator, sensing: Sensing, inner_torque: np.ndarray, size: int
    ) -> np.ndarray:
        return observe(sim.config, sensing, inner_torque, fast=True, size=size)

    def distance_bearing(self, sim: Simulator, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, f = poses.shape[0], poses.shape[1] - 1  # one compiled call: ~1 us against ~19 us
        distance, bearing = np.empty((b, f)), np.empty((b, f))
        distance_bearing_block(
            jit.contiguous(poses), sim.parents, float(sim.axle_offset), distance, bearing
        )
        return distance, bearing

    def fault_state(self, sim: Simulator) -> tuple[np.ndarray, np.ndarray]:
        st = sim.require_state()
        b, f = st.followers.shape[:2]
        eff, bias = np.empty((b, f, 2)), np.empty((b, f, 2))
        fault_state(jit.contiguous(st.time), self.episode_arrays(sim).faults, eff, bias)
        return eff, bias

    def follower_poses(self, sim: Simulator, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, f = poses.shape[0], poses.shape[1] - 1  # one compiled call, not ~8 numpy ones
        pose, leader_pose = np.empty((b, f, 3)), np.empty((b, f, 3))
        follower_poses_block(jit.contiguous(poses), sim.parents, pose, leader_pose)
        return pose, leader_pose

    def connectivity(self, positions: np.ndarray, comm_range: float) -> np.ndarray:
        return algebraic_connectivity(positions, comm_range, fast=True)

    def advance(
        self,
        sim: Simulator,
        a: np.ndarray,
        events: StepEvents,
        residual: ResidualArgs | None,
        reference: ReferenceArgs | None,
        mask: np.ndarray | None,
    ) -> Advanced:
        cfg = sim.config
        st = sim.require_state()
        physics = physics_args(
            cfg, sim.parents, st, self.episode_arrays(sim), events, sim.uses_controller
        )
        ranges = None if mask is None else jit.active_ranges(mask)
        compiled = None  # a controller with a compiled env step: the whole loop in one call
        if sim.uses_controller and cfg.sim.substeps % cfg.sim.controller_every == 0:
            hook = getattr(sim.controller, "compiled_env_step", None)
            compiled = hook() if hook is not None else None
        if compiled is not None:
            assert residual is not None and reference is not None
            cached = self._buffers
            if cached is not None and cached[0] is sim.last_sensing:
                prev = cached[1]
            else:  # the last record came from elsewhere: sense it again, into buffers
                prev = sense_buffers(cfg, sim.parents, st, *self.robot_arrays(sim))
            poses, vel, cur = fused_step(
                cfg, st, physics, compiled, sim.controller, residual, reference, prev, ranges
            )
            sensing = record(st.time, cur)
            self._buffers = (sensing, cur)
            return poses, vel, sensing, _reached(reference, None)
        frozen = None  # a Python controller computes every row: written back after
        if mask is not None and sim.uses_controller:
            frozen = Frozen(sim, ~mask, ("inner_torque", "held"))
        return _by_ticks(sim, a, events, residual, reference, frozen, physics, ranges)


Engine = NumpyEngine | CompiledEngine


def make_engine(fast: bool) -> Engine:
    """The compiled engine when ``fast`` (numba is then required), else numpy."""
    return CompiledEngine() if fast else NumpyEngine()


__all__ = ["CompiledEngine", "Engine", "NumpyEngine", "make_engine"]
