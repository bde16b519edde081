"""The batched simulator: one code path for 1 or 4096 environments.

:class:`FormationSim` orchestrates one policy step (``sim.env_dt``): the policy's action
sets what the inner loop adds (``torque`` mode tau = tau_max a; ``residual`` mode tau =
tau_inner + residual_scale tau_max a, held over the env step or ramped from the last one
with ``action.residual_hold = "linear"``; ``reference`` mode tau = tau_inner, the action
shaping the reference the inner controller tracks, :mod:`formation_env.reference`); then
``substeps`` RK4 physics sub-steps (:mod:`formation_env.substeps`, or its compiled mirror)
with the inner-loop controller every ``controller_every`` sub-steps on a fresh
:class:`~formation_env.sensing.Sensing` record; faults switch at the start of each
sub-step; collisions, clearance and connectivity are checked after every sub-step
(:mod:`formation_env.metrics`); the step ends with the slot errors of the steady-state
window (``metrics.fold_slot_errors``: one numpy path for both engines) and with the
observations, rewards and costs (:mod:`formation_env.observation`). Saturation (optional)
clips the command to [-tau_max, tau_max]; the applied torque (3)-(4) is tau_f = rho tau +
zeta.

With ``reward.relative`` a twin simulator runs the same seeds with the zero action (the
inner controller alone) and its reward is subtracted from the policy's.

The engine (:mod:`formation_env.engine`) is chosen once, when the simulator is built:
with numba (``fast``) the compiled one, where a controller offering
``compiled_env_step()`` runs the whole env step in one compiled call
(:mod:`formation_env.fast_step`) and any other controller ticks between compiled physics
blocks; else the numpy reference engine. Results agree between them to rounding.

``step(action, active=mask)`` advances only the environments where the bool mask (B,) is
True; the others stay exactly as they are (:mod:`formation_env.active`).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from formation_env.active import check_active
from formation_env.compiled import jit
from formation_env.compiled.env_step import ReferenceArgs, ResidualArgs
from formation_env.config import EnvConfig
from formation_env.controller import controller_context, resolve_controller
from formation_env.engine import Engine, make_engine
from formation_env.fast_step import reference_args, residual_args
from formation_env.metrics import EpisodeStats, StepEvents
from formation_env.observation import extra_features, observation_size
from formation_env.perception import HeldMeasurement
from formation_env.reference import (
    incremented_targets,
    lag_gain,
    offset_bounds,
    rates_of,
    target_offsets,
)
from formation_env.scenario import EpisodeBatch, episode_config, sample_batch
from formation_env.sensing import Sensing
from formation_env.state import SimState, StepOutput, assign
from formation_env.step_end import step_output

__all__ = ["FormationSim", "SimState", "StepOutput", "controller_context"]


class FormationSim:
    """Batched leader-follower formation simulator.

    Args:
        config: the scenario.
        batch_size: B environments stepped together.
        controller: the inner loop of the ``residual`` and ``reference`` modes: None (zero
            torque), a registered controller name (e.g. ``"ppc"``; see
            :mod:`formation_env.registry`), or an
            :class:`~formation_env.controller.InnerController`. Ignored in ``torque`` mode.
        fast: run physics, sensing and observations in compiled code
            (:mod:`formation_env.compiled`), and a controller built here by name in its
            compiled step (same results to rounding): ``"auto"`` when numba is installed,
            True (requires numba), or False (the numpy reference paths).
    """

    def __init__(
        self,
        config: EnvConfig,
        batch_size: int = 1,
        controller: Any = None,
        fast: bool | str = "auto",
    ) -> None:
        if not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig; got {type(config).__name__}")
        if not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1; got {batch_size!r}")
        if fast not in (True, False, "auto"):
            raise ValueError(f"fast must be True, False or 'auto'; got {fast!r}")
        if fast is True and not jit.AVAILABLE:
            raise ValueError(
                "fast=True needs numba (pip install numba) and FORMATION_ENV_DISABLE_NUMBA unset"
            )
        self.engine: Engine = make_engine(jit.AVAILABLE if fast == "auto" else bool(fast))
        self.config = config
        self.episode_config = config  # what reset samples from (set_episode_overrides)
        self.batch_size = int(batch_size)
        self.num_followers = config.num_followers
        self.parents = np.asarray(config.formation.parents, dtype=np.int64)
        self.axle_offset = config.model.robot.axle_offset
        # a controller built here by name follows the engine (context.compiled)
        self.context = controller_context(config, compiled=self.fast)
        self.uses_controller = config.action.uses_controller
        # the twin of a relative reward gets its own copy of a controller object
        twin_controller = (
            copy.deepcopy(controller)
            if config.reward.relative and not isinstance(controller, str)
            else controller
        )
        self.controller = resolve_controller(
            controller if self.uses_controller else None, self.context
        )
        self.controller_features = 0  # observation.controller_state: the controller's own
        if config.observation.controller_state:
            if not callable(getattr(self.controller, "features", None)):
                raise ValueError(
                    "observation.controller_state needs an inner controller with "
                    "features() and feature_size (e.g. 'ppc'); got "
                    f"{type(self.controller).__name__}"
                )
            self.controller_features = int(self.controller.feature_size)  # type: ignore[attr-defined]
        self.obs_size = observation_size(config, self.controller_features)
        if config.action.mode == "reference":
            lower, upper = offset_bounds(config)
            self._offset_band = (lower[None], upper[None])  # (1, F, 2) each
        self.twin: FormationSim | None = None  # reward.relative: the inner loop alone
        self._twin_valid = np.ones(batch_size, dtype=bool)  # twin not restarted mid-episode
        if config.reward.relative:
            twin_cfg = config.replace(
                **{
                    "reward.relative": False,
                    "termination.on_collision": False,
                    "termination.on_disconnect": False,
                    "termination.on_funnel_violation": False,
                }
            )
            self.twin = FormationSim(twin_cfg, batch_size, twin_controller, fast=self.fast)
        self.state: SimState | None = None
        self.last_sensing: Sensing | None = None
        self.resets = 0  # reset() calls so far
        self._idle_args: tuple[ResidualArgs, ReferenceArgs] | None = None

    @property
    def fast(self) -> bool:
        """Whether this simulator runs the compiled engine (chosen when it was built)."""
        return self.engine.compiled

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["engine"] = make_engine(self.fast)  # without its caches
        state["_idle_args"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # ------------------------------------------------------------------ reset
    def reset(
        self, seeds: np.ndarray | list[int] | int, mask: np.ndarray | None = None
    ) -> np.ndarray:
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
            raise ValueError(
                f"seeds must have {n_new} entries (one per reset environment) "
                f"or {b}; got {seeds_arr.shape[0]}"
            )
        if seeds_arr.shape[0] == b and n_new != b:
            seeds_arr = seeds_arr[mask]
        if np.any(seeds_arr < 0):
            raise ValueError("seeds must be integers >= 0")
        episode = sample_batch(self.episode_config, seeds_arr)
        self._start(episode, mask)
        if self.twin is not None:  # the same episodes (sampling ignores reward, termination)
            self.twin._start(copy.deepcopy(episode), mask)
            self._twin_valid = (
                np.ones(b, dtype=bool) if mask.all() else np.where(mask, True, self._twin_valid)
            )
        return self.observation()

    def set_episode_overrides(self, overrides: Mapping[str, Any]) -> None:
        """Sample the episodes reset from now on with ``overrides`` (dotted fields of
        :data:`formation_env.scenario.EPISODE_FIELDS`, read by the sampling only; ``{}``:
        the configuration's own), e.g. a training curriculum; running episodes go on as
        they are. ValueError naming the field, with nothing changed, on a bad one."""
        self.episode_config = episode_config(self.config, overrides)

    def _start(self, episode: EpisodeBatch, mask: np.ndarray) -> None:
        """Begin the sampled ``episode`` in the environments where ``mask`` is True."""
        self.resets += 1  # cached per-episode kernel data is rebuilt
        fresh = self._fresh_state(episode)
        if self.state is None:
            self.state = fresh
        else:
            assign(self.state, fresh, mask)
        sensing = self.sense_now()
        if self.uses_controller:
            self.controller.reset(mask, sensing)

    def observation(self) -> np.ndarray:
        """The observations (B, F, obs) float32 of the current state
        (:mod:`formation_env.observation`)."""
        st = self.require_state()
        if self.last_sensing is None:
            raise RuntimeError("call reset() before observation()")
        obs = self.engine.observe(self, self.last_sensing, st.inner_torque, self.obs_size)
        extra_features(
            self.config,
            self.last_sensing,
            st.reference_offset,
            st.reference_target,
            self.controller if self.controller_features else None,
            obs,
        )
        return obs

    def _fresh_state(self, episode: EpisodeBatch) -> SimState:
        n, f = episode.seeds.shape[0], self.num_followers
        return SimState(
            time=np.zeros(n),
            steps=np.zeros(n, dtype=np.int64),
            ticks=np.zeros(n, dtype=np.int64),
            leader_pose=episode.leader_pose.copy(),
            followers=episode.followers.copy(),
            held=HeldMeasurement(np.zeros((n, f)), np.zeros((n, f)), np.zeros((n, f))),
            inner_torque=np.zeros((n, f, 2)),
            commanded_torque=np.zeros((n, f, 2)),
            applied_torque=np.zeros((n, f, 2)),
            residual=np.zeros((n, f, 2)),
            reference_offset=np.zeros((n, f, 2)),
            reference_target=self._start_target(n),
            done=np.zeros(n, dtype=bool),
            stats=EpisodeStats.zeros(n, f),
            episode=episode,
        )

    def _start_target(self, n: int) -> np.ndarray:
        """(n, F, 2) commanded offsets at an episode's start: ``action.reference_start``
        through the band (zero without it; the offsets themselves start at zero and follow
        through the lag)."""
        start = self.config.action.reference_start
        if not start or self.config.action.mode != "reference":
            return np.zeros((n, self.num_followers, 2))
        lower, upper = self._offset_band
        a = np.broadcast_to(np.asarray(start, dtype=np.float64), (n, self.num_followers, 2))
        return target_offsets(a, lower, upper)

    # ------------------------------------------------------------------ helpers
    def robot_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses (B, N, 3) and velocities (B, N, 2) of all robots (0 = root leader)."""
        return self.engine.robot_arrays(self)

    def sense_now(self, poses: np.ndarray | None = None, vel: np.ndarray | None = None) -> Sensing:
        """The Sensing record of the current state, kept as ``last_sensing`` (pass the
        robot arrays if already built); it updates the held measurement."""
        if poses is None or vel is None:
            poses, vel = self.robot_arrays()
        s = self.engine.sense(self, poses, vel)
        self.last_sensing = s
        return s

    def _plan(
        self, a: np.ndarray, mask: np.ndarray | None = None
    ) -> tuple[ResidualArgs, ReferenceArgs]:
        """What an action (B, F, 2) in [-1, 1] applies during one env step with an inner
        loop: the residual torque and the reference shaping. Where ``mask`` (B,) is False
        the residual and the commanded offsets stay as they are (offsets held: their
        target is where they stand)."""
        st = self.require_state()
        act = self.config.action
        if self._idle_args is None:  # the part of each mode that is off: built once, never
            zero = np.zeros_like(a)  # written (the kernels read it only in its own mode)
            self._idle_args = (
                residual_args(zero, zero, False),
                reference_args(False, zero, zero, rates_of(self.config), 0.0),
            )
        idle_residual, idle_reference = self._idle_args
        if act.mode == "reference":
            lower, upper = self._offset_band
            rates = rates_of(self.config)
            if act.reference_command == "increment":
                target = incremented_targets(
                    st.reference_target, a, rates * self.config.sim.env_dt, lower, upper
                )
            else:
                target = target_offsets(a, lower, upper)
            held = target
            if mask is not None:
                keep = mask[:, None, None]
                target = np.where(keep, target, st.reference_target)
                held = np.where(keep, target, st.reference_offset)
            st.reference_target = target
            return (
                idle_residual,
                reference_args(True, st.reference_offset, held, rates, lag_gain(self.config)),
            )
        end = act.residual_scale * act.torque_limit * a
        if mask is not None:
            end = np.where(mask[:, None, None], end, st.residual)
        residual = residual_args(st.residual, end, act.residual_hold == "linear")
        return residual, idle_reference

    def _twin_step(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Step the twin (zero action) where ``mask`` (B,) is True (all when None) and
        return its reward (B, F); environments whose twin ended early (it can only
        diverge) are restarted and count a twin reward of 0 until the policy's environment
        is reset."""
        twin = self.twin
        assert twin is not None and twin.state is not None
        ended = twin.state.done if mask is None else twin.state.done & mask
        if ended.any():
            ended = ended.copy()
            twin.reset(twin.state.episode.seeds[ended], mask=ended)
            self._twin_valid &= ~ended
        out = twin.step(np.zeros((self.batch_size, self.num_followers, 2)), active=mask)
        return np.where(self._twin_valid[:, None], out.reward, 0.0)

    def require_state(self) -> SimState:
        """The batched state; raises RuntimeError before the first reset."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        return self.state

    def validate_action(self, action: Any) -> np.ndarray:
        """Check an action batch (B, F, 2) in [-1, 1]; raise ValueError otherwise."""
        a = np.asarray(action, dtype=np.float64)
        shape = (self.batch_size, self.num_followers, 2)
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}; got {a.shape}")
        peak = float(np.abs(a).max()) if a.size else 0.0  # NaN when any entry is NaN
        if not peak <= 1.0:  # one reduction on the common path; the cause named below
            if not np.all(np.isfinite(a)):
                raise ValueError("action must be finite (no NaN or inf)")
            if peak > 1.0 + 1e-6:
                raise ValueError(f"action values must be in [-1, 1]; got max |a| = {peak:.4g}")
            return np.clip(a, -1.0, 1.0)
        return a if a is not action else a.copy()

    # ------------------------------------------------------------------ step
    def step(self, action: Any, checked: bool = False, active: Any = None) -> StepOutput:
        """Advance the environments one env step: every one, or with ``active`` (a bool
        array (B,)) only those where it is True (:mod:`formation_env.active`).

        ``action`` (B, F, 2) in [-1, 1] is checked as a whole (shape, finite, range),
        inactive rows included; their values are otherwise ignored. ``checked``: the
        caller already applied the action rule of :mod:`formation_env.adapters.actions`
        (a float64 array (B, F, 2), finite, in [-1, 1]), as the adapters do; only shape
        and dtype are checked again.

        An inactive environment is not advanced: its state (robots, time, counters and
        noise streams, controller, faults, statistics, done flag) stays exactly as it was,
        and an active one's results are bit for bit those of a step with every
        environment active. Its rows of the :class:`StepOutput` are those of a step of no
        sub-steps: its current observation, distances, bearings and their errors, fault
        state, funnel flags, poses and velocities; reward 0, cost 0, terminated and
        truncated False, diverged False, no collision, connected, obstacle clearance
        +inf (``state.done`` keeps telling whether its episode is over). All False is
        allowed (nothing moves).

        Raises ValueError for a bad action or ``active`` (not a bool array of shape (B,)),
        RuntimeError when an active environment is done (reset it first, or leave it
        inactive); the state is unchanged on error."""
        st = self.require_state()
        if (
            checked
            and isinstance(action, np.ndarray)
            and action.dtype == np.float64
            and action.shape == (self.batch_size, self.num_followers, 2)
        ):
            a = action
        else:
            a = self.validate_action(action)
        mask = check_active(active, self.batch_size)  # None: every environment
        stepped = st.done if mask is None else st.done & mask
        if stepped.any():
            raise RuntimeError(
                f"environments {np.flatnonzero(stepped).tolist()} are done; "
                "reset them before stepping (or leave them out of `active`)"
            )
        events = StepEvents.zeros(self.batch_size, self.num_followers)
        if mask is not None and not mask.any():  # nothing moves: the outputs of now
            poses, vel = self.robot_arrays()
            assert self.last_sensing is not None
            return step_output(self, events, poses, vel, self.last_sensing, None, mask)
        twin_reward = self._twin_step(mask) if self.twin is not None else None
        residual = reference = None
        if self.uses_controller:
            residual, reference = self._plan(a, mask)
        poses, vel, sensing, offsets = self.engine.advance(
            self, a, events, residual, reference, mask
        )
        self.last_sensing = sensing
        if mask is None:
            st.steps += 1
        else:
            st.steps += mask
        st.stats.fold(events)  # (no-op for an inactive environment: idle events)
        if residual is not None and reference is not None:
            if reference.enabled:  # the offsets reached at the end of the step
                assert offsets is not None
                st.reference_offset = offsets
            else:  # (in reference mode the residual stays the zeros of the reset)
                st.residual = residual.end
        return step_output(self, events, poses, vel, sensing, twin_reward, mask)
