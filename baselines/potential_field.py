"""Classical tracker plus artificial potential-field obstacle repulsion (the approach the
paper argues against, kept for the comparison).

The repulsive potential of each sensed obstacle is the classical Khatib form on the
clearance ``c = d_surface - R_m`` (objective (3) wants c > 0):

    U = 1/2 k_rep (1/c - 1/c0)^2  for c < c0, else 0,

whose negative gradient is a velocity ``k_rep (1/c - 1/c0) / c^2`` directed away from the
obstacle centre. It is added to the body-frame velocity of the follower's centre of mass
asked for by the l-psi law, ``(v, a omega)``, then mapped back to (v_ref, omega_ref). All
obstacles in range contribute (sum). c is floored at ``min_clearance`` so the field stays
finite. Shapes: (B, F), obstacles (B, F, K); torques (B, F, 2) [N m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from baselines.classical import ClassicalConfig, ClassicalController
from formation_env.controller import ControllerContext
from formation_env.sensing import Sensing
from formation_env.validation import require_positive

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PotentialFieldConfig:
    """Attributes:
    tracker: the underlying :class:`ClassicalConfig`.
    repulsion_gain: k_rep [m^3/s] > 0.
    influence_clearance: c0 [m] > 0, clearance beyond which an obstacle is ignored.
    min_clearance: floor of c [m] > 0 (keeps the field finite).
    max_repulsion: bound on the repulsive speed [m/s] > 0.
    """

    tracker: ClassicalConfig = field(default_factory=ClassicalConfig)
    repulsion_gain: float = 1.0
    influence_clearance: float = 1.5
    min_clearance: float = 0.05
    max_repulsion: float = 3.0

    def __post_init__(self) -> None:
        for name in ("repulsion_gain", "influence_clearance", "min_clearance", "max_repulsion"):
            require_positive(name, getattr(self, name))
        if not isinstance(self.tracker, ClassicalConfig):
            raise ValueError("tracker must be a ClassicalConfig")


def repulsive_velocity(
    sensing: Sensing, collision_radius: float, config: PotentialFieldConfig
) -> tuple[Array, Array]:
    """Body-frame (forward, left) repulsive velocity of the CoM [m/s], each (B, F)."""
    c = np.maximum(
        np.asarray(sensing.obstacle_distance, dtype=float) - collision_radius, config.min_clearance
    )
    c0 = config.influence_clearance
    mag = np.where(
        np.asarray(sensing.obstacle_mask, dtype=bool) & (c < c0),
        config.repulsion_gain * (1.0 / c - 1.0 / c0) / c**2,
        0.0,
    )
    bearing = np.asarray(sensing.obstacle_bearing, dtype=float)
    fx = -(mag * np.cos(bearing)).sum(axis=-1)
    fy = -(mag * np.sin(bearing)).sum(axis=-1)
    norm = np.hypot(fx, fy)
    scale = np.where(
        norm > config.max_repulsion, config.max_repulsion / np.maximum(norm, 1e-12), 1.0
    )
    return fx * scale, fy * scale


class PotentialFieldController(ClassicalController):
    """:class:`ClassicalController` whose CoM velocity reference gets an obstacle repulsion."""

    def __init__(
        self, context: ControllerContext, config: PotentialFieldConfig | None = None
    ) -> None:
        self.field_config = PotentialFieldConfig() if config is None else config
        super().__init__(context, self.field_config.tracker)

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Torques (B, F, 2) [N m], [right, left]."""
        v_ref, omega_ref = self.body_velocity_ref(sensing)
        fx, fy = repulsive_velocity(sensing, self.context.collision_radius, self.field_config)
        a = self.context.axle_offset
        v_ref = v_ref + fx  # body-frame CoM velocity is (v, a omega)
        omega_ref = omega_ref + fy / a
        return self._torque(v_ref, omega_ref, sensing, dt)
