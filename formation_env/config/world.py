"""Configuration of the world: robots and their model, disturbance, faults, the leader,
the formation, obstacles, sensing and the initial state (frozen, validated dataclasses;
see :mod:`formation_env.config`)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

from formation_env.config.task import MAX_DURATION
from formation_env.validation import (
    check,
    is_finite,
    require_nonnegative,
    require_one_of,
    require_positive,
)

LEADER_KINDS = ("straight", "circle", "sinusoid", "figure_eight", "random", "straight_turn")
FAULT_KINDS = ("none", "paper", "random", "dead_wheel", "custom")
DISTURBANCE_KINDS = ("none", "sinusoid", "random")
MODEL_KINDS = ("printed", "physical")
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
    ``kind="physical"``: the physical (v, omega)-space model derived from the wheel-space
    model (docs/paper_mapping.md, eq. (2)).
    ``uncertainty``: each follower's true mass, inertia and damping parameters are drawn
    per episode uniformly within +-uncertainty of nominal (geometry r, b, a exact).
    """

    kind: str = "printed"
    robot: RobotParams = field(default_factory=RobotParams)
    uncertainty: float = 0.2

    def __post_init__(self) -> None:
        require_one_of("model.kind", self.kind, MODEL_KINDS)
        check(
            is_finite(self.uncertainty) and 0 <= self.uncertainty < 1,
            "model.uncertainty",
            "in [0, 1)",
            self.uncertainty,
        )


@dataclass(frozen=True)
class DisturbanceConfig:
    """Unknown bounded disturbance tau_d(t) = B w(t); w in wheel-torque units [N m].

    ``sinusoid``: w_k = amplitude_k sin(frequency_k t + phase), random phase per seed.
    ``random``: a sum of ``components`` sinusoids with random frequencies in
    (0, max_frequency] and phases, scaled so ``|w_k| <= amplitude_k``.
    """

    kind: str = "sinusoid"
    amplitude: tuple[float, float] = (0.5, 0.3)  # [N m] per wheel-equivalent channel
    frequency: tuple[float, float] = (0.5, 0.3)  # [rad/s]
    max_frequency: float = 2.0
    components: int = 3

    def __post_init__(self) -> None:
        require_one_of("disturbance.kind", self.kind, DISTURBANCE_KINDS)
        check(
            len(self.amplitude) == 2 and all(is_finite(a) and a >= 0 for a in self.amplitude),
            "disturbance.amplitude",
            "two finite numbers >= 0",
            self.amplitude,
        )
        check(
            len(self.frequency) == 2 and all(is_finite(a) and a >= 0 for a in self.frequency),
            "disturbance.frequency",
            "two finite numbers >= 0",
            self.frequency,
        )
        require_positive("disturbance.max_frequency", self.max_frequency)
        check(
            isinstance(self.components, int) and 1 <= self.components <= 16,
            "disturbance.components",
            "an integer in [1, 16]",
            self.components,
        )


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
        check(
            isinstance(self.follower, int) and self.follower >= 0,
            "fault.follower",
            "an integer >= 0",
            self.follower,
        )
        require_one_of("fault.wheel", self.wheel, (0, 1))
        require_nonnegative("fault.start", self.start)
        check(is_finite(self.end) and self.end > self.start, "fault.end", "> fault.start", self.end)
        check(
            is_finite(self.effectiveness) and 0 <= self.effectiveness <= 1,
            "fault.effectiveness",
            "in [0, 1]",
            self.effectiveness,
        )
        for name in ("bias", "bias_amplitude", "bias_frequency"):
            check(is_finite(getattr(self, name)), f"fault.{name}", "finite", getattr(self, name))


