"""Frozen, validated configuration for a formation-tracking scenario.

Every dataclass validates itself once at construction and raises ``ValueError`` naming
the field and its allowed range. Units: metres, radians, seconds, kilograms, newton
metres. ``EnvConfig.from_dict`` / ``to_dict`` round-trip through plain data (YAML/JSON).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from formation_env.validation import (
    check,
    is_finite,
    require_list,
    require_nonnegative,
    require_one_of,
    require_positive,
)

LEADER_KINDS = ("straight", "circle", "sinusoid", "figure_eight", "random", "straight_turn")
FAULT_KINDS = ("none", "paper", "random", "dead_wheel", "custom")
DISTURBANCE_KINDS = ("none", "sinusoid", "random")
MODEL_KINDS = ("printed", "physical")
ACTION_MODES = ("torque", "residual", "reference")
RESIDUAL_HOLDS = ("hold", "linear")
TOPOLOGIES = ("custom", "chain", "star", "wedge")


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of one differential-drive robot (Fukao et al. 2000 set).

    ``half_track`` is b (wheel to symmetry axis), ``axle_offset`` is a (rear axle to
    centre of mass, must be > 0: the centre-of-mass output is singular at a = 0).
    """

    body_mass: float = 30.0  # m_c [kg]
    wheel_mass: float = 1.0  # m_w [kg]
    body_inertia: float = 15.625  # I_c [kg m^2]
    wheel_inertia: float = 0.005  # I_w, about the wheel axis [kg m^2]
    wheel_diameter_inertia: float = 0.0025  # I_m, about a wheel diameter [kg m^2]
    wheel_radius: float = 0.15  # r [m]
    half_track: float = 0.75  # b [m]
    axle_offset: float = 0.3  # a [m]
    damping_v: float = 5.0  # d_11
    damping_w: float = 5.0  # d_22

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            require_positive(f"robot.{f.name}", getattr(self, f.name))

    @property
    def total_mass(self) -> float:
        """m = m_c + 2 m_w [kg]."""
        return self.body_mass + 2.0 * self.wheel_mass

    @property
    def total_inertia(self) -> float:
        """I = m_c a^2 + 2 m_w b^2 + I_c + 2 I_m [kg m^2]."""
        return (
            self.body_mass * self.axle_offset**2
            + 2.0 * self.wheel_mass * self.half_track**2
            + self.body_inertia
            + 2.0 * self.wheel_diameter_inertia
        )


