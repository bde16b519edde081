"""The inner-loop controller interface (docs/architecture.md: how to add a controller).

An inner-loop controller runs between policy actions at its own period (a multiple of
the physics sub-step). It is batched over ``(batch, follower)`` and sees only a
:class:`~formation_env.sensing.Sensing` record plus its own state: never fault truth or
the robots' true parameters. What it may know by design (nominal geometry, ranges,
torque limit) comes in a :class:`ControllerContext` at construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from formation_env.sensing import Sensing


@dataclass(frozen=True)
class ControllerContext:
    """Design-time knowledge a controller may use (nominal, never the true values).

    Attributes:
        num_followers: F.
        parents: (F,) robot index of each follower's leader (0 = root leader,
            k + 1 = follower k).
        axle_offset: nominal a, rear axle to centre of mass [m].
        wheel_radius: nominal r [m].
        half_track: nominal b, wheel to symmetry axis [m].
        nominal_mass: nominal m = m_c + 2 m_w [kg].
        nominal_inertia: nominal I [kg m^2].
        collision_radius: R_m [m].
        comm_range: D [m].
        torque_limit: tau_max [N m] per wheel.
        control_period: the controller's period [s].
    """

    num_followers: int
    parents: tuple[int, ...]
    axle_offset: float
    wheel_radius: float
    half_track: float
    nominal_mass: float
    nominal_inertia: float
    collision_radius: float
    comm_range: float
    torque_limit: float
    control_period: float


@runtime_checkable
class InnerController(Protocol):
    """Batched inner-loop controller.

    ``funnel_violation`` is a (B, F) bool array, True where the controller's normalised
    errors reached |z| >= 1 since the last reset (controllers without funnels keep it
    False). It must never produce NaN: transforms saturate numerically.

    Optional, for speed: ``compiled_env_step()`` returning ``(env_step, state)`` (or None)
    and ``compiled_done(state, torque)`` let :class:`~formation_env.core.FormationSim` run a
    whole env step in one compiled call (:mod:`formation_env.compiled.env_step`).
    """

    @property
    def funnel_violation(self) -> np.ndarray: ...

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        """Initialise internal state for environments where ``mask`` (B,) is True."""

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Advance internal state by ``dt`` [s]; return wheel torques (B, F, 2) [N m], [right, left]."""


class ZeroController:
    """Commands zero torque; the inner loop of pure ``torque`` mode is no loop at all."""

    def __init__(self, context: ControllerContext | None = None) -> None:
        self.funnel_violation: np.ndarray = np.zeros((0, 0), dtype=bool)

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        if self.funnel_violation.shape != sensing.distance.shape:
            self.funnel_violation = np.zeros(sensing.distance.shape, dtype=bool)
        self.funnel_violation[mask] = False

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        return np.zeros(sensing.distance.shape + (2,))
