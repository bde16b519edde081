"""The inner-loop controller interface (docs/architecture.md: how to add a controller).

An inner-loop controller runs between policy actions at its own period (a multiple of
the physics sub-step). It is batched over ``(batch, follower)`` and sees only a
:class:`~formation_env.sensing.Sensing` record plus its own state: never fault truth or
the robots' true parameters. What it may know by design (nominal geometry, ranges,
torque limit) comes in a :class:`ControllerContext` at construction
(:func:`controller_context` of a scenario); :func:`resolve_controller` turns what
:class:`~formation_env.core.FormationSim` is given (None, a registered name or an object)
into the controller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from formation_env import registry
from formation_env.sensing import Sensing

if TYPE_CHECKING:
    from formation_env.config import EnvConfig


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
        compiled: the simulator runs the compiled engine: a controller with a compiled
            step of its own uses it when numba is there (else its numpy step), so a
            controller built by name follows the engine chosen for the simulator.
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
    compiled: bool = True


@runtime_checkable
class InnerController(Protocol):
    """Batched inner-loop controller.

    ``funnel_violation`` is a (B, F) bool array, True where the controller's normalised
    errors reached ``|z| >= 1`` since the last reset (controllers without funnels keep it
    False). It must never produce NaN: transforms saturate numerically.

    Optional, for speed: ``compiled_env_step()`` returning ``(env_step, state)`` (or None)
    and ``compiled_done(state, torque)`` let :class:`~formation_env.core.FormationSim` run a
    whole env step in one compiled call (:mod:`formation_env.compiled.env_step`).

    Stepping over an active mask (``FormationSim.step(..., active=)``,
    :mod:`formation_env.active`): :meth:`step` still receives every environment, and the
    simulator afterwards writes back the inactive environments' rows of every array with
    the batch axis first that the controller's attributes hold (at any depth), so
    per-environment state belongs in such arrays; a compiled env step is called only for
    runs of active environments and must leave every other row of its state as it was.
    """

    @property
    def funnel_violation(self) -> np.ndarray: ...

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        """Initialise internal state for environments where ``mask`` (B,) is True."""

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Advance internal state by ``dt`` [s]; return wheel torques (B, F, 2) [N m],
        [right, left]."""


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


def resolve_controller(controller: Any, context: ControllerContext) -> InnerController:
    """None (zero torque), a registered name (:mod:`formation_env.registry`) or an
    InnerController object -> the controller."""
    if controller is None:
        return ZeroController(context)
    if isinstance(controller, str):
        return registry.make_controller(controller, context)
    if not isinstance(controller, InnerController):
        raise ValueError(
            "controller must be None, a registered controller name "
            f"{registry.names()}, or an object with reset(mask, sensing), "
            f"step(sensing, dt) and funnel_violation; got {controller!r}"
        )
    return controller


def controller_context(config: EnvConfig, compiled: bool = True) -> ControllerContext:
    """What an inner controller may know of a scenario by design: nominal values only;
    ``compiled``: the simulator's engine is the compiled one."""
    robot = config.model.robot
    return ControllerContext(
        num_followers=config.num_followers,
        parents=tuple(config.formation.parents),
        axle_offset=robot.axle_offset,
        wheel_radius=robot.wheel_radius,
        half_track=robot.half_track,
        nominal_mass=robot.total_mass,
        nominal_inertia=robot.total_inertia,
        collision_radius=config.sensing.collision_radius,
        comm_range=config.sensing.comm_range,
        torque_limit=config.action.torque_limit,
        control_period=config.sim.controller_dt,
        compiled=bool(compiled),
    )
