"""The batched simulator: state arrays over (batch, robot), one code path for 1 or 4096 envs.

One :meth:`FormationSim.step` is one policy step (``sim.env_dt``): ``substeps`` RK4
physics sub-steps; the inner-loop controller runs every ``controller_every`` sub-steps
on a fresh :class:`Sensing` record; faults are evaluated at the start of each sub-step;
collisions, obstacle clearance and connectivity are checked after every sub-step.

Commanded torque: ``torque`` mode tau = tau_max * action; ``residual`` mode
tau = tau_inner + residual_scale * tau_max * action (the residual held for the env step).
Saturation (optional) clips the sum to [-tau_max, tau_max]. Applied torque (3)-(4):
tau_f = rho * tau + zeta.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np

from formation_env import fused as fused_module
from formation_env import kernels, perception_kernel
from formation_env.config import EnvConfig
from formation_env.controller import ControllerContext, InnerController, ZeroController
from formation_env.dynamics import rk4_followers, rk4_leader
from formation_env.events import algebraic_connectivity, compute_events
from formation_env.formation import desired
from formation_env.geometry import distance_bearing, wrap_angle
from formation_env.leader import leader_velocity
from formation_env.observation import observation_size, observe, reward
from formation_env.perception import HeldMeasurement, sense
from formation_env.scenario import EpisodeBatch, sample_batch
from formation_env.sensing import Sensing

DIVERGENCE_LIMIT = 1e6
"""|state| above this (m, rad, m/s, rad/s) counts as a numerical blow-up."""


@dataclass
class EpisodeStats:
    """Running per-episode accumulators (arrays over (B, F) unless noted), read by the
    evaluation to build the metrics of contract.md."""

    substeps: np.ndarray  # (B,) physics sub-steps so far
    torque_sq_sum: np.ndarray  # (B, F, 2) sum of applied torque^2 [N^2 m^2]
    torque_variation: np.ndarray  # (B, F, 2) sum |delta applied torque| [N m]
    steady_substeps: np.ndarray  # (B,) sub-steps in the steady-state window
    steady_distance_sq: np.ndarray  # (B, F) sum of distance error^2 in the window
    steady_bearing_sq: np.ndarray  # (B, F) sum of bearing error^2 in the window
    min_clearance: np.ndarray  # (B, F) min obstacle clearance [m]
    ever_disconnected: np.ndarray  # (B, F) bool
    ever_collided: np.ndarray  # (B, F) bool, robot-robot
    ever_obstacle_hit: np.ndarray  # (B, F) bool
    peak_torque: np.ndarray  # (B, F) max |applied torque| [N m]
    diverged: np.ndarray  # (B,) bool: the closed loop blew up numerically (see core.step)

    @staticmethod
    def zeros(b: int, f: int) -> "EpisodeStats":
        return EpisodeStats(
            substeps=np.zeros(b, dtype=np.int64), torque_sq_sum=np.zeros((b, f, 2)),
            torque_variation=np.zeros((b, f, 2)), steady_substeps=np.zeros(b, dtype=np.int64),
            steady_distance_sq=np.zeros((b, f)), steady_bearing_sq=np.zeros((b, f)),
            min_clearance=np.full((b, f), np.inf), ever_disconnected=np.zeros((b, f), bool),
            ever_collided=np.zeros((b, f), bool), ever_obstacle_hit=np.zeros((b, f), bool),
            peak_torque=np.zeros((b, f)), diverged=np.zeros(b, bool))


@dataclass
class SimState:
    """Everything that evolves. Robot arrays: leader (B, 3) pose; followers (B, F, 5)."""

    time: np.ndarray  # (B,) [s]
    steps: np.ndarray  # (B,) env steps taken
    ticks: np.ndarray  # (B,) physics sub-steps taken (noise counter)
    leader_pose: np.ndarray  # (B, 3) x, y, theta (CoM)
    followers: np.ndarray  # (B, F, 5) x, y, theta, v, omega
    held: HeldMeasurement
    inner_torque: np.ndarray  # (B, F, 2) last inner-loop output [N m]
    commanded_torque: np.ndarray  # (B, F, 2) last commanded (after saturation) [N m]
    applied_torque: np.ndarray  # (B, F, 2) last applied (after faults) [N m]
    done: np.ndarray  # (B,) bool: terminated or truncated, needs reset
    stats: EpisodeStats
    episode: EpisodeBatch


@dataclass
class StepOutput:
    """Result of one env step. (B, F) arrays unless noted."""

    observation: np.ndarray  # (B, F, obs) float32
    reward: np.ndarray
    cost: np.ndarray  # constraints violated this step (0..3), + 1 if the loop diverged
    terminated: np.ndarray  # (B,)
    truncated: np.ndarray  # (B,)
    collision: np.ndarray  # any robot-robot collision this step
    obstacle_collision: np.ndarray
    connected: np.ndarray  # connected at every sub-step of this step
    obstacle_clearance: np.ndarray  # min over this step [m]
    distance: np.ndarray
    bearing: np.ndarray
    distance_error: np.ndarray
    bearing_error: np.ndarray
    fault_effectiveness: np.ndarray  # (B, F, 2) at the end of the step
    fault_bias: np.ndarray  # (B, F, 2)
    funnel_violation: np.ndarray  # controller's sticky flag (False without funnels)
    diverged: np.ndarray  # (B,) numerical blow-up this step: state frozen, env terminated
    extras: dict[str, Any] = field(default_factory=dict)
    positions: np.ndarray | None = None  # (B, N, 2) robot centres at the end of the step [m]
    comm_range: float = float("inf")  # D [m]
    fast: bool = False  # lambda_2 by the compiled solver (events.algebraic_connectivity)

    @functools.cached_property
    def algebraic_connectivity(self) -> np.ndarray:
        """(B,) lambda_2 of the range graph at the end of the step (events.py), computed
        on first access: an eigenvalue problem per environment that training loops never
        read."""
        if self.positions is None:
            return np.zeros(self.reward.shape[0])
        return algebraic_connectivity(self.positions, self.comm_range, fast=self.fast)


def _assign(dst: Any, src: Any, mask: np.ndarray) -> None:
    """Write batched arrays of ``src`` into ``dst`` where ``mask`` (B,) is True."""
    if is_dataclass(dst):
        for f in fields(dst):
            _assign_field(dst, f.name, getattr(src, f.name), mask)
    elif isinstance(dst, dict):
        for key in dst:
            dst[key][mask] = src[key]


def _assign_field(obj: Any, name: str, src: Any, mask: np.ndarray) -> None:
    cur = getattr(obj, name)
    if isinstance(cur, np.ndarray):
        cur[mask] = src
    else:
        _assign(cur, src, mask)


def _resolve_controller(controller: Any, context: ControllerContext) -> InnerController:
    if controller is None:
        return ZeroController(context)
    if isinstance(controller, str):
        from baselines import make_controller  # the reference controllers live there

        return make_controller(controller, context)
    if not isinstance(controller, InnerController):
        raise ValueError("controller must be None, a baseline name, or an object with "
                         f"reset(mask, sensing), step(sensing, dt) and funnel_violation; got {controller!r}")
    return controller


def _set_fast(controller: Any, fast: bool) -> None:
    """Switch a controller (and the controller it wraps, ``.inner``) with a compiled step
    (attribute ``fast``) to the simulator's choice of path."""
    if hasattr(controller, "fast"):
        controller.fast = fast
    inner = getattr(controller, "inner", None)
    if inner is not None:
        _set_fast(inner, fast)


