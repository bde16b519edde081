"""What the sensitivity map sweeps: scenes, axes, 2-D maps, tuning candidates, region.

Everything here is data plus the functions that turn it into
:class:`~training.studies.sensitivity_run.Cell` objects; :mod:`training.studies.sensitivity` runs
them.

- **Scenes** (the geometry a tuning is judged on), all built on the ``default`` preset
  (3 followers: leader -> 0 at psi_d = +pi/4, leader -> 1 at -pi/4, 0 -> 2 at psi_d = 0;
  paper-like faults, disturbance, +-20 % parameter uncertainty, 30 s): ``nominal`` (no
  obstacle), ``obstacle-side`` (one obstacle, r = 0.5 m, on follower 0's slot track at
  psi_d = +pi/4, met at 15-22 s) and ``obstacle-behind`` (the same on follower 2's slot,
  psi_d = 0, straight behind its leader). ``obstacles.lateral_offset`` moves the obstacle
  from on the slot (0) outboard; ``chain-N`` is a chain of N followers (tree depth N).
- **Axes**: one knob at a time around the default (controller fields of
  :class:`~baselines.ppc.PPCConfig` or dotted scenario fields).
- **Maps**: pairs of knobs that interact, as 2-D grids.
- **Candidates** and **region**: candidate default tunings, each run on every cell of a
  fixed region of geometry and rates; the tuning holding objectives (1)-(3) on the most
  region cells is the recommendation (:func:`training.studies.sensitivity.rank_tunings`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from formation_env.config import EnvConfig, to_dict
from formation_env.presets import chain, get_preset
from training.studies.sensitivity_run import Cell

OBSTACLE_SCENE = {"obstacles.encounter_time": [15.0, 22.0], "obstacles.lateral_offset": 0.0}
SCENES: dict[str, dict[str, Any]] = {
    "nominal": {},
    "obstacle-side": {**OBSTACLE_SCENE, "obstacles.on_paths": [0]},
    "obstacle-behind": {**OBSTACLE_SCENE, "obstacles.on_paths": [2]},
}
"""Scene name -> dotted overrides of the ``default`` preset."""


def scene_config(scene: str, overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """The scenario of ``scene`` (a name of :data:`SCENES` or ``chain-N``) with dotted
    ``overrides``; a ``sim.controller_dt`` that 50 ms is no multiple of gets the smallest
    env step >= 50 ms that is a multiple of it (with the zero action the env step does not
    enter the closed loop)."""
    base = get_preset("default")
    changes: dict[str, Any] = {}
    if scene.startswith("chain-"):
        changes["formation"] = to_dict(chain(int(scene.split("-", 1)[1])))
    elif scene in SCENES:
        changes.update(SCENES[scene])
    else:
        raise ValueError(f"scene must be one of {tuple(SCENES)} or chain-N; got {scene!r}")
    changes.update(dict(overrides or {}))
    dt = changes.get("sim.controller_dt")
    if dt is not None and "sim.env_dt" not in changes:
        changes["sim.env_dt"] = round(dt * math.ceil(0.05 / dt - 1e-9), 9)
    return base.replace(**changes)


@dataclass(frozen=True)
class Axis:
    """One knob: ``key`` a PPCConfig field (``kind="controller"``) or a dotted scenario
    field (``kind="scenario"``; ``"depth"`` sweeps ``chain-N`` scenes), its default, the
    values swept and the scenes each value is run on."""

    name: str
    key: str
    kind: str
    default: Any
    values: tuple[Any, ...]
    scenes: tuple[str, ...] = ("nominal",)
    unit: str = ""


TUNING_SCENES = ("nominal", "obstacle-side", "obstacle-behind")
AXES: tuple[Axis, ...] = (
    Axis(
        "gamma1",
        "bearing_filter_time",
        "controller",
        1.0,
        (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 4.0),
        TUNING_SCENES,
        "s",
    ),
    Axis(
        "bearing rate",
        "bearing_rate",
        "controller",
        0.3,
        (0.1, 0.2, 0.3, 0.5, 0.75, 1.0),
        TUNING_SCENES,
        "1/s",
    ),
    Axis(
        "bearing end", "bearing_end", "controller", 0.1, (0.05, 0.1, 0.2, 0.3), TUNING_SCENES, "rad"
    ),
    Axis(
        "distance rate",
        "distance_rate",
        "controller",
        0.5,
        (0.25, 0.5, 1.0, 2.0),
        TUNING_SCENES,
        "1/s",
    ),
    Axis(
        "distance end", "distance_end", "controller", 0.1, (0.05, 0.1, 0.2, 0.3), TUNING_SCENES, "m"
    ),
    Axis(
        "controller period",
        "sim.controller_dt",
        "scenario",
        0.01,
        (0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.04, 0.05),
        ("nominal", "obstacle-behind"),
        "s",
    ),
    Axis(
        "obstacle offset, psi_d = +pi/4 slot",
        "obstacles.lateral_offset",
        "scenario",
        0.0,
        (0.0, 0.25, 0.5, 0.75, 1.0, 1.5),
        ("obstacle-side",),
        "m",
    ),
    Axis(
        "obstacle offset, psi_d = 0 slot",
        "obstacles.lateral_offset",
        "scenario",
        0.0,
        (0.0, 0.25, 0.5, 0.75, 1.0, 1.5),
        ("obstacle-behind",),
        "m",
    ),
    Axis(
        "initial distance offset",
        "initial.distance_offset",
        "scenario",
        0.5,
        (0.0, 0.25, 0.5, 0.75, 1.0),
        ("nominal",),
        "m",
    ),
    Axis(
        "initial bearing offset",
        "initial.bearing_offset",
        "scenario",
        0.3,
        (0.0, 0.15, 0.3, 0.6, 0.9),
        ("nominal",),
        "rad",
    ),
    Axis(
        "initial heading offset",
        "initial.heading_offset",
        "scenario",
        0.3,
        (0.0, 0.3, 0.6, 1.0),
        ("nominal",),
        "rad",
    ),
    Axis("tree depth", "depth", "depth", 2, tuple(range(1, 9)), ("chain",), ""),
)


@dataclass(frozen=True)
class Map:
    """A 2-D grid of two axes (``x`` columns, ``y`` rows) on one scene."""

    name: str
    x: Axis
    y: Axis
    scene: str


def _axis(name: str) -> Axis:
    return next(a for a in AXES if a.name == name)


MAPS: tuple[Map, ...] = (
    Map("bearing funnel, no obstacle", _axis("bearing end"), _axis("bearing rate"), "nominal"),
    Map(
        "bearing funnel, obstacle on the psi_d = 0 slot",
        _axis("bearing end"),
        _axis("bearing rate"),
        "obstacle-behind",
    ),
    Map(
        "gamma1 x obstacle offset, psi_d = 0 slot",
        _axis("obstacle offset, psi_d = 0 slot"),
        _axis("gamma1"),
        "obstacle-behind",
    ),
    Map(
        "gamma1 x obstacle offset, psi_d = +pi/4 slot",
        _axis("obstacle offset, psi_d = +pi/4 slot"),
        _axis("gamma1"),
        "obstacle-side",
    ),
    Map(
        "controller period x bearing rate",
        replace(_axis("controller period"), values=(0.01, 0.02, 0.03, 0.04, 0.05)),
        replace(_axis("bearing rate"), values=(0.1, 0.2, 0.3, 0.5, 1.0)),
        "nominal",
    ),
    Map(
        "distance funnel rate x initial distance offset",
        _axis("initial distance offset"),
        _axis("distance rate"),
        "nominal",
    ),
)


@dataclass(frozen=True)
class Candidate:
    """A candidate default tuning: a registered controller and PPCConfig overrides."""

    name: str
    controller: str = "ppc"
    overrides: Mapping[str, Any] = field(default_factory=dict)


CANDIDATES: tuple[Candidate, ...] = (
    Candidate("default"),
    Candidate("gamma1 2 s", overrides={"bearing_filter_time": 2.0}),
    Candidate("ppc-tuned (bearing rate 0.15)", "ppc-tuned"),
    Candidate("bearing rate 0.2", overrides={"bearing_rate": 0.2}),
    Candidate("bearing rate 0.5, end 0.05", overrides={"bearing_rate": 0.5, "bearing_end": 0.05}),
    Candidate("bearing end 0.2", overrides={"bearing_end": 0.2}),
    Candidate("ppc-smooth-start", "ppc-smooth-start"),
    Candidate("ppc-smooth-start, bearing rate 0.2", "ppc-smooth-start", {"bearing_rate": 0.2}),
    Candidate("ppc-deep", "ppc-deep"),
)
"""Tunings ranked on the region; the first is today's default."""

