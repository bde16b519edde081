"""The sensitivity map of the PPC over tuning and geometry (docs/sensitivity.md).

Command (one command regenerates every table and figure of docs/sensitivity.md)::

    formation sensitivity --out docs/results_data/sensitivity --figures docs/figures
    formation sensitivity --quick --out /tmp/sens      # a smoke run (numbers are no evidence)

Every cell is ONE :class:`~formation_env.core.FormationSim` batch of all its episodes
(:func:`training.studies.sensitivity_run.run_cell`); episode k of every cell uses seed
``--seed + k`` (default 1000 on: the held-out seeds of docs/results.md, away from the
tuning seeds 0-15 and from training seeds >= 1,000,000), so every cell meets the same
initial offsets, parameter draws, disturbances and faults. Termination on collision is
off, so every event is counted over the whole episode. Sections (``--sections``):

1. ``axes``: one knob at a time around the default (:data:`training.studies.sensitivity_grid.AXES`).
2. ``maps``: 2-D grids of the pairs that interact (:data:`~training.studies.sensitivity_grid.MAPS`),
   ``--map-episodes`` episodes per cell.
3. ``tuning``: every candidate tuning (:data:`~training.studies.sensitivity_grid.CANDIDATES`) on
   every cell of the region (:data:`~training.studies.sensitivity_grid.REGION`); the candidate
   holding objectives (1)-(3) in all episodes of the most region cells is recommended
   (ties: more episodes that hold, then the smaller largest |z|).
4. ``transient``: the start transient of the PPC and of the remedy (``ppc-smooth-start``)
   at 10, 20, 25 ms controller periods, with the torque at every controller tick, and the
   remedy against the PPC on further presets (events introduced or removed).
5. ``depth``: chains of 1-8 followers for the PPC and the deep-tree variants, the
   variant's depth relaxation swept, chains of 10, 12 and 16 for the PPC and
   ``ppc-deep``, and the ``large`` preset.

Outputs: ``--out``/sensitivity.json (every cell's numbers, settings, commit, version),
``--out``/tables.md (the markdown tables of docs/sensitivity.md), figures in ``--figures``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from training.evaluation.evaluate import git_commit, jsonable, write_json
from training.studies import sensitivity_grid as grid
from training.studies.sensitivity_run import Cell, run_cell

SECTIONS = ("axes", "maps", "tuning", "transient", "depth")


@dataclass(frozen=True)
class Plan:
    """What a run covers (the full grids, or the reduced ones of ``--quick``)."""

    axes: tuple[grid.Axis, ...]
    maps: tuple[grid.Map, ...]
    candidates: tuple[grid.Candidate, ...]
    region: tuple[tuple[str, dict[str, Any]], ...]
    depths: tuple[int, ...]
    depth_controllers: tuple[grid.Candidate, ...]
    relax_values: tuple[float, ...]
    transient_controllers: tuple[grid.Candidate, ...]
    check_controllers: tuple[grid.Candidate, ...]
    transient_periods: tuple[float, ...]
    check_presets: tuple[str, ...]
    large: bool
    overrides: Mapping[str, Any]
    beyond: tuple[int, ...] = ()


def plan(quick: bool) -> Plan:
    """The full grids, or with ``quick`` one value per axis on one scene, one 2 x 2 map, two
    candidates on two region cells, short episodes (6 s): a smoke test of every section."""
    if not quick:
        return Plan(
            grid.AXES,
            grid.MAPS,
            grid.CANDIDATES,
            grid.REGION,
            tuple(range(1, 9)),
            grid.DEPTH_CONTROLLERS,
            grid.DEPTH_RELAX_VALUES,
            grid.TRANSIENT_CONTROLLERS,
            grid.TRANSIENT_CHECK,
            grid.TRANSIENT_PERIODS,
            grid.TRANSIENT_CHECK_PRESETS,
            True,
            {},
            (10, 12, 16),
        )
    from dataclasses import replace

    axes = tuple(replace(a, values=a.values[:1], scenes=a.scenes[:1]) for a in grid.AXES)
    maps = tuple(
        replace(m, x=replace(m.x, values=m.x.values[:2]), y=replace(m.y, values=m.y.values[:2]))
        for m in grid.MAPS[:1]
    )
    return Plan(
        axes,
        maps,
        grid.CANDIDATES[:2],
        grid.REGION[:1] + grid.REGION[-1:],
        (1, 2),
        grid.DEPTH_CONTROLLERS[::5],
        grid.DEPTH_RELAX_VALUES[:2],
        grid.TRANSIENT_CONTROLLERS[::3],
        grid.TRANSIENT_CHECK[:2],
        grid.TRANSIENT_PERIODS[:1],
        grid.TRANSIENT_CHECK_PRESETS[:1],
        False,
        {"sim.duration": 6.0},
    )


class Runner:
    """Runs cells with the run's episodes, seed and global overrides; logs progress."""

    def __init__(
        self, episodes: int, seed: int, overrides: Mapping[str, Any], log: Callable[[str], None]
    ) -> None:
        self.episodes, self.seed, self.overrides, self.log = episodes, seed, overrides, log
        self.cells = 0
        self.t0 = time.perf_counter()

    def __call__(
        self,
        cell: Cell,
        episodes: int | None = None,
        per_tick: bool = False,
        per_episode: bool = False,
    ) -> dict[str, Any]:
        if self.overrides:
            cell = Cell(
                cell.config.replace(**dict(self.overrides)),
                cell.controller,
                cell.controller_overrides,
                cell.label,
            )
        res = run_cell(
            cell, episodes or self.episodes, self.seed, per_tick=per_tick, per_episode=per_episode
        )
        self.cells += 1
        what = ", ".join(f"{k}={v}" for k, v in cell.label.items())
        self.log(
            f"[{time.perf_counter() - self.t0:7.1f} s] cell {self.cells}: "
            f"{cell.controller} {dict(cell.controller_overrides) or ''} {what}: "
            f"{res['episodes_ok']}/{res['episodes']} ok ({res['wall_s']:.1f} s)"
        )
        return res