def controller_context(config: EnvConfig) -> ControllerContext:
    """What an inner controller may know of a scenario by design: nominal values only."""
    robot = config.model.robot
    return ControllerContext(
        num_followers=config.num_followers, parents=tuple(config.formation.parents),
        axle_offset=robot.axle_offset, wheel_radius=robot.wheel_radius,
        half_track=robot.half_track, nominal_mass=robot.total_mass,
        nominal_inertia=robot.total_inertia,
        collision_radius=config.sensing.collision_radius,
        comm_range=config.sensing.comm_range, torque_limit=config.action.torque_limit,
        control_period=config.sim.controller_dt)


class FormationSim:
    """Batched leader-follower formation simulator.

    Args:
        config: the scenario.
        batch_size: B environments stepped together.
        controller: inner loop for ``residual`` mode: None (zero torque), a name from
            :func:`baselines.make_controller` (e.g. ``"ppc"``), or an
            :class:`~formation_env.controller.InnerController`. Ignored in ``torque`` mode.
        fast: run the physics sub-steps between controller ticks in the compiled kernel
            of :mod:`formation_env.kernels`, sensing in that of
            :mod:`formation_env.perception_kernel`, and a reference controller given by
            name in its compiled step (same results to rounding): ``"auto"`` when numba is
            installed, True (requires numba), or False (the numpy paths).
    """

    def __init__(self, config: EnvConfig, batch_size: int = 1, controller: Any = None,
                 fast: bool | str = "auto") -> None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig; got {type(config).__name__}")
        if not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1; got {batch_size!r}")
        if fast not in (True, False, "auto"):
            raise ValueError(f"fast must be True, False or 'auto'; got {fast!r}")
        if fast is True and not kernels.AVAILABLE:
            raise ValueError("fast=True needs numba: pip install formation-env[fast]")
        self.fast = kernels.AVAILABLE if fast == "auto" else bool(fast)
        self.config = config
        self.batch_size = int(batch_size)
        self.num_followers = config.num_followers
        self.parents = np.asarray(config.formation.parents, dtype=np.int64)
        self.axle_offset = config.model.robot.axle_offset
        self.context = controller_context(config)
        self.uses_controller = config.action.mode == "residual"
        self.controller = _resolve_controller(controller if self.uses_controller else None,
                                              self.context)
        self._named_controller = isinstance(controller, str)
        if self._named_controller:  # a reference controller built here follows `fast`
            _set_fast(self.controller, self.fast)
        self.obs_size = observation_size(config)
        self.state: SimState | None = None
        self.last_sensing: Sensing | None = None
        self.resets = 0  # reset() calls so far
        self._sense_buffers: tuple[Sensing, tuple[np.ndarray, ...]] | None = None
        self._kernel_episode: Any = None  # kernels._episode_arrays cache

    def set_fast(self, fast: bool) -> None:
        """Switch between the compiled paths and the numpy reference paths (physics, and a
        reference controller this simulator built by name); results agree to rounding."""
        if fast not in (True, False):
            raise ValueError(f"fast must be True or False; got {fast!r}")
        if fast and not kernels.AVAILABLE:
            raise ValueError("fast=True needs numba: pip install formation-env[fast]")
        self.fast = bool(fast)
        if getattr(self, "_named_controller", False):
            _set_fast(self.controller, self.fast)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_kernel_episode"] = None  # a cache (copies of episode arrays)
        state["_sense_buffers"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickle (checkpoints hold the simulator); attributes added since a checkpoint
        was written take their defaults."""
        state.setdefault("fast", kernels.AVAILABLE)
        state.setdefault("resets", 0)
        state.setdefault("_sense_buffers", None)
        state["_kernel_episode"] = None
        self.__dict__.update(state)

    # ------------------------------------------------------------------ reset
    def reset(self, seeds: np.ndarray | list[int] | int, mask: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes from ``seeds`` ((B,) or a scalar for B = 1) where ``mask``
        (B,) is True (all when None). Returns observations (B, F, obs)."""
        b = self.batch_size
        raw = np.asarray(seeds)
        if raw.dtype.kind not in "iu":
            raise ValueError(f"seeds must be integers >= 0; got dtype {raw.dtype} ({seeds!r})")
        seeds_arr = raw.astype(np.int64).reshape(-1)
        if mask is None:
            mask = np.ones(b, dtype=bool)
        mask = np.array(mask, dtype=bool).reshape(-1)  # a copy: callers pass state.done
        if mask.shape != (b,):
            raise ValueError(f"mask must have shape ({b},); got {mask.shape}")
        if self.state is None and not mask.all():
            raise RuntimeError("the first reset must reset every environment (mask all True)")
        n_new = int(mask.sum())
        if seeds_arr.shape not in ((n_new,), (b,)):
            raise ValueError(f"seeds must have {n_new} entries (one per reset environment) "
                             f"or {b}; got {seeds_arr.shape[0]}")
        if seeds_arr.shape[0] == b and n_new != b:
            seeds_arr = seeds_arr[mask]
        if np.any(seeds_arr < 0):
            raise ValueError("seeds must be integers >= 0")
        episode = sample_batch(self.config, seeds_arr)
        self.resets += 1  # cached per-episode kernel data is rebuilt
        fresh = self._fresh_state(episode)
        if self.state is None:
            self.state = fresh
        else:
            _assign(self.state, fresh, mask)
        st = self.state
        sensing = self._sense()
        if self.uses_controller:
            self.controller.reset(mask, sensing)
        return observe(self.config, sensing, st.inner_torque, fast=self.fast)

    def _fresh_state(self, episode: EpisodeBatch) -> SimState:
        n, f = episode.seeds.shape[0], self.num_followers
        return SimState(
            time=np.zeros(n), steps=np.zeros(n, dtype=np.int64), ticks=np.zeros(n, dtype=np.int64),
            leader_pose=episode.leader_pose.copy(), followers=episode.followers.copy(),
            held=HeldMeasurement(np.zeros((n, f)), np.zeros((n, f)), np.zeros((n, f))),
            inner_torque=np.zeros((n, f, 2)), commanded_torque=np.zeros((n, f, 2)),
            applied_torque=np.zeros((n, f, 2)), done=np.zeros(n, dtype=bool),
            stats=EpisodeStats.zeros(n, f), episode=episode)

    # ------------------------------------------------------------------ helpers
    def robot_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses (B, N, 3) and velocities (B, N, 2) of all robots (0 = root leader)."""
        st = self._require_state()
        if self.fast and kernels.AVAILABLE:
            return kernels.robot_arrays(self)
        v, w = leader_velocity(st.episode.leader, st.time)
        poses = np.concatenate([st.leader_pose[:, None, :], st.followers[:, :, :3]], axis=1)
        vel = np.concatenate([np.stack([v, w], axis=-1)[:, None, :], st.followers[:, :, 3:]], axis=1)
        return poses, vel

    def _sense(self, poses: np.ndarray | None = None, vel: np.ndarray | None = None) -> Sensing:
        """The Sensing record of the current state (pass the robot arrays if already built)."""
        st = self._require_state()
        if poses is None or vel is None:
            poses, vel = self.robot_arrays()
        if self.fast and kernels.AVAILABLE:
            buffers = perception_kernel.sense_buffers(
                self.config, st.time, poses, vel, st.episode.obstacles, self.parents, st.held,
                st.episode.seeds, st.ticks)
            s = perception_kernel.record(st.time, buffers)
            self._sense_buffers = (s, buffers)  # the fused step starts from these
        else:
            s = sense(self.config, st.time, poses, vel, st.episode.obstacles, self.parents,
                      st.held, st.episode.seeds, st.ticks)
        self.last_sensing = s
        return s

    def _fused_step(self, fused: tuple[Any, tuple[Any, ...]], physics: Any,
                    residual: np.ndarray) -> tuple[np.ndarray, np.ndarray, Sensing]:
        """The sub-step loop of :meth:`step` in one compiled call (formation_env.fused) for
        a controller that offers one (``compiled_env_step()``); returns the end-of-step
        robot arrays and record."""
        st = self._require_state()
        cfg, sim = self.config, self.config.sim
        env_step, state = fused
        b, f = self.batch_size, self.num_followers
        params, formation, k_obs, k_nb = perception_kernel.config_arrays(cfg)
        cached = self._sense_buffers
        if cached is not None and cached[0] is self.last_sensing:
            prev = cached[1]
        else:  # the last record came from the numpy path: sense it again, into buffers
            poses, vel = self.robot_arrays()
            prev = perception_kernel.sense_buffers(cfg, st.time, poses, vel, st.episode.obstacles,
                                                   self.parents, st.held, st.episode.seeds,
                                                   st.ticks)
        cur = perception_kernel.new_buffers(b, f, k_obs, k_nb)
        held = tuple(np.array(x, dtype=np.float64, order="C")
                     for x in (st.held.distance, st.held.bearing, st.held.heading_diff))
        poses, vel = np.empty((b, f + 1, 3)), np.empty((b, f + 1, 2))
        parents, time, ticks, leader_pose, followers = physics.head[6:11]  # the kernel's own
        leader, obstacles = physics.tail[0], physics.tail[4]  # kernels._episode_arrays
        robot = (time, leader_pose, followers, leader, poses, vel)
        sense_args = (params, formation, parents, obstacles,
                      kernels._c(st.episode.seeds, np.int64), ticks)
        inner, command = np.empty((b, f, 2)), np.empty((b, f, 2))
        fused_module.run(env_step, b, f, (
            sim.substeps // sim.controller_every, sim.controller_every, sim.controller_dt,
            bool(cfg.action.saturate), float(cfg.action.torque_limit),
            kernels._c(residual), inner, command, robot, sense_args, held, prev, cur, state,
            physics.head, physics.tail), min_robots=kernels.FUSED_PARALLEL_MIN_ROBOTS)
        self.controller.compiled_done(state, inner)  # type: ignore[attr-defined]
        st.inner_torque = inner
        st.held.distance, st.held.bearing, st.held.heading_diff = held
        sensing = perception_kernel.record(time, cur)
        self.last_sensing = sensing
        self._sense_buffers = (sensing, cur)
        return poses, vel, sensing

    def _require_state(self) -> SimState:
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        return self.state

    def validate_action(self, action: Any) -> np.ndarray:
        """Check an action batch (B, F, 2) in [-1, 1]; raise ValueError otherwise."""
        a = np.asarray(action, dtype=np.float64)
        shape = (self.batch_size, self.num_followers, 2)
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}; got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action must be finite (no NaN or inf)")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"action values must be in [-1, 1]; got max |a| = {np.abs(a).max():.4g}")
        return np.clip(a, -1.0, 1.0)

    # ------------------------------------------------------------------ step
    def step(self, action: Any) -> StepOutput:
        """Advance every environment one env step. Environments already done must be
        reset first (raises RuntimeError otherwise); the state is unchanged on error."""
        st = self._require_state()
        a = self.validate_action(action)
        if st.done.any():
            raise RuntimeError(f"environments {np.flatnonzero(st.done).tolist()} are done; "
                               "reset them before stepping")
        cfg = self.config
        sim, act = cfg.sim, cfg.action
        h, tau_max = sim.physics_dt, act.torque_limit
        b, f = self.batch_size, self.num_followers
        if self.uses_controller:
            residual = act.residual_scale * tau_max * a
        else:
            command_fixed = tau_max * a
            if act.saturate:
                command_fixed = np.clip(command_fixed, -tau_max, tau_max)
        ep = st.episode
        stats = st.stats
        steady_start = 0.5 * sim.duration
        collided = np.zeros((b, f), bool)
        obstacle_hit = np.zeros((b, f), bool)
        connected_all = np.ones((b, f), bool)
        min_clear = np.full((b, f), np.inf)
        cmd_sq = np.zeros((b, f))
        cmd_var = np.zeros((b, f))
        diverged = np.zeros(b, bool)
        prev_cmd = st.commanded_torque
        lead_vel = lambda t: leader_velocity(ep.leader, t)  # noqa: E731
        # fast path: one compiled call per block of sub-steps under a held command
        fast = self.fast and kernels.AVAILABLE
        block = (sim.controller_every if self.uses_controller else sim.substeps) if fast else 1
        if fast:
            physics = kernels.StepKernel(self, collided, obstacle_hit, connected_all, min_clear,
                                         cmd_sq, cmd_var, diverged)
        fused = None  # a controller with a compiled tick: the whole loop in one call
        if fast and self.uses_controller and sim.substeps % sim.controller_every == 0:
            hook = getattr(self.controller, "compiled_env_step", None)
            fused = hook() if hook is not None else None
        if fused is not None:
            poses, vel, sensing = self._fused_step(fused, physics, residual)
        else:
            for sub in range(0, sim.substeps, block):
                if self.uses_controller and sub % sim.controller_every == 0:
                    # at sub == 0 the record made at the end of the last step (or at reset)
                    # describes exactly this state
                    sensing = self.last_sensing if sub == 0 and self.last_sensing is not None \
                        else self._sense()
                    st.inner_torque = np.asarray(self.controller.step(sensing, sim.controller_dt),
                                                 dtype=np.float64)
                    command = st.inner_torque + residual
                    if act.saturate:
                        command = np.clip(command, -tau_max, tau_max)
                elif not self.uses_controller:
                    command = command_fixed
                if fast:
                    physics(command, block)
                    continue
                effectiveness, bias = ep.faults.evaluate(st.time)  # (3)-(4) at sub-step start
                applied = effectiveness * command + bias
                new = rk4_followers(st.followers, applied, ep.disturbance, st.time, h,
                                    ep.plant, self.axle_offset)
                # A controller that outputs absurd torques (e.g. the printed PPC law) drives the
                # plant to inf/NaN; such an environment keeps its last finite state and ends.
                blown = ~np.all(np.isfinite(new) & (np.abs(new) < DIVERGENCE_LIMIT), axis=(1, 2))
                if blown.any():
                    diverged |= blown
                    new = np.where(blown[:, None, None], st.followers, new)
                    applied = np.where(blown[:, None, None], 0.0, applied)
                    command = np.where(blown[:, None, None], 0.0, command)
                st.followers = new
                st.leader_pose = rk4_leader(st.leader_pose, lead_vel, st.time, h, self.axle_offset)
                st.time = st.time + h
                st.ticks += 1
                # --- events after the sub-step
                poses = np.concatenate([st.leader_pose[:, None, :], st.followers[:, :, :3]], axis=1)
                ev = compute_events(poses, ep.obstacles, self.parents, self.axle_offset,
                                    cfg.sensing.collision_radius, cfg.sensing.comm_range)
                collided |= ev.robot_collision[:, 1:]
                obstacle_hit |= ev.clearance[:, 1:] < 0.0
                connected_all &= ev.connected
                min_clear = np.minimum(min_clear, ev.clearance[:, 1:])
                # --- torque statistics at the physics rate
                stats.torque_sq_sum += applied * applied
                started = (stats.substeps > 0)[:, None, None]  # no jump from the rest state
                stats.torque_variation += np.where(started, np.abs(applied - st.applied_torque), 0.0)
                stats.peak_torque = np.maximum(stats.peak_torque, np.abs(applied).max(axis=-1))
                cmd_sq += np.mean((command / tau_max) ** 2, axis=-1)
                cmd_var += np.mean(np.abs(command - prev_cmd), axis=-1) / tau_max
                prev_cmd = command
                st.applied_torque = applied
                st.commanded_torque = command
                stats.substeps += 1
                in_window = st.time > steady_start - 1e-9
                if in_window.any():
                    d_des, p_des, _, _ = desired(cfg.formation, st.time)
                    e_d = ev.edge_distance - d_des
                    _, psi = distance_bearing(poses[:, self.parents], poses[:, 1:], self.axle_offset)
                    e_p = wrap_angle(psi - p_des)
                    w = in_window[:, None]
                    stats.steady_distance_sq += np.where(w, e_d * e_d, 0.0)
                    stats.steady_bearing_sq += np.where(w, e_p * e_p, 0.0)
                    stats.steady_substeps += in_window
        # ---- end of env step
        st.steps += 1
        stats.ever_collided |= collided
        stats.ever_obstacle_hit |= obstacle_hit
        stats.ever_disconnected |= ~connected_all
        stats.min_clearance = np.minimum(stats.min_clearance, min_clear)
        stats.diverged |= diverged
        if fused is None:
            poses, vel = self.robot_arrays()
            sensing = self._sense(poses, vel)
        obs = observe(cfg, sensing, st.inner_torque, fast=fast)
        distance, bearing = distance_bearing(poses[:, self.parents], poses[:, 1:], self.axle_offset)
        e_d = distance - sensing.desired_distance
        e_p = wrap_angle(bearing - sensing.desired_bearing)
        n_sub = sim.substeps
        rew = reward(cfg, e_d, e_p, cmd_sq / n_sub, cmd_var)
        cost = collided.astype(np.int64) + obstacle_hit + (~connected_all) + diverged[:, None]
        violation = np.asarray(getattr(self.controller, "funnel_violation", np.zeros((b, f), bool)))
        if violation.shape != (b, f):
            violation = np.zeros((b, f), bool)
        term = diverged.copy()
        tc = cfg.termination
        if tc.on_collision:
            term |= (collided | obstacle_hit).any(axis=1)
        if tc.on_disconnect:
            term |= (~connected_all).any(axis=1)
        if tc.on_funnel_violation and self.uses_controller:
            term |= violation.any(axis=1)
        trunc = (st.steps >= sim.max_steps) & ~term
        st.done = term | trunc
        eff, bias = kernels.fault_state(self) if fast else ep.faults.evaluate(st.time)
        return StepOutput(
            observation=obs, reward=rew, cost=cost, terminated=term, truncated=trunc,
            collision=collided, obstacle_collision=obstacle_hit, connected=connected_all,
            obstacle_clearance=min_clear, distance=distance, bearing=bearing,
            distance_error=e_d, bearing_error=e_p,
            fault_effectiveness=eff, fault_bias=bias, funnel_violation=violation.copy(),
            diverged=diverged, positions=poses[..., :2], comm_range=cfg.sensing.comm_range,
            fast=fast)
