"""Frozen, validated configuration for a formation-tracking scenario.

Every dataclass validates itself once at construction and raises ``ValueError`` naming
the field and its allowed range. Units: metres, radians, seconds, kilograms, newton
metres. ``EnvConfig.from_dict`` / ``to_dict`` round-trip through plain data (YAML/JSON).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from formation_env.config.task import (
    ACTION_MODES,
    REFERENCE_COMMANDS,
    RESIDUAL_HOLDS,
    ActionConfig,
    ObservationConfig,
    RewardConfig,
    SimConfig,
    SuccessConfig,
    TerminationConfig,
)
from formation_env.config.world import (
    DISTURBANCE_KINDS,
    FAULT_KINDS,
    LEADER_KINDS,
    MODEL_KINDS,
    TOPOLOGIES,
    DisturbanceConfig,
    FaultConfig,
    FaultInterval,
    FormationConfig,
    InitialConfig,
    LeaderConfig,
    ModelConfig,
    Obstacle,
    ObstacleConfig,
    RobotParams,
    SensingConfig,
)
from formation_env.validation import check, require_list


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
    success: SuccessConfig = field(default_factory=SuccessConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    random_per_seed: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = self.formation.num_followers
        R, D = self.sensing.collision_radius, self.sensing.comm_range
        for k in range(n):  # Assumption 2: R_m < d_des < D
            for name, vals in (
                ("distance", self.formation.distance),
                ("switch_distance", self.formation.switch_distance),
            ):
                if vals is None:
                    continue
                check(
                    R < vals[k] < D,
                    f"formation.{name}[{k}]",
                    f"in (collision_radius, comm_range) = ({R}, {D}) (Assumption 2)",
                    vals[k],
                )
        for iv in self.faults.intervals:
            check(iv.follower < n, "fault.follower", f"an integer in [0, {n - 1}]", iv.follower)
        for i, k in enumerate(self.obstacles.on_paths):
            check(k < n, f"obstacles.on_paths[{i}]", f"a follower index in [0, {n - 1}]", k)
        for k in range(n):
            d0 = self.formation.distance[k]
            check(
                self.initial.distance_offset < min(d0 - R, D - d0),
                "initial.distance_offset",
                f"< min(d_des - R_m, D - d_des) = {min(d0 - R, D - d0):.3g} for follower {k}",
                self.initial.distance_offset,
            )
        from formation_env.formation import check_slot_spacing  # validation needs geometry

        check_slot_spacing(self)
        if self.reward.relative:
            check(
                self.action.uses_controller,
                "reward.relative",
                "False in torque mode (there is no inner controller to compare with)",
                True,
            )
        start = self.action.reference_start
        check(
            not start or len(start) == n,
            "action.reference_start",
            f"empty or one pair per follower ({n})",
            len(start),
        )
        if self.action.mode == "reference":
            from formation_env.reference import offset_bounds  # validates the offset band

            offset_bounds(self)

    @property
    def num_followers(self) -> int:
        return self.formation.num_followers

    def replace(self, **changes: Any) -> EnvConfig:
        """A copy with top-level sections or dotted fields changed, e.g.
        ``cfg.replace(**{"sim.physics_dt": 0.001, "action.mode": "torque"})``."""
        return from_dict(_merge(to_dict(self), _expand_dotted(changes)))

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnvConfig:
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
    "success": SuccessConfig,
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
            kwargs[key] = _build_items(FaultInterval, val, f"{prefix}.intervals")
        elif cls is ObstacleConfig and key == "fixed":
            kwargs[key] = _build_items(Obstacle, val, f"{prefix}.fixed")
        else:
            kwargs[key] = _tuple(val)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a wrongly typed value
        raise ValueError(f"{prefix}: {exc}") from exc


def _build_items(cls: type, data: Any, prefix: str) -> tuple[Any, ...]:
    """A list of ``cls`` items; an error names the item's index (``obstacles.fixed[2]``)."""
    items = []
    for i, item in enumerate(require_list(prefix, data)):
        where = f"{prefix}[{i}]"
        try:
            items.append(_build(cls, item, where))
        except ValueError as exc:
            if str(exc).startswith(where):
                raise
            raise ValueError(f"{where}: {exc}") from None
    return tuple(items)


def from_dict(data: Mapping[str, Any]) -> EnvConfig:
    """Build and validate an :class:`EnvConfig` from plain data."""
    if not isinstance(data, Mapping):
        raise ValueError(f"config must be a mapping; got {type(data).__name__}")
    allowed = set(_SECTIONS) | {"name", "description", "random_per_seed"}
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(
            f"config: unknown section(s) {sorted(unknown)}; allowed: {sorted(allowed)}"
        )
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


__all__ = [
    "ACTION_MODES",
    "DISTURBANCE_KINDS",
    "FAULT_KINDS",
    "LEADER_KINDS",
    "MODEL_KINDS",
    "REFERENCE_COMMANDS",
    "RESIDUAL_HOLDS",
    "TOPOLOGIES",
    "ActionConfig",
    "DisturbanceConfig",
    "EnvConfig",
    "FaultConfig",
    "FaultInterval",
    "FormationConfig",
    "InitialConfig",
    "LeaderConfig",
    "ModelConfig",
    "Obstacle",
    "ObstacleConfig",
    "ObservationConfig",
    "RewardConfig",
    "RobotParams",
    "SensingConfig",
    "SimConfig",
    "SuccessConfig",
    "TerminationConfig",
    "from_dict",
    "to_dict",
]