def _public(res: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in res.items() if k != "ticks"}


# --------------------------------------------------------------------------- sections
def run_axes(p: Plan, run: Runner) -> list[dict[str, Any]]:
    """One row per axis, scene and value."""
    rows = []
    for axis in p.axes:
        for scene in axis.scenes:
            for value in axis.values:
                res = run(grid.axis_cell(axis, value, scene))
                rows.append(
                    {
                        "axis": axis.name,
                        "key": axis.key,
                        "unit": axis.unit,
                        "default": axis.default,
                        "scene": scene if axis.kind != "depth" else f"chain-{value}",
                        "value": value,
                        "result": _public(res),
                    }
                )
    return rows


def run_maps(p: Plan, run: Runner, episodes: int) -> list[dict[str, Any]]:
    """Every map as rows (y values) x columns (x values) of results."""
    out = []
    for m in p.maps:
        cells = [
            [_public(run(grid.map_cell(m, x, y), episodes)) for x in m.x.values] for y in m.y.values
        ]
        out.append(
            {
                "map": m.name,
                "scene": m.scene,
                "x": m.x.name,
                "y": m.y.name,
                "x_key": m.x.key,
                "y_key": m.y.key,
                "x_unit": m.x.unit,
                "y_unit": m.y.unit,
                "x_values": list(m.x.values),
                "y_values": list(m.y.values),
                "x_default": m.x.default,
                "y_default": m.y.default,
                "cells": cells,
            }
        )
    return out


def rank_tunings(candidates: Sequence[Mapping[str, Any]]) -> list[str]:
    """Candidate names, best first: more region cells where objectives (1)-(3) hold in
    every episode, then more episodes that hold, then the smaller largest |z|."""

    def key(c: Mapping[str, Any]) -> tuple[float, float, float]:
        zs = [
            max(r["result"]["max_abs_z"].values()) for r in c["cells"] if r["result"]["max_abs_z"]
        ]
        return (-c["cells_held"], -c["episodes_ok"], float(np.median(zs)) if zs else 0.0)

    return [c["name"] for c in sorted(candidates, key=key)]


def run_tuning(p: Plan, run: Runner, episodes: int) -> dict[str, Any]:
    """Every candidate on every region cell, the ranking and the recommendation."""
    cands = []
    for cand in p.candidates:
        cells: list[dict[str, Any]] = []
        for cell, (scene, ov) in zip(grid.region_cells(cand, p.region), p.region, strict=True):
            res = _public(run(cell, episodes))
            cells.append(
                {
                    "label": grid.region_label(scene, ov),
                    "scene": scene,
                    "overrides": ov,
                    "result": res,
                }
            )
        cands.append(
            {
                "name": cand.name,
                "controller": cand.controller,
                "overrides": dict(cand.overrides),
                "cells": cells,
                "cells_held": int(sum(c["result"]["holds"] for c in cells)),
                "episodes_ok": int(sum(c["result"]["episodes_ok"] for c in cells)),
            }
        )
    ranking = rank_tunings(cands)
    default = cands[0]
    best = next(c for c in cands if c["name"] == ranking[0])
    return {
        "candidates": cands,
        "ranking": ranking,
        "recommended": ranking[0],
        "region": [grid.region_label(s, ov) for s, ov in p.region],
        "default_cells_held": default["cells_held"],
        "recommended_cells_held": best["cells_held"],
        "default_is_widest": default["cells_held"] == best["cells_held"],
    }