@dataclass(frozen=True)
class ModelConfig:
    """Which reading of eq. (2) is the plant, and per-episode parameter uncertainty.

    ``kind="printed"``: the matrices exactly as printed in the paper (default).
    ``kind="physical"``: the physical (v, omega)-space model (literature.md 1.2).
    ``uncertainty``: each follower's true mass, inertia and damping parameters are drawn
    per episode uniformly within +-uncertainty of nominal (geometry r, b, a exact).
    """

    kind: str = "printed"
    robot: RobotParams = field(default_factory=RobotParams)
    uncertainty: float = 0.2

    def __post_init__(self) -> None:
        require_one_of("model.kind", self.kind, MODEL_KINDS)
        check(is_finite(self.uncertainty) and 0 <= self.uncertainty < 1,
               "model.uncertainty", "in [0, 1)", self.uncertainty)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Unknown bounded disturbance tau_d(t) = B w(t); w in wheel-torque units [N m].

    ``sinusoid``: w_k = amplitude_k sin(frequency_k t + phase), random phase per seed.
    ``random``: a sum of ``components`` sinusoids with random frequencies in
    (0, max_frequency] and phases, scaled so |w_k| <= amplitude_k.
    """

    kind: str = "sinusoid"
    amplitude: tuple[float, float] = (0.5, 0.3)  # [N m] per wheel-equivalent channel
    frequency: tuple[float, float] = (0.5, 0.3)  # [rad/s]
    max_frequency: float = 2.0
    components: int = 3

    def __post_init__(self) -> None:
        require_one_of("disturbance.kind", self.kind, DISTURBANCE_KINDS)
        check(len(self.amplitude) == 2 and all(is_finite(a) and a >= 0 for a in self.amplitude),
               "disturbance.amplitude", "two finite numbers >= 0", self.amplitude)
        check(len(self.frequency) == 2 and all(is_finite(a) and a >= 0 for a in self.frequency),
               "disturbance.frequency", "two finite numbers >= 0", self.frequency)
        require_positive("disturbance.max_frequency", self.max_frequency)
        check(isinstance(self.components, int) and 1 <= self.components <= 16,
               "disturbance.components", "an integer in [1, 16]", self.components)


@dataclass(frozen=True)
class FaultInterval:
    """One intermittent actuator fault, eq. (3)-(4): tau_f = rho tau + zeta on [start, end).

    ``follower`` index, ``wheel`` 0 = right, 1 = left. zeta(t) = bias + bias_amplitude
    sin(bias_frequency t).
    """

    follower: int
    wheel: int
    start: float
    end: float
    effectiveness: float
    bias: float = 0.0
    bias_amplitude: float = 0.0
    bias_frequency: float = 0.0

    def __post_init__(self) -> None:
        check(isinstance(self.follower, int) and self.follower >= 0,
               "fault.follower", "an integer >= 0", self.follower)
        require_one_of("fault.wheel", self.wheel, (0, 1))
        require_nonnegative("fault.start", self.start)
        check(is_finite(self.end) and self.end > self.start, "fault.end", "> fault.start", self.end)
        check(is_finite(self.effectiveness) and 0 <= self.effectiveness <= 1,
               "fault.effectiveness", "in [0, 1]", self.effectiveness)
        for name in ("bias", "bias_amplitude", "bias_frequency"):
            check(is_finite(getattr(self, name)), f"fault.{name}", "finite", getattr(self, name))


@dataclass(frozen=True)
class FaultConfig:
    """Fault schedule family.

    ``none``; ``paper``: a fixed intermittent schedule (literature.md 5.7, rescaled to the
    episode); ``random``: per seed, each follower wheel gets up to ``max_intervals``
    faults with effectiveness in [effectiveness_floor, effectiveness_ceiling] and bias
    in [-max_bias, max_bias]; ``dead_wheel``: one wheel at effectiveness 0 (a stress case
    whose failure is expected); ``custom``: exactly ``intervals``.
    """

    kind: str = "paper"
    intervals: tuple[FaultInterval, ...] = ()
    max_intervals: int = 3
    probability: float = 0.6  # chance that a wheel gets each potential interval
    min_duration: float = 2.0
    max_duration: float = 8.0
    effectiveness_floor: float = 0.4
    effectiveness_ceiling: float = 0.9
    max_bias: float = 1.5

    def __post_init__(self) -> None:
        require_one_of("faults.kind", self.kind, FAULT_KINDS)
        check(isinstance(self.max_intervals, int) and 0 <= self.max_intervals <= 16,
               "faults.max_intervals", "an integer in [0, 16]", self.max_intervals)
        check(is_finite(self.probability) and 0 <= self.probability <= 1,
               "faults.probability", "in [0, 1]", self.probability)
        require_positive("faults.min_duration", self.min_duration)
        check(is_finite(self.max_duration) and self.max_duration >= self.min_duration,
               "faults.max_duration", ">= faults.min_duration", self.max_duration)
        check(is_finite(self.effectiveness_floor) and 0 <= self.effectiveness_floor <= 1,
               "faults.effectiveness_floor", "in [0, 1]", self.effectiveness_floor)
        check(is_finite(self.effectiveness_ceiling)
               and self.effectiveness_floor <= self.effectiveness_ceiling <= 1,
               "faults.effectiveness_ceiling", "in [effectiveness_floor, 1]",
               self.effectiveness_ceiling)
        require_nonnegative("faults.max_bias", self.max_bias)
        for iv in self.intervals:
            check(isinstance(iv, FaultInterval), "faults.intervals", "FaultInterval items", iv)
        by_wheel = sorted(self.intervals, key=lambda i: (i.follower, i.wheel, i.start))
        for prev, cur in zip(by_wheel, by_wheel[1:]):
            if (prev.follower, prev.wheel) == (cur.follower, cur.wheel):
                check(cur.start >= prev.end, "faults.intervals",
                       f"disjoint per follower and wheel (follower {cur.follower} wheel "
                       f"{cur.wheel}: [{prev.start}, {prev.end}) overlaps [{cur.start}, {cur.end}))",
                       cur.start)


@dataclass(frozen=True)
class LeaderConfig:
    """Kinematic trajectory of the root leader (Assumption 1: bounded v, omega).

    v(t) = speed (1 - exp(-t / ramp_time)) (smooth start) times a kind-dependent
    modulation; omega(t) by ``kind``:
    straight: 0; circle: turn_rate; sinusoid: turn_rate sin(2 pi t / period + phase);
    figure_eight: (2 pi^2 / period) sin(2 pi t / period) (a loop each way);
    random: a sum of 3 sinusoids with random periods in [period/2, 2 period], |omega| <= turn_rate;
    straight_turn: 0 before turn_time, then turn_rate (1 - exp(-(t - turn_time))).
    ``randomize``: per-seed relative jitter of speed and turn rate, and random phase.
    """

    kind: str = "sinusoid"
    speed: float = 0.5  # [m/s]
    ramp_time: float = 2.0  # [s]
    turn_rate: float = 0.05  # [rad/s]
    period: float = 20.0  # [s]
    turn_time: float = 15.0  # [s]
    randomize: float = 0.2

    def __post_init__(self) -> None:
        require_one_of("leader.kind", self.kind, LEADER_KINDS)
        require_nonnegative("leader.speed", self.speed)
        require_positive("leader.ramp_time", self.ramp_time)
        check(is_finite(self.turn_rate) and abs(self.turn_rate) <= 2.0,
               "leader.turn_rate", "finite with |turn_rate| <= 2 rad/s", self.turn_rate)
        require_positive("leader.period", self.period)
        require_nonnegative("leader.turn_time", self.turn_time)
        check(is_finite(self.randomize) and 0 <= self.randomize < 1,
               "leader.randomize", "in [0, 1)", self.randomize)


@dataclass(frozen=True)
class FormationConfig:
    """Directed spanning tree rooted at the leader, with desired distance and bearing.

    ``parents[k]``: robot index of follower k's leader (0 = root leader, j + 1 =
    follower j); must be < k + 1 (parents come first). ``distance``/``bearing``: per
    follower desired d_ij,d [m] and psi_ij,d [rad] (0 = behind, +pi/2 = left). Optional
    shape switch: from ``switch_time`` the desired values blend smoothly (cosine, over
    ``switch_duration``) to ``switch_distance``/``switch_bearing``.
    """

    parents: tuple[int, ...] = (0, 0, 1)
    distance: tuple[float, ...] = (3.0, 3.0, 3.0)
    bearing: tuple[float, ...] = (math.pi / 4, -math.pi / 4, 0.0)
    switch_time: float | None = None
    switch_duration: float = 5.0
    switch_distance: tuple[float, ...] | None = None
    switch_bearing: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        n = len(self.parents)
        check(n >= 1, "formation.parents", "a non-empty tuple", self.parents)
        for k, p in enumerate(self.parents):
            check(isinstance(p, int) and 0 <= p <= k, f"formation.parents[{k}]",
                   f"an integer in [0, {k}] (a robot listed before follower {k})", p)
        check(len(self.distance) == n, "formation.distance", f"a tuple of {n} values",
               self.distance)
        check(len(self.bearing) == n, "formation.bearing", f"a tuple of {n} values",
               self.bearing)
        for k in range(n):
            require_positive(f"formation.distance[{k}]", self.distance[k])
            check(is_finite(self.bearing[k]) and abs(self.bearing[k]) <= math.pi / 2 + 1e-12,
                   f"formation.bearing[{k}]", "in [-pi/2, pi/2] (Assumption 2)",
                   self.bearing[k])
        if self.switch_time is not None:
            require_nonnegative("formation.switch_time", self.switch_time)
            require_positive("formation.switch_duration", self.switch_duration)
            for name in ("switch_distance", "switch_bearing"):
                val = getattr(self, name)
                check(val is not None and len(val) == n, f"formation.{name}",
                       f"a tuple of {n} values when switch_time is set", val)
            for k in range(n):
                require_positive(f"formation.switch_distance[{k}]", self.switch_distance[k])  # type: ignore[index]
                b = self.switch_bearing[k]  # type: ignore[index]
                check(is_finite(b) and abs(b) <= math.pi / 2 + 1e-12,
                       f"formation.switch_bearing[{k}]", "in [-pi/2, pi/2]", b)

    @property
    def num_followers(self) -> int:
        return len(self.parents)


@dataclass(frozen=True)
class Obstacle:
    """A static circle [m]."""

    x: float
    y: float
    radius: float

    def __post_init__(self) -> None:
        check(is_finite(self.x), "obstacle.x", "finite", self.x)
        check(is_finite(self.y), "obstacle.y", "finite", self.y)
        require_positive("obstacle.radius", self.radius)


@dataclass(frozen=True)
class ObstacleConfig:
    """Static circular obstacles.

    ``fixed``: obstacles at given positions (world frame). ``on_paths``: for each listed
    follower, one obstacle centred on that follower's nominal track (where its slot is
    when the noise-free leader trajectory reaches a time drawn per seed in
    ``encounter_time`` [s], plus ``stagger`` [s] times its position in ``on_paths``), shifted
    outboard by ``lateral_offset`` [m] (away from the leader's centre line, to the left for
    a slot straight behind; negative = inboard). Staggering keeps two followers from
    avoiding at the same time (the method protects leader-follower pairs only).
    """

    fixed: tuple[Obstacle, ...] = ()
    on_paths: tuple[int, ...] = ()
    radius: float = 0.5
    encounter_time: tuple[float, float] = (15.0, 22.0)
    lateral_offset: float = 0.0
    stagger: float = 0.0

    def __post_init__(self) -> None:
        for o in self.fixed:
            check(isinstance(o, Obstacle), "obstacles.fixed", "Obstacle items", o)
        for k in self.on_paths:
            check(isinstance(k, int) and k >= 0, "obstacles.on_paths", "follower indices >= 0", k)
        require_positive("obstacles.radius", self.radius)
        check(len(self.encounter_time) == 2 and all(is_finite(v) for v in self.encounter_time)
               and 0 <= self.encounter_time[0] <= self.encounter_time[1],
               "obstacles.encounter_time", "(lo, hi) with 0 <= lo <= hi [s]", self.encounter_time)
        check(is_finite(self.lateral_offset), "obstacles.lateral_offset", "finite",
               self.lateral_offset)
        require_nonnegative("obstacles.stagger", self.stagger)

    @property
    def count(self) -> int:
        return len(self.fixed) + len(self.on_paths)


@dataclass(frozen=True)
class SensingConfig:
    """Ranges and optional sensing imperfections.

    ``comm_range`` D: communication and sensing range [m]; ``collision_radius`` R_m [m];
    ``max_obstacles`` K: nearest obstacles reported per robot; ``max_neighbors`` Kn:
    nearest other robots reported per follower (for safety filters beyond the paper). Noise and message loss
    are off by default.
    """

    comm_range: float = 5.0
    collision_radius: float = 1.5
    max_obstacles: int = 3
    max_neighbors: int = 3
    distance_noise: float = 0.0  # std [m]
    bearing_noise: float = 0.0  # std [rad]
    velocity_noise: float = 0.0  # std [m/s on v, rad/s on omega]
    message_loss: float = 0.0  # probability a leader message is lost per controller tick

    def __post_init__(self) -> None:
        require_positive("sensing.comm_range", self.comm_range)
        require_positive("sensing.collision_radius", self.collision_radius)
        check(self.collision_radius < self.comm_range, "sensing.collision_radius",
               f"< sensing.comm_range ({self.comm_range})", self.collision_radius)
        check(isinstance(self.max_obstacles, int) and 1 <= self.max_obstacles <= 16,
               "sensing.max_obstacles", "an integer in [1, 16]", self.max_obstacles)
        check(isinstance(self.max_neighbors, int) and 1 <= self.max_neighbors <= 16,
               "sensing.max_neighbors", "an integer in [1, 16]", self.max_neighbors)
        for name in ("distance_noise", "bearing_noise", "velocity_noise"):
            require_nonnegative(f"sensing.{name}", getattr(self, name))
        check(is_finite(self.message_loss) and 0 <= self.message_loss < 1,
               "sensing.message_loss", "in [0, 1)", self.message_loss)


@dataclass(frozen=True)
class InitialConfig:
    """Initial followers' perturbation from their nominal slots (drawn per seed)."""

    distance_offset: float = 0.5  # |d(0) - d_des| <= this [m]
    bearing_offset: float = 0.3  # [rad]
    heading_offset: float = 0.3  # [rad]

    def __post_init__(self) -> None:
        require_nonnegative("initial.distance_offset", self.distance_offset)
        check(is_finite(self.bearing_offset) and 0 <= self.bearing_offset < math.pi / 2,
               "initial.bearing_offset", "in [0, pi/2)", self.bearing_offset)
        check(is_finite(self.heading_offset) and 0 <= self.heading_offset < math.pi,
               "initial.heading_offset", "in [0, pi)", self.heading_offset)