@dataclass(frozen=True)
class FaultConfig:
    """Fault schedule family.

    ``none``; ``paper``: a fixed intermittent schedule (docs/paper_mapping.md, (3)-(4);
    rescaled to the episode); ``random``: per seed, each follower wheel gets up to ``max_intervals``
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
        check(
            isinstance(self.max_intervals, int) and 0 <= self.max_intervals <= 16,
            "faults.max_intervals",
            "an integer in [0, 16]",
            self.max_intervals,
        )
        check(
            is_finite(self.probability) and 0 <= self.probability <= 1,
            "faults.probability",
            "in [0, 1]",
            self.probability,
        )
        require_positive("faults.min_duration", self.min_duration)
        check(
            is_finite(self.max_duration) and self.max_duration >= self.min_duration,
            "faults.max_duration",
            ">= faults.min_duration",
            self.max_duration,
        )
        check(
            is_finite(self.effectiveness_floor) and 0 <= self.effectiveness_floor <= 1,
            "faults.effectiveness_floor",
            "in [0, 1]",
            self.effectiveness_floor,
        )
        check(
            is_finite(self.effectiveness_ceiling)
            and self.effectiveness_floor <= self.effectiveness_ceiling <= 1,
            "faults.effectiveness_ceiling",
            "in [effectiveness_floor, 1]",
            self.effectiveness_ceiling,
        )
        require_nonnegative("faults.max_bias", self.max_bias)
        for iv in self.intervals:
            check(isinstance(iv, FaultInterval), "faults.intervals", "FaultInterval items", iv)
        by_wheel = sorted(self.intervals, key=lambda i: (i.follower, i.wheel, i.start))
        for prev, cur in itertools.pairwise(by_wheel):
            if (prev.follower, prev.wheel) == (cur.follower, cur.wheel):
                check(
                    cur.start >= prev.end,
                    "faults.intervals",
                    f"disjoint per follower and wheel (follower {cur.follower} wheel "
                    f"{cur.wheel}: [{prev.start}, {prev.end}) overlaps [{cur.start}, {cur.end}))",
                    cur.start,
                )


@dataclass(frozen=True)
class LeaderConfig:
    """Kinematic trajectory of the root leader (Assumption 1: bounded v, omega).

    v(t) = speed (1 - exp(-t / ramp_time)) (smooth start) times a kind-dependent
    modulation; omega(t) by ``kind``:
    straight: 0; circle: turn_rate; sinusoid: turn_rate sin(2 pi t / period + phase);
    figure_eight: (2 pi^2 / period) sin(2 pi t / period) (a loop each way);
    random: a sum of 3 sinusoids with random periods in [period/2, 2 period],
    ``|omega| <= turn_rate``;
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
        check(
            is_finite(self.turn_rate) and abs(self.turn_rate) <= 2.0,
            "leader.turn_rate",
            "finite with |turn_rate| <= 2 rad/s",
            self.turn_rate,
        )
        require_positive("leader.period", self.period)
        require_nonnegative("leader.turn_time", self.turn_time)
        check(
            is_finite(self.randomize) and 0 <= self.randomize < 1,
            "leader.randomize",
            "in [0, 1)",
            self.randomize,
        )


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
        check(
            isinstance(self.parents, (tuple, list)) and len(self.parents) >= 1,
            "formation.parents",
            "a non-empty tuple",
            self.parents,
        )
        n = len(self.parents)
        for k, p in enumerate(self.parents):
            check(
                isinstance(p, int) and 0 <= p <= k,
                f"formation.parents[{k}]",
                f"an integer in [0, {k}] (a robot listed before follower {k})",
                p,
            )
        for name in ("distance", "bearing"):
            val = getattr(self, name)
            check(
                isinstance(val, (tuple, list)) and len(val) == n,
                f"formation.{name}",
                f"a tuple of {n} values",
                val,
            )
        for k in range(n):
            require_positive(f"formation.distance[{k}]", self.distance[k])
            check(
                is_finite(self.bearing[k]) and abs(self.bearing[k]) <= math.pi / 2 + 1e-12,
                f"formation.bearing[{k}]",
                "in [-pi/2, pi/2] (Assumption 2)",
                self.bearing[k],
            )
        if self.switch_time is not None:
            require_nonnegative("formation.switch_time", self.switch_time)
            require_positive("formation.switch_duration", self.switch_duration)
        for name in ("switch_distance", "switch_bearing"):  # checked whenever given
            val = getattr(self, name)
            if val is not None or self.switch_time is not None:
                check(
                    isinstance(val, (tuple, list)) and len(val) == n,
                    f"formation.{name}",
                    f"a tuple of {n} values"
                    + (" when switch_time is set" if self.switch_time is not None else ""),
                    val,
                )
        for k in range(n if self.switch_distance is not None else 0):
            require_positive(f"formation.switch_distance[{k}]", self.switch_distance[k])  # type: ignore[index]
        for k in range(n if self.switch_bearing is not None else 0):
            b = self.switch_bearing[k]  # type: ignore[index]
            check(
                is_finite(b) and abs(b) <= math.pi / 2 + 1e-12,
                f"formation.switch_bearing[{k}]",
                "in [-pi/2, pi/2]",
                b,
            )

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
        for i, o in enumerate(self.fixed):
            check(isinstance(o, Obstacle), f"obstacles.fixed[{i}]", "an Obstacle", o)
        for i, k in enumerate(self.on_paths):
            check(
                isinstance(k, int) and not isinstance(k, bool) and k >= 0,
                f"obstacles.on_paths[{i}]",
                "a follower index >= 0",
                k,
            )
        require_positive("obstacles.radius", self.radius)
        check(
            len(self.encounter_time) == 2
            and all(is_finite(v) for v in self.encounter_time)
            and 0 <= self.encounter_time[0] <= self.encounter_time[1],
            "obstacles.encounter_time",
            "(lo, hi) with 0 <= lo <= hi [s]",
            self.encounter_time,
        )
        check(
            is_finite(self.lateral_offset),
            "obstacles.lateral_offset",
            "finite",
            self.lateral_offset,
        )
        require_nonnegative("obstacles.stagger", self.stagger)
        last = self.encounter_time[1] + self.stagger * max(len(self.on_paths) - 1, 0)
        check(
            last <= MAX_DURATION,
            "obstacles.encounter_time and obstacles.stagger",
            f"such that the last encounter, encounter_time[1] + stagger x (len(on_paths) "
            f"- 1), is at most {MAX_DURATION:g} s (the longest episode; the leader's track "
            "is computed up to it)",
            last,
        )

    @property
    def count(self) -> int:
        return len(self.fixed) + len(self.on_paths)