def run_transient(p: Plan, run: Runner) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Transient cells (per-tick torques) and the remedy's event check on other presets;
    also the torque traces of the first episode for the figure."""
    cells, traces = [], {}
    for period in p.transient_periods:
        for cand in p.transient_controllers:
            cfg = grid.scene_config("nominal", {"sim.controller_dt": period})
            res = run(
                Cell(
                    cfg,
                    cand.controller,
                    dict(cand.overrides),
                    {"transient": cand.name, "period": period},
                ),
                per_tick=True,
            )
            if period == p.transient_periods[0]:
                traces[cand.name] = res["ticks"][:, 0]  # (T, F, 2) first episode
            cells.append(
                {
                    "name": cand.name,
                    "controller": cand.controller,
                    "overrides": dict(cand.overrides),
                    "period": period,
                    "result": _public(res),
                }
            )
    checks = []
    from formation_env.presets import get_preset

    for preset in p.check_presets:
        results = {}
        for cand in p.check_controllers:
            results[cand.name] = _public(
                run(
                    Cell(
                        get_preset(preset),
                        cand.controller,
                        dict(cand.overrides),
                        {"preset": preset},
                    ),
                    per_episode=True,
                )
            )
        checks.append(
            {
                "preset": preset,
                "results": results,
                "paired": {
                    name: paired(results[p.check_controllers[0].name], r)
                    for name, r in list(results.items())[1:]
                },
            }
        )
    return {
        "cells": cells,
        "checks": checks,
        "remedy": p.check_controllers[1].name,
        "period_of_trace": p.transient_periods[0],
    }, traces


EVENTS = ("robot_collision", "obstacle_collision", "disconnected", "funnel_violation")


def paired(base: Mapping[str, Any], other: Mapping[str, Any]) -> dict[str, Any]:
    """Per event, the episodes (same seeds) with it under ``base`` and ``other`` and how
    many ``other`` removed and introduced (both results run with ``per_episode``)."""
    out: dict[str, Any] = {}
    for event in EVENTS:
        a = [bool(e[event]) for e in base["per_episode"]]
        b = [bool(e[event]) for e in other["per_episode"]]
        out[event] = {
            "base": sum(a),
            "option": sum(b),
            "removed": sum(x and not y for x, y in zip(a, b, strict=True)),
            "introduced": sum(y and not x for x, y in zip(a, b, strict=True)),
        }
    return out


def depth_limit(results: Sequence[tuple[int, Mapping[str, Any]]], key: str = "connected") -> int:
    """The largest depth n such that every chain of 1..n kept ``key`` in all episodes
    (``connected``: every edge connected; ``holds``: objectives (1)-(3)); 0 if none."""
    best = 0
    for depth, res in sorted(results, key=lambda x: x[0]):
        ok = res["holds"] if key == "holds" else res["connected"] == res["episodes"]
        if not ok or depth != best + 1:
            break
        best = depth
    return best


def run_depth(p: Plan, run: Runner, episodes: int) -> dict[str, Any]:
    """Chains of 1-8 per controller; ``ppc-deep``'s relaxation swept; longer chains; large."""
    rows, limits = [], {}
    for cand in p.depth_controllers:
        got = []
        for n in p.depths:
            res = _public(
                run(
                    Cell(
                        grid.scene_config(f"chain-{n}"),
                        cand.controller,
                        dict(cand.overrides),
                        {"chain": n},
                    )
                )
            )
            got.append((n, res))
            rows.append({"name": cand.name, "depth": n, "result": res})
        limits[cand.name] = {
            "connected": depth_limit(got, "connected"),
            "holds": depth_limit(got, "holds"),
        }
    relax = [
        [
            _public(
                run(
                    Cell(
                        grid.scene_config(f"chain-{n}"),
                        "ppc-deep",
                        {"depth_relax": k},
                        {"chain": n, "depth_relax": k},
                    ),
                    episodes,
                )
            )
            for n in p.depths
        ]
        for k in p.relax_values
    ]
    beyond = [
        {
            "name": cand.name,
            "depth": n,
            "result": _public(
                run(
                    Cell(
                        grid.scene_config(f"chain-{n}"),
                        cand.controller,
                        dict(cand.overrides),
                        {"chain": n},
                    ),
                    episodes,
                )
            ),
        }
        for cand in (p.depth_controllers[0], p.depth_controllers[-1])
        for n in p.beyond
    ]
    large = []
    if p.large:
        from formation_env.presets import get_preset

        for cand in (p.depth_controllers[0], p.depth_controllers[-1]):
            large.append(
                {
                    "name": cand.name,
                    "result": _public(
                        run(
                            Cell(
                                get_preset("large"),
                                cand.controller,
                                dict(cand.overrides),
                                {"preset": "large"},
                            )
                        )
                    ),
                }
            )
    return {
        "rows": rows,
        "limits": limits,
        "depths": list(p.depths),
        "relax_values": list(p.relax_values),
        "relax": relax,
        "large": large,
        "beyond": beyond,
    }