@dataclass(frozen=True)
class RewardConfig:
    """Shaped formation-tracking reward (costs are separate, Safety-Gymnasium style).

    r = w_track [0.5 exp(-(e_d/distance_scale)^2) + 0.5 exp(-(e_psi/bearing_scale)^2)]
        - w_torque mean((tau/tau_max)^2) - w_smooth mean((dtau/tau_max)^2) - w_cost cost
    per follower and env step; positive while tracking well, so ending an episode early
    by crashing is never rewarding. ``cost`` is the step's constraint count (the info's
    ``cost``); ``w_cost`` = 0 keeps costs out of the reward (Safety-Gymnasium style).

    ``relative``: the reward is r minus the r that the inner controller alone (zero
    action) earns on the same seed, in a twin episode run beside it (residual and
    reference modes): the advantage no longer carries the seed's luck (faults,
    disturbance), only what the policy adds. Costs and infos are the policy's own.
    """

    w_track: float = 1.0
    distance_scale: float = 0.5
    bearing_scale: float = 0.3
    w_torque: float = 0.05
    w_smooth: float = 0.05
    w_cost: float = 0.0
    relative: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name != "relative":
                require_nonnegative(f"reward.{f.name}", getattr(self, f.name))
        require_positive("reward.distance_scale", self.distance_scale)
        require_positive("reward.bearing_scale", self.bearing_scale)
        check(isinstance(self.relative, bool), "reward.relative", "a bool", self.relative)