@dataclass(frozen=True)
class SensingConfig:
    """Ranges and optional sensing imperfections.

    ``comm_range`` D: communication and sensing range [m]; ``collision_radius`` R_m [m];
    ``max_obstacles`` K: nearest obstacles reported per robot; ``max_neighbors`` Kn:
    nearest other robots reported per follower (for safety filters beyond the paper).
    Noise and message loss are off by default.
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
        check(
            self.collision_radius < self.comm_range,
            "sensing.collision_radius",
            f"< sensing.comm_range ({self.comm_range})",
            self.collision_radius,
        )
        check(
            isinstance(self.max_obstacles, int) and 1 <= self.max_obstacles <= 16,
            "sensing.max_obstacles",
            "an integer in [1, 16]",
            self.max_obstacles,
        )
        check(
            isinstance(self.max_neighbors, int) and 1 <= self.max_neighbors <= 16,
            "sensing.max_neighbors",
            "an integer in [1, 16]",
            self.max_neighbors,
        )
        for name in ("distance_noise", "bearing_noise", "velocity_noise"):
            require_nonnegative(f"sensing.{name}", getattr(self, name))
        check(
            is_finite(self.message_loss) and 0 <= self.message_loss < 1,
            "sensing.message_loss",
            "in [0, 1)",
            self.message_loss,
        )


@dataclass(frozen=True)
class InitialConfig:
    """Initial followers' perturbation from their nominal slots (drawn per seed)."""

    distance_offset: float = 0.5  # |d(0) - d_des| <= this [m]
    bearing_offset: float = 0.3  # [rad]
    heading_offset: float = 0.3  # [rad]

    def __post_init__(self) -> None:
        require_nonnegative("initial.distance_offset", self.distance_offset)
        check(
            is_finite(self.bearing_offset) and 0 <= self.bearing_offset < math.pi / 2,
            "initial.bearing_offset",
            "in [0, pi/2)",
            self.bearing_offset,
        )
        check(
            is_finite(self.heading_offset) and 0 <= self.heading_offset < math.pi,
            "initial.heading_offset",
            "in [0, pi)",
            self.heading_offset,
        )