# --------------------------------------------------------------------------- command
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="formation sensitivity",
        description="The sensitivity map of the PPC over tuning and geometry "
        "(docs/sensitivity.md).",
    )
    ap.add_argument(
        "--out",
        default="docs/results_data/sensitivity",
        help="directory for sensitivity.json and tables.md",
    )
    ap.add_argument("--figures", default="docs/figures", help="directory for the figures")
    ap.add_argument(
        "--episodes",
        type=int,
        default=100,
        help="episodes per cell of axes, transient and depth (default 100)",
    )
    ap.add_argument(
        "--map-episodes",
        type=int,
        default=50,
        help="episodes per cell of the 2-D maps, the region and the relaxation sweep (default 50)",
    )
    ap.add_argument("--seed", type=int, default=1000, help="seed of episode 0 (default 1000)")
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    ap.add_argument(
        "--quick",
        action="store_true",
        help="reduced grids, 2 episodes of 6 s: a smoke run, not evidence",
    )
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    return ap


def run(
    args: argparse.Namespace, command: str, log: Callable[[str], None] | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """All requested sections: (results document, traces for the figures)."""
    from formation_env import __version__

    p = plan(args.quick)
    episodes = 2 if args.quick else args.episodes
    map_episodes = 2 if args.quick else args.map_episodes
    runner = Runner(episodes, args.seed, p.overrides, log or (lambda s: None))
    t0 = time.perf_counter()
    doc: dict[str, Any] = {
        "command": command,
        "version": __version__,
        "git_commit": git_commit(),
        "seed": args.seed,
        "episodes": episodes,
        "map_episodes": map_episodes,
        "quick": bool(args.quick),
        "global_overrides": dict(p.overrides),
        "scenes": grid.SCENES,
    }
    traces: dict[str, Any] = {}
    sections = set(args.sections)
    if "axes" in sections:
        doc["axes"] = run_axes(p, runner)
    if "maps" in sections:
        doc["maps"] = run_maps(p, runner, map_episodes)
    if "tuning" in sections:
        doc["tuning"] = run_tuning(p, runner, map_episodes)
    if "transient" in sections:
        doc["transient"], traces = run_transient(p, runner)
    if "depth" in sections:
        doc["depth"] = run_depth(p, runner, map_episodes)
    doc["cells"] = runner.cells
    doc["wall_time_s"] = time.perf_counter() - t0
    return doc, traces


def _check_args(args: argparse.Namespace) -> None:
    from training.common import errors

    for name in ("episodes", "map_episodes"):
        if getattr(args, name) < 1:
            raise errors.UserError(
                f"--{name.replace('_', '-')} must be >= 1; got {getattr(args, name)}"
            )
    if args.seed < 0:
        raise errors.UserError(f"--seed must be >= 0; got {args.seed}")
    errors.check_output_dir(args.out, "--out")
    if not args.no_figures:
        errors.check_output_dir(args.figures, "--figures")


def main(argv: Sequence[str] | None = None) -> int:
    from training.common import errors
    from training.studies.sensitivity_figures import write_figures
    from training.studies.sensitivity_report import tables_markdown

    argv_list = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv_list)
    try:
        _check_args(args)
    except errors.UserError as exc:
        print(f"formation sensitivity: {exc}", file=sys.stderr)
        return 2
    command = shlex.join(["formation", "sensitivity", *argv_list])

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    doc, traces = run(args, command, log)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    doc["figures"] = (
        [] if args.no_figures else [str(f) for f in write_figures(doc, traces, Path(args.figures))]
    )
    write_json(doc, out / "sensitivity.json")
    (out / "tables.md").write_text(tables_markdown(jsonable(doc)))
    log(
        f"wrote {out / 'sensitivity.json'}, {out / 'tables.md'} and {len(doc['figures'])} "
        f"figures: {doc['cells']} cells in {doc['wall_time_s']:.0f} s"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
