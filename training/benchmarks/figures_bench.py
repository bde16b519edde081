"""Time to write the figures and the GIF of ``formation demo`` (``training.evaluation.figures``).

    formation bench --only figures      (in the report of a run)
    python -m training.benchmarks.figures_bench [--quick] [--json FILE]

Not part of the test run. Records episode 0 of the demo's run (the PPC on the default
scenario, seed 0, 30 s), then writes every figure (``write_figures``: trajectories,
errors, torques, estimates, the GIF) into a temporary folder, each timed alone (wall and
CPU time of this process), best of a few repeats; the first repeat includes importing
matplotlib's modules and fonts, as in a demo. CPU time is the steadier number on a shared
machine (wall time also counts waiting for a core). The target is judged on the figures
step as ``formation demo`` runs it (:func:`demo_figures_wall`: a fresh interpreter, a
worker process drawing some figures meanwhile).
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from training.benchmarks.common import script_main
from training.benchmarks.repeats import spread
from training.evaluation.figures import WORKER_FIGURES

TARGET_S = 2.0


def demo_record() -> dict[str, Any]:
    from training.evaluation.evaluate import evaluate

    return evaluate("ppc", "default", episodes=1, seed=0, record=True)["record"]


def run(quick: bool = False) -> dict[str, Any]:
    from training.evaluation import figures

    rec = demo_record()
    steps: list[tuple[str, Callable[..., Any]]] = [
        ("trajectories", figures.plot_trajectories),
        ("errors", figures.plot_errors),
        ("torques", figures.plot_torques),
        ("estimates", figures.plot_estimates),
        ("animation", figures.animate),
    ]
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
    rows = [
        {"figure": name, "wall_s": min(wall[name]), "cpu_s": min(cpu[name])} for name, _ in steps
    ]
    demo = [demo_figures_wall() for _ in range(2 if quick else 3)]
    return {
        "scenario": "default",
        "steps": int(len(rec["time"])),
        "rows": rows,
        "total_wall_s": sum(r["wall_s"] for r in rows),
        "total_cpu_s": sum(r["cpu_s"] for r in rows),
        "first_total_wall_s": first_total,
        "demo_wall_s": min(demo),
        "demo_walls_s": demo,
    }


_DEMO_CHILD = """
import json, sys, tempfile, time
from training.evaluation import figures
from training.benchmarks.figures_bench import demo_record
if __name__ == "__main__":
    worker = figures.start_worker()
    rec = demo_record()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        figures.write_figures(rec, out, worker=worker)
        wall = time.perf_counter() - t0
    if worker is not None:
        worker.shutdown()
    print(json.dumps({"wall_s": wall, "worker": worker is not None}))
"""


def demo_figures_wall() -> float:
    """The figures step of ``formation demo`` as it runs there: a fresh interpreter (its
    first matplotlib import and fonts included), the worker process started before the
    simulation, wall time of ``write_figures``."""
    import json
    import subprocess

    res = subprocess.run(
        [sys.executable, "-c", _DEMO_CHILD], capture_output=True, text=True, timeout=600, check=True
    )
    return float(json.loads(res.stdout.strip().splitlines()[-1])["wall_s"])


def target_rows(res: dict[str, Any]) -> list[list[Any]]:
    value = res.get("demo_wall_s", res["total_wall_s"])
    return [
        [
            "demo figures + GIF, wall [s] (as in formation demo, best run)",
            value,
            "<= 2",
            value <= TARGET_S,
        ]
    ]


def markdown(res: dict[str, Any]) -> str:
    lines = [
        f"### Demo figures and GIF ({res['scenario']}, {res['steps']} env steps recorded; "
        "best of the repeats)",
        "",
        "| figure | wall [s] | CPU [s] |",
        "|---|---|---|",
    ]
    lines += [
        f"| {r['figure']} | {spread(r, 'wall_s', '.2f')} | {spread(r, 'cpu_s', '.2f')} |"
        for r in res["rows"]
    ]
    lines += [
        f"| all | {spread(res, 'total_wall_s', '.2f')} | {spread(res, 'total_cpu_s', '.2f')} |",
        "",
        f"First repeat (cold imports and fonts): "
        f"{spread(res, 'first_total_wall_s', '.2f')} s wall. "
        f"As `formation demo` writes them (a fresh process, a worker process drawing "
        f"{' and '.join(WORKER_FIGURES)} meanwhile): "
        f"{spread(res, 'demo_wall_s', '.2f')} s wall (best run).",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return script_main(__doc__, run, markdown, argv)


if __name__ == "__main__":
    sys.exit(main())