@dataclass(frozen=True)
class SimConfig:
    """Time stepping. The controller period and env step must be whole multiples of dt."""

    physics_dt: float = 0.005  # RK4 sub-step [s]
    controller_dt: float = 0.01  # inner-loop period [s]
    env_dt: float = 0.05  # policy period [s]
    duration: float = 30.0  # episode length [s] (truncation)

    def __post_init__(self) -> None:
        check(is_finite(self.physics_dt) and 0 < self.physics_dt <= 0.05, "sim.physics_dt",
               "in (0, 0.05] s", self.physics_dt)
        for name in ("controller_dt", "env_dt"):
            val = getattr(self, name)
            require_positive(f"sim.{name}", val)
            ratio = val / self.physics_dt
            check(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, f"sim.{name}",
                   f"a whole multiple (>= 1) of sim.physics_dt ({self.physics_dt})", val)
        ratio = self.env_dt / self.controller_dt
        check(abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, "sim.env_dt",
               f"a whole multiple of sim.controller_dt ({self.controller_dt})", self.env_dt)
        check(is_finite(self.duration) and self.duration >= self.env_dt, "sim.duration",
               f">= sim.env_dt ({self.env_dt})", self.duration)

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
    bearing (added after the controller's own obstacle strategy). a = +-1 reaches the edge
    of the offset band, at most ``reference_distance`` [m] / ``reference_bearing`` [rad]
    and always keeping d_des + offset inside (R_m + reference_margin, D -
    reference_margin) and |psi_des + offset| <= pi/2 (Assumption 2); the offsets follow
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

    def __post_init__(self) -> None:
        require_one_of("action.mode", self.mode, ACTION_MODES)
        require_positive("action.torque_limit", self.torque_limit)
        check(is_finite(self.residual_scale) and 0 <= self.residual_scale <= 1,
               "action.residual_scale", "in [0, 1]", self.residual_scale)
        check(isinstance(self.saturate, bool), "action.saturate", "a bool", self.saturate)
        require_one_of("action.residual_hold", self.residual_hold, RESIDUAL_HOLDS)
        require_nonnegative("action.reference_distance", self.reference_distance)
        check(is_finite(self.reference_bearing) and 0 <= self.reference_bearing <= math.pi,
               "action.reference_bearing", "in [0, pi]", self.reference_bearing)
        for name in ("reference_distance_rate", "reference_bearing_rate"):
            require_positive(f"action.{name}", getattr(self, name))
        require_nonnegative("action.reference_margin", self.reference_margin)
        require_positive("action.reference_time_constant", self.reference_time_constant)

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
            check(isinstance(getattr(self, f.name), bool), f"observation.{f.name}", "a bool",
                   getattr(self, f.name))


@dataclass(frozen=True)
class TerminationConfig:
    """What ends an episode (all agents together). Default: any collision."""

    on_collision: bool = True
    on_disconnect: bool = False
    on_funnel_violation: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check(isinstance(getattr(self, f.name), bool), f"termination.{f.name}", "a bool",
                   getattr(self, f.name))


@dataclass(frozen=True)
class EnvConfig:
    """A whole scenario: everything random is drawn from the episode seed at reset."""

    name: str = "default"
    description: str = ""
    model: ModelConfig = field(default_factory=ModelConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    leader: LeaderConfig = field(default_factory=LeaderConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    obstacles: ObstacleConfig = field(default_factory=ObstacleConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    random_per_seed: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = self.formation.num_followers
        R, D = self.sensing.collision_radius, self.sensing.comm_range
        for k in range(n):  # Assumption 2: R_m < d_des < D
            for name, vals in (("distance", self.formation.distance),
                               ("switch_distance", self.formation.switch_distance)):
                if vals is None:
                    continue
                check(R < vals[k] < D, f"formation.{name}[{k}]",
                       f"in (collision_radius, comm_range) = ({R}, {D}) (Assumption 2)", vals[k])
        for iv in self.faults.intervals:
            check(iv.follower < n, "fault.follower", f"an integer in [0, {n - 1}]", iv.follower)
        for k in self.obstacles.on_paths:
            check(k < n, "obstacles.on_paths", f"follower indices in [0, {n - 1}]", k)
        for k in range(n):
            d0 = self.formation.distance[k]
            check(self.initial.distance_offset < min(d0 - R, D - d0), "initial.distance_offset",
                   f"< min(d_des - R_m, D - d_des) = {min(d0 - R, D - d0):.3g} for follower {k}",
                   self.initial.distance_offset)
        from formation_env.formation import check_slot_spacing  # validation needs geometry

        check_slot_spacing(self)
        if self.reward.relative:
            check(self.action.uses_controller, "reward.relative",
                   "False in torque mode (there is no inner controller to compare with)", True)
        if self.action.mode == "reference":
            from formation_env.reference import offset_bounds  # validates the offset band

            offset_bounds(self)

    @property
    def num_followers(self) -> int:
        return self.formation.num_followers

    def replace(self, **changes: Any) -> "EnvConfig":
        """A copy with top-level sections or dotted fields changed, e.g.
        ``cfg.replace(**{"sim.physics_dt": 0.001, "action.mode": "torque"})``."""
        return from_dict(_merge(to_dict(self), _expand_dotted(changes)))

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "EnvConfig":
        return from_dict(data)


_SECTIONS: dict[str, type] = {
    "model": ModelConfig,
    "disturbance": DisturbanceConfig,
    "faults": FaultConfig,
    "leader": LeaderConfig,
    "formation": FormationConfig,
    "obstacles": ObstacleConfig,
    "sensing": SensingConfig,
    "initial": InitialConfig,
    "reward": RewardConfig,
    "sim": SimConfig,
    "action": ActionConfig,
    "termination": TerminationConfig,
    "observation": ObservationConfig,
}


def to_dict(obj: Any) -> Any:
    """Plain, JSON-able data of a config (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (tuple, list)):
        return [to_dict(x) for x in obj]
    return obj


def _tuple(x: Any) -> Any:
    if isinstance(x, list):
        return tuple(_tuple(v) for v in x)
    return x


def _build(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"{prefix} must be a mapping; got {data!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ValueError(f"{prefix}: unknown field(s) {sorted(unknown)}; allowed: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for key, val in data.items():
        if cls is ModelConfig and key == "robot":
            kwargs[key] = _build(RobotParams, val, f"{prefix}.robot")
        elif cls is FaultConfig and key == "intervals":
            kwargs[key] = tuple(_build(FaultInterval, v, f"{prefix}.intervals[]")
                                for v in require_list(f"{prefix}.intervals", val))
        elif cls is ObstacleConfig and key == "fixed":
            kwargs[key] = tuple(_build(Obstacle, v, f"{prefix}.fixed[]")
                                for v in require_list(f"{prefix}.fixed", val))
        else:
            kwargs[key] = _tuple(val)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a wrongly typed value
        raise ValueError(f"{prefix}: {exc}") from exc


def from_dict(data: Mapping[str, Any]) -> EnvConfig:
    """Build and validate an :class:`EnvConfig` from plain data."""
    if not isinstance(data, Mapping):
        raise ValueError(f"config must be a mapping; got {type(data).__name__}")
    allowed = set(_SECTIONS) | {"name", "description", "random_per_seed"}
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f"config: unknown section(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
    kwargs: dict[str, Any] = {}
    for key, val in data.items():
        if key in _SECTIONS:
            kwargs[key] = _build(_SECTIONS[key], val, key)
        else:
            kwargs[key] = _tuple(val)
    return EnvConfig(**kwargs)


def _expand_dotted(changes: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, val in changes.items():
        val = to_dict(val)
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = val
    return out


def _merge(base: dict[str, Any], new: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, val in new.items():
        if isinstance(val, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], val)
        else:
            out[key] = val
    return out
