"""Reference inner-loop controllers for formation_env.

Each has a factory in :mod:`baselines.factories`, registered with the simulator through
the entry-point group ``formation_env.controllers`` (``pyproject.toml``), so
``FormationSim(config, controller="ppc")`` finds it by name without the simulator importing
this package; importing it registers them too (:func:`formation_env.registry.register`, in
the order below, so every list of names starts with them). ``CONTROLLERS`` lists this
package's names; :func:`formation_env.registry.controller_names` lists every registered
controller, those of other installed packages included. ``make_controller(name, context,
**overrides)`` builds any registered controller by name. Overrides are fields of the
controller's config dataclass (unknown names raise ValueError):

- ``ppc``: the paper's adaptive PPC, regularised variant (:mod:`baselines.ppc`).
- ``ppc-nonadaptive``: the same with zeta_hat = 0, rho_hat = 1 frozen.
- ``ppc-printed``: the PPC law as printed (exact 1/eps terms), documented to fail.
- ``classical``: l-psi tracker + PI velocity loop (:mod:`baselines.classical`).
- ``potential-field``: classical + potential-field obstacle repulsion.

Beyond the paper (options measured against it, docs/results.md):

- ``ppc-own``: ``ppc`` with the obstacle strategy's side chosen from the follower's own
  side of the obstacle (``obstacle={"avoid_side": "own"}``).
- ``ppc-safe``, ``ppc-own-safe``, ``classical-safe``: that controller wrapped in the
  collision-avoidance safety filter of :mod:`baselines.safety_filter` (PPC: a clamp of
  the desired bearing so that no follower aims through a sensed neighbour; classical:
  that clamp plus a CBF on the wheel torques bounding the approach speed to every sensed
  robot). Overrides: the inner controller's fields, plus ``safety`` = a dict of
  :class:`SafetyFilterConfig` fields.
- ``ppc-smooth-start``: ``ppc`` with the centred distance normalisation and a 3 s smooth
  start of the reference (the start-transient remedy of docs/sensitivity.md).
- ``ppc-tuned``: ``ppc`` with the bearing funnel rate 0.15 1/s, the plain tuning of the
  paper's law that held its objectives over the widest region of the sensitivity map.
- ``ppc-deep``: the smooth start, 1 s longer per tree level, plus bearing funnels that
  close more slowly with the follower's depth in the tree (``depth_relax = 2``), for deep
  trees.
"""

from __future__ import annotations

from typing import Any

from baselines.classical import ClassicalConfig, ClassicalController
from baselines.factories import FACTORIES
from baselines.obstacle_strategy import ObstacleStrategyConfig
from baselines.potential_field import PotentialFieldConfig, PotentialFieldController
from baselines.ppc import PPCConfig, PPCController
from baselines.safety_filter import SafetyFilterConfig, SafetyFilteredController
from formation_env import registry
from formation_env.controller import ControllerContext, InnerController

__all__ = [
    "CONTROLLERS",
    "ClassicalConfig",
    "ClassicalController",
    "ObstacleStrategyConfig",
    "PPCConfig",
    "PPCController",
    "PotentialFieldConfig",
    "PotentialFieldController",
    "SafetyFilterConfig",
    "SafetyFilteredController",
    "make_controller",
]

CONTROLLERS = tuple(FACTORIES)
"""The reference controllers of this package (every registered controller:
:func:`formation_env.registry.controller_names`)."""

for _name, _factory in FACTORIES.items():  # the same factories as the entry points
    registry.register(_name, _factory, exist_ok=True)


def make_controller(name: str, context: ControllerContext, **overrides: Any) -> InnerController:
    """Controller ``name`` (one of :data:`CONTROLLERS`, or any other registered controller:
    :func:`formation_env.registry.make_controller`) for ``context``.

    ``overrides`` replace fields of its config (``PPCConfig``, ``ClassicalConfig`` or
    ``PotentialFieldConfig``); the PPC's ``obstacle`` may be given as a dict of
    :class:`ObstacleStrategyConfig` fields, the potential field's ``tracker`` as a dict of
    :class:`ClassicalConfig` fields, the ``-safe`` variants' ``safety`` as a dict of
    :class:`SafetyFilterConfig` fields.
    """
    return registry.make_controller(name, context, **overrides)  # unknown: names them all