REGION: tuple[tuple[str, dict[str, Any]], ...] = (
    *(("obstacle-side", {"obstacles.lateral_offset": v}) for v in (0.0, 0.5, 1.0, 1.5)),
    *(("obstacle-behind", {"obstacles.lateral_offset": v}) for v in (0.0, 0.5, 1.0, 1.5)),
    *(("nominal", {"sim.controller_dt": v}) for v in (0.005, 0.01, 0.02, 0.025, 0.03)),
    *(
        (
            "nominal",
            {
                "initial.distance_offset": 0.5 * s,
                "initial.bearing_offset": 0.3 * s,
                "initial.heading_offset": 0.3 * s,
            },
        )
        for s in (0.0, 1.0, 1.5, 2.0)
    ),
    *((f"chain-{n}", {}) for n in (2, 3, 4, 5, 6)),
)
"""The region a tuning is judged on: (scene, dotted overrides) cells of geometry, rates,
initial offsets (scaled together: 0, 1, 1.5, 2 x the default 0.5 m, 0.3 rad, 0.3 rad) and
tree depth."""

SMOOTH_START_5S = Candidate(
    "ppc-smooth-start, 5 s blend", "ppc-smooth-start", {"start_blend_time": 5.0}
)
DEPTH_CONTROLLERS: tuple[Candidate, ...] = (
    Candidate("ppc"),
    Candidate("ppc-smooth-start", "ppc-smooth-start"),
    SMOOTH_START_5S,
    Candidate(
        "ppc-smooth-start, +1 s per level", "ppc-smooth-start", {"start_blend_per_level": 1.0}
    ),
    Candidate("depth relax 2 only", overrides={"depth_relax": 2.0}),
    Candidate("ppc-deep", "ppc-deep"),
)
"""The PPC, its parts and ``ppc-deep`` (= the smooth start + 1 s per level + depth relax 2);
the first and the last also run the longer chains."""
DEPTH_RELAX_VALUES = (0.0, 0.5, 1.0, 2.0, 4.0)
"""``depth_relax`` values of ``ppc-deep`` swept over the chains (0: its smooth start
alone)."""
TRANSIENT_CONTROLLERS: tuple[Candidate, ...] = (
    Candidate("ppc"),
    Candidate("centred normalisation only", overrides={"distance_normalisation": "centred"}),
    Candidate("start blend 3 s only", overrides={"start_blend_time": 3.0}),
    Candidate("ppc-smooth-start", "ppc-smooth-start"),
    SMOOTH_START_5S,
)
"""The PPC, the two parts of the remedy alone, the remedy, and the remedy with a longer
blend; the first one is the reference of the event check."""
TRANSIENT_CHECK: tuple[Candidate, ...] = (
    Candidate("ppc"),
    Candidate("ppc-smooth-start", "ppc-smooth-start"),
    SMOOTH_START_5S,
)
TRANSIENT_PERIODS = (0.01, 0.02, 0.025)
TRANSIENT_CHECK_PRESETS = (
    "obstacles",
    "faults-heavy",
    "obstacle-behind",
    "obstacle-inboard",
    "formation-switch",
)
"""Presets on which the remedy is checked against the PPC (same seeds): events it removes
or introduces."""


