"""Time to write the figures and the GIF of ``formation demo`` (``training.figures``).

    formation bench --only figures      (in the report of a run)
    python -m training.benchmarks.figures_bench [--quick] [--json FILE]
    python benchmarks/figures_bench.py [--quick] [--json FILE]      (from a source tree)

Not part of the test run. Records episode 0 of the demo's run (the PPC on the default
scenario, seed 0, 30 s), then writes every figure (``write_figures``: trajectories,
errors, torques, estimates, the GIF) into a temporary folder, each timed alone (wall and
CPU time of this process), best of a few repeats; the first repeat includes importing
matplotlib's modules and fonts, as in a demo. CPU time is the steadier number on a shared
machine (wall time also counts waiting for a core).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from training.benchmarks.common import script_main

TARGET_S = 2.0


def demo_record() -> dict[str, Any]:
    from training.evaluate import evaluate

    return evaluate("ppc", "default", episodes=1, seed=0, record=True)["record"]


def run(quick: bool = False) -> dict[str, Any]:
    from training import figures

    rec = demo_record()
    steps: list[tuple[str, Callable[..., Any]]] = [
        ("trajectories", figures.plot_trajectories), ("errors", figures.plot_errors),
        ("torques", figures.plot_torques), ("estimates", figures.plot_estimates),
        ("animation", figures.animate)]
    wall: dict[str, list[float]] = {name: [] for name, _ in steps}
    cpu: dict[str, list[float]] = {name: [] for name, _ in steps}
    first_total = None
    with tempfile.TemporaryDirectory() as out:
        for rep in range(2 if quick else 4):
            for name, fn in steps:
                w0, c0 = time.perf_counter(), time.process_time()
                fn(rec, Path(out) / name)
                wall[name].append(time.perf_counter() - w0)
                cpu[name].append(time.process_time() - c0)
            if rep == 0:
                first_total = sum(v[0] for v in wall.values())
    rows = [{"figure": name, "wall_s": min(wall[name]), "cpu_s": min(cpu[name])}
            for name, _ in steps]
    return {"scenario": "default", "steps": int(len(rec["time"])), "rows": rows,
            "total_wall_s": sum(r["wall_s"] for r in rows),
            "total_cpu_s": sum(r["cpu_s"] for r in rows), "first_total_wall_s": first_total}


def target_rows(res: dict[str, Any]) -> list[list[Any]]:
    return [["demo figures + GIF, wall [s] (best repeat)", res["total_wall_s"], "<= 2",
             res["total_wall_s"] <= TARGET_S]]


def markdown(res: dict[str, Any]) -> str:
    lines = [f"### Demo figures and GIF ({res['scenario']}, {res['steps']} env steps recorded; "
             "best of the repeats)", "", "| figure | wall [s] | CPU [s] |", "|---|---|---|"]
    lines += [f"| {r['figure']} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} |" for r in res["rows"]]
    lines += [f"| all | {res['total_wall_s']:.2f} | {res['total_cpu_s']:.2f} |", "",
              f"First repeat (cold imports and fonts): {res['first_total_wall_s']:.2f} s wall.",
              ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return script_main(__doc__, run, markdown, argv)


if __name__ == "__main__":
    sys.exit(main())
