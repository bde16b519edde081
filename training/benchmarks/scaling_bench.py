"""``scaling``: cost per robot-sub-step against followers (3 .. 64, wedge formation) and
obstacles (0 .. 64, placed far away, so every check runs but nothing ends the episode)."""

from __future__ import annotations

from typing import Any

from training.benchmarks.common import log, measure_new, paths, ppc_or_none, table
from training.benchmarks.repeats import cell


def _far_obstacles(count: int) -> Any:
    from formation_env.config import Obstacle, ObstacleConfig

    return ObstacleConfig(fixed=tuple(Obstacle(-200.0 - 3.0 * i, 200.0, 0.5) for i in range(count)))


def run(quick: bool = False) -> dict[str, Any]:
    """ns per robot-sub-step against followers (wedge formation) and obstacles (placed
    far away, so every check runs but nothing ends the episode)."""
    from formation_env.presets import get_preset, wedge

    controller = ppc_or_none()
    robots_target = 1024 if quick else 4096
    min_time = 0.3 if quick else 1.0
    base = get_preset("default")
    cases: list[tuple[str, int, int]] = [("followers", f, 0) for f in (3, 8, 16, 32, 64)]
    cases += [("obstacles", 16, k) for k in (0, 4, 16, 64)]
    rows = []
    for axis, f, k in cases:
        cfg = base.replace(
            formation=wedge(f), obstacles=_far_obstacles(k), **{"faults.kind": "none"}
        )
        b = max(1, robots_target // f)
        row: dict[str, Any] = {"axis": axis, "followers": f, "obstacles": k, "batch": b}
        for label, fast in paths():
            for kind, c, ctrl in (
                ("physics", cfg.replace(**{"action.mode": "torque"}), None),
                ("ppc", cfg, controller),
            ):
                steps, wall = measure_new(c, b, ctrl, fast, min_time)
                row[f"{label}_{kind}_ns"] = 1e9 * wall / (b * f * c.sim.substeps * steps)
        rows.append(row)
        log(
            f"  scaling {axis} F={f} K={k} B={b}: "
            + ", ".join(f"{key}={v:.0f}" for key, v in row.items() if key.endswith("_ns"))
        )
    return {"robots_per_batch": robots_target, "controller": controller, "rows": rows}


def markdown(res: dict[str, Any]) -> str:
    cols = [
        c
        for c in ("fast_physics_ns", "numpy_physics_ns", "fast_ppc_ns", "numpy_ppc_ns")
        if any(c in r for r in res["rows"])
    ]
    return "\n".join(
        [
            f"### Scaling: ns per robot-sub-step (about {res['robots_per_batch']} "
            "robots per batch; wedge formation; obstacles far away, no faults)",
            "",
            table(
                ["followers", "obstacles", "B", *cols],
                [
                    [r["followers"], r["obstacles"], r["batch"], *[cell(r, c) for c in cols]]
                    for r in res["rows"]
                ],
            ),
        ]
    )