def axis_cell(
    axis: Axis,
    value: Any,
    scene: str,
    controller: str = "ppc",
    overrides: Mapping[str, Any] | None = None,
) -> Cell:
    """The cell of ``axis`` at ``value`` on ``scene`` (``chain`` -> ``chain-<value>``)."""
    ctrl = dict(overrides or {})
    scen: dict[str, Any] = {}
    if axis.kind == "controller":
        ctrl[axis.key] = value
    elif axis.kind == "scenario":
        scen[axis.key] = value
    elif axis.kind == "depth":
        scene = f"chain-{value}"
    else:
        raise ValueError(f"axis kind must be controller, scenario or depth; got {axis.kind!r}")
    return Cell(scene_config(scene, scen), controller, ctrl, {"scene": scene, axis.name: value})


def map_cell(m: Map, x: Any, y: Any) -> Cell:
    """The cell of map ``m`` at column value ``x`` and row value ``y``."""
    ctrl: dict[str, Any] = {}
    scen: dict[str, Any] = {}
    for axis, value in ((m.x, x), (m.y, y)):
        (ctrl if axis.kind == "controller" else scen)[axis.key] = value
    return Cell(
        scene_config(m.scene, scen), "ppc", ctrl, {"scene": m.scene, m.x.name: x, m.y.name: y}
    )


def region_cells(
    candidate: Candidate, region: Sequence[tuple[str, dict[str, Any]]] = REGION
) -> list[Cell]:
    """The candidate's cells over the region."""
    return [
        Cell(
            scene_config(scene, ov),
            candidate.controller,
            dict(candidate.overrides),
            {"scene": scene, **ov},
        )
        for scene, ov in region
    ]


def region_label(scene: str, overrides: Mapping[str, Any]) -> str:
    """Short name of a region cell, e.g. ``obstacle-behind, offset 0.5 m``."""
    if scene.startswith("chain-"):
        return f"chain of {scene.split('-', 1)[1]}"
    if "obstacles.lateral_offset" in overrides:
        return f"{scene}, offset {overrides['obstacles.lateral_offset']:g} m"
    if "sim.controller_dt" in overrides:
        return f"controller {1000 * overrides['sim.controller_dt']:g} ms"
    if "initial.distance_offset" in overrides:
        return f"initial offsets x {overrides['initial.distance_offset'] / 0.5:g}"
    return scene


__all__ = [
    "AXES",
    "Axis",
    "CANDIDATES",
    "Candidate",
    "DEPTH_CONTROLLERS",
    "MAPS",
    "Map",
    "REGION",
    "SCENES",
    "TRANSIENT_CONTROLLERS",
    "axis_cell",
    "map_cell",
    "region_cells",
    "region_label",
    "scene_config",
]
