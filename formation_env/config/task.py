"""Configuration of the task: reward, time stepping, actions, observations, termination and
what counts as a success (frozen, validated dataclasses; see :mod:`formation_env.config`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from formation_env.validation import (
    check,
    is_finite,
    require_bool,
    require_nonnegative,
    require_one_of,
    require_positive,
)

ACTION_MODES = ("torque", "residual", "reference")
RESIDUAL_HOLDS = ("hold", "linear")
REFERENCE_COMMANDS = ("offset", "increment")


@dataclass(frozen=True)
class RewardConfig:
    """Shaped formation-tracking reward (costs are separate, Safety-Gymnasium style).

    ::

        r = w_track [0.5 exp(-(e_d/distance_scale)^2) + 0.5 exp(-(e_psi/bearing_scale)^2)]
            + w_slot exp(-(slot/slot_scale)^2)
            - w_torque mean((tau/tau_max)^2) - w_smooth mean((dtau/tau_max)^2) - w_cost cost

    per follower and env step; positive while tracking well, so ending an episode early
    by crashing is never rewarding. ``slot`` is the world-frame distance from the
    follower to its nominal slot (``formation_env.metrics``, the headline metric of the
    benchmark tasks): unlike the separate distance and bearing terms it cannot be earned
    by holding the distance on the wrong side of the leader (off by default). ``cost`` is
    the step's constraint count (the info's ``cost``); ``w_cost`` = 0 keeps costs out of
    the reward (Safety-Gymnasium style).

    ``relative``: the reward is r minus the r that a zero action (the inner controller
    alone; with ``action.reference_start`` that start offset held) earns on the same seed,
    in a twin episode run beside it (residual and reference modes): the advantage no
    longer carries the seed's luck (faults, disturbance), only what the policy adds. Costs
    and infos are the policy's own.
    """

    w_track: float = 1.0
    distance_scale: float = 0.5
    bearing_scale: float = 0.3
    w_torque: float = 0.05
    w_smooth: float = 0.05
    w_cost: float = 0.0
    w_slot: float = 0.0
    slot_scale: float = 0.5
    relative: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name != "relative":
                require_nonnegative(f"reward.{f.name}", getattr(self, f.name))
        require_positive("reward.distance_scale", self.distance_scale)
        require_positive("reward.bearing_scale", self.bearing_scale)
        require_positive("reward.slot_scale", self.slot_scale)
        require_bool("reward.relative", self.relative)


MIN_PHYSICS_DT = 1e-4
"""[s] The smallest physics sub-step (0.1 ms, 50x below the default)."""
MAX_SUBSTEPS = 1000
"""The most physics sub-steps one env step may take."""
MAX_DURATION = 86_400.0
"""[s] The longest episode (a day of simulated time)."""


@dataclass(frozen=True)
class SimConfig:
    """Time stepping. The controller period and env step must be whole multiples of dt."""

    physics_dt: float = 0.005  # RK4 sub-step [s]
    controller_dt: float = 0.01  # inner-loop period [s]
    env_dt: float = 0.05  # policy period [s]
    duration: float = 30.0  # episode length [s] (truncation)

    def __post_init__(self) -> None:
        check(
            is_finite(self.physics_dt) and MIN_PHYSICS_DT <= self.physics_dt <= 0.05,
            "sim.physics_dt",
            f"in [{MIN_PHYSICS_DT}, 0.05] s (RK4 at the default 5 ms is "
            "already converged for these robots; a smaller step only multiplies the work)",
            self.physics_dt,
        )
        for name in ("controller_dt", "env_dt"):
            val = getattr(self, name)
            require_positive(f"sim.{name}", val)
            ratio = val / self.physics_dt
            check(
                abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
                f"sim.{name}",
                f"a whole multiple (>= 1) of sim.physics_dt ({self.physics_dt})",
                val,
            )
        check(
            self.env_dt / self.physics_dt <= MAX_SUBSTEPS + 1e-9,
            "sim.env_dt",
            f"at most {MAX_SUBSTEPS} physics sub-steps (sim.physics_dt = {self.physics_dt}) "
            "per env step, so that one step stays bounded in time",
            self.env_dt,
        )
        ratio = self.env_dt / self.controller_dt
        check(
            abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
            "sim.env_dt",
            f"a whole multiple of sim.controller_dt ({self.controller_dt})",
            self.env_dt,
        )
        check(
            is_finite(self.duration) and self.env_dt <= self.duration <= MAX_DURATION,
            "sim.duration",
            f"in [sim.env_dt ({self.env_dt}), {MAX_DURATION:g}] s",
            self.duration,
        )

    @property
    def substeps(self) -> int:
        """Physics sub-steps per env step."""
        return int(round(self.env_dt / self.physics_dt))

    @property
    def controller_every(self) -> int:
        """Physics sub-steps per controller tick."""
        return int(round(self.controller_dt / self.physics_dt))

    @property
    def max_steps(self) -> int:
        return int(math.ceil(self.duration / self.env_dt - 1e-9))


@dataclass(frozen=True)
class ActionConfig:
    """What a policy action (two numbers in [-1, 1] per follower) does.

    ``torque``: tau = tau_max a (no inner loop). ``residual``: tau = tau_inner +
    residual_scale tau_max a; ``residual_hold`` ``"hold"`` keeps the residual constant over
    the env step, ``"linear"`` ramps it from the previous step's residual to the new one
    over the step's controller ticks (first-order hold: no jump in the torque).
    ``reference``: the action shapes the reference the inner controller tracks
    (:mod:`formation_env.reference`): a[0] offsets the desired distance, a[1] the desired
    bearing (added after the controller's own obstacle strategy). With
    ``reference_command = "offset"`` the action is the commanded offset: a = +-1 reaches the
    edge of the offset band; with ``"increment"`` it moves the commanded offset: a = +-1
    changes it by one rate limit's worth per env step (a zero action holds it), which keeps
    a jittering policy from shaking the reference. ``reference_start`` (increment only; one
    [a_distance, a_bearing] pair in [-1, 1] per follower, or empty for zeros) is the
    commanded offset every episode starts from, in the action units of ``"offset"``: a policy
    that learns increments then starts at a chosen constant offset (e.g. the calibrated
    baseline it must beat) instead of at the bare inner controller. The band is at most
    ``reference_distance`` [m] / ``reference_bearing`` [rad], always keeping d_des + offset
    inside (R_m + reference_margin, D - reference_margin) and ``|psi_des + offset| <= pi/2``
    (Assumption 2); the offsets follow
    the commanded ones through a first-order lag (``reference_time_constant`` [s]) whose
    rate is capped at ``reference_distance_rate`` [m/s] and ``reference_bearing_rate``
    [rad/s], evaluated at every controller tick, so the reference stays continuous with
    a bounded derivative. A zero action with zero offsets is the inner controller exactly.

    ``saturate``: clip the commanded torque to [-tau_max, tau_max] (off by default, the
    paper's theory assumes unlimited torque); tau_max always scales actions.
    """

    mode: str = "residual"
    torque_limit: float = 30.0  # tau_max [N m]
    residual_scale: float = 0.2
    saturate: bool = False
    residual_hold: str = "hold"
    reference_distance: float = 1.0  # max |distance offset| [m]
    reference_bearing: float = 1.0  # max |bearing offset| [rad]
    reference_distance_rate: float = 0.05  # [m/s] (faster breaks the PPC's funnels, measured)
    reference_bearing_rate: float = 0.1  # [rad/s]
    reference_margin: float = 0.3  # [m] kept from R_m and D
    reference_time_constant: float = 0.5  # [s] first-order lag of the offsets
    reference_command: str = "offset"  # the action is the offset, or its increment
    reference_start: tuple[tuple[float, float], ...] = ()  # per follower (increment only)

    def __post_init__(self) -> None:
        require_one_of("action.mode", self.mode, ACTION_MODES)
        require_positive("action.torque_limit", self.torque_limit)
        check(
            is_finite(self.residual_scale) and 0 <= self.residual_scale <= 1,
            "action.residual_scale",
            "in [0, 1]",
            self.residual_scale,
        )
        require_bool("action.saturate", self.saturate)
        require_one_of("action.residual_hold", self.residual_hold, RESIDUAL_HOLDS)
        require_nonnegative("action.reference_distance", self.reference_distance)
        check(
            is_finite(self.reference_bearing) and 0 <= self.reference_bearing <= math.pi,
            "action.reference_bearing",
            "in [0, pi]",
            self.reference_bearing,
        )
        for name in ("reference_distance_rate", "reference_bearing_rate"):
            require_positive(f"action.{name}", getattr(self, name))
        require_nonnegative("action.reference_margin", self.reference_margin)
        require_positive("action.reference_time_constant", self.reference_time_constant)
        require_one_of("action.reference_command", self.reference_command, REFERENCE_COMMANDS)
        start = self.reference_start
        check(
            isinstance(start, tuple)
            and all(
                isinstance(p, tuple)
                and len(p) == 2
                and all(
                    isinstance(v, (int, float))
                    and not isinstance(v, bool)
                    and is_finite(v)
                    and -1.0 <= v <= 1.0
                    for v in p
                )
                for p in start
            ),
            "action.reference_start",
            "one [a_distance, a_bearing] pair in [-1, 1] per follower",
            start,
        )
        check(
            not start or self.reference_command == "increment",
            "action.reference_start",
            "empty unless action.reference_command is 'increment'",
            start,
        )

    @property
    def uses_controller(self) -> bool:
        """An inner-loop controller runs (``residual`` and ``reference`` modes)."""
        return self.mode != "torque"


@dataclass(frozen=True)
class ObservationConfig:
    """Optional observation features beyond the base layout (:mod:`formation_env.observation`).

    ``neighbors``: the Kn nearest other robots in range (mask, centre distance / D, sin and
    cos of the body-frame bearing), for policies that must keep clear of robots that are
    not their leader. ``controller_state``: the inner controller's own state (the PPC:
    normalised errors z1..z5, funnel widths, rho_hat, zeta_hat; never fault truth); needs
    a controller that offers ``features()``. In ``reference`` mode the current offsets
    are always observed (they are the policy's own state).
    """

    neighbors: bool = False
    controller_state: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            require_bool(f"observation.{f.name}", getattr(self, f.name))


@dataclass(frozen=True)
class SuccessConfig:
    """When an episode counts as a success (``formation_env.metrics``): no robot collision,
    no obstacle collision, connected throughout, not diverged, and a steady-window
    slot-error RMS of at most ``slot_error`` [m]. The default (1.0 m, a third of the 3 m
    spacing) admits the detours that obstacles on the slots force; the benchmark tasks
    without obstacles judge with 0.25 m (``formation_env.tasks``)."""

    slot_error: float = 1.0

    def __post_init__(self) -> None:
        require_positive("success.slot_error", self.slot_error)


@dataclass(frozen=True)
class TerminationConfig:
    """What ends an episode (all agents together). Default: any collision."""

    on_collision: bool = True
    on_disconnect: bool = False
    on_funnel_violation: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            require_bool(f"termination.{f.name}", getattr(self, f.name))
