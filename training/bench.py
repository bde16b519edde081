"""``formation bench [--quick] [--json FILE] [--doc FILE]``: the performance benchmarks.

Every number is measured in the same run on the same machine, so compare ratios within
one run (the absolute rates move with machine load; the load average is recorded).
Sections (``--only`` picks some; each is a module of ``training.benchmarks``):

``compile``   cold start of the numba kernels up to a first PPC env step (empty cache, in a
              subprocess) and warm load.
``single``    one PettingZoo env, default scenario, PPC inner loop (controller=None when
              ``baselines`` is not importable, and the report says so): simulated seconds
              per wall second and env steps/s.
``batched``   the batched core: robot-sub-steps/s (physics + controller) against batch size
              and followers (3, 16), the compiled and the numpy path, the physics alone,
              beside a bare numpy RK4 kernel of the same 5-state model.
``profile``   where the time of FormationSim.step goes: each compiled piece (sensing,
              PPC, physics, observation) timed alone per env step, beside the whole step
              tick by tick and fused; batch 1, the PPO default (64 x 3) and a large batch.
``scaling``   cost per robot-sub-step against followers (3 .. 64) and obstacles (0 .. 64).
``float32``   the bare kernel in float32 against float64: speed and trajectory error.
``sb3``       the SB3 vec env (steps/s) and the share of PPO training wall time in the env.
``memory``    peak RSS over a long batched run (10^6 env steps; 10^5 with --quick), in a
              subprocess so earlier sections do not count.
``render``, ``figures``, ``reset``, ``vmas``: rgb_array frames/s, the demo's figures and
              GIF, resets per preset, and formation_env beside VMAS (only with the
              optional vmas extra); each also runs alone
              (``python -m training.benchmarks.render_bench`` ...).

``--doc docs/performance.md`` rewrites the block between ``<!-- bench:begin -->`` and
``<!-- bench:end -->`` with the tables of this run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from training.benchmarks.common import load_average, log, machine_info
from training.benchmarks.report import (
    STANDALONE,
    render_markdown,
    section_module,
    summarise,
    write_doc,
)
from training.jsonio import dump_json

SECTIONS = ("compile", "single", "batched", "profile", "scaling", "float32", "sb3", "vmas",
            "memory", "render", "figures", "reset")
"""The sections in the order they run."""


def run_section(name: str, quick: bool) -> dict[str, Any]:
    """The results of one section (a standalone one's say ``available``)."""
    res = section_module(name).run(quick)
    return {"available": True, **res} if name in STANDALONE else res


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="shorter runs (about 3 minutes)")
    p.add_argument("--json", metavar="FILE", help="write all results as JSON")
    p.add_argument("--doc", metavar="FILE", help="rewrite the results block of this markdown file")
    p.add_argument("--only", metavar="SECTIONS",
                   help=f"comma-separated subset of {','.join(SECTIONS)}")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    sections = SECTIONS if args.only is None else tuple(s.strip() for s in args.only.split(","))
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown or not sections:
        from training.errors import report

        return report("formation bench", f"--only: unknown section(s) {unknown}; choose "
                                         f"from {','.join(SECTIONS)} (comma-separated)")
    argv_list = sys.argv[1:] if argv is None else list(argv)
    results: dict[str, Any] = {
        "command": "formation bench " + " ".join(argv_list),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "quick": bool(args.quick),
        "machine": machine_info(),
    }
    log(f"machine: {json.dumps(results['machine'])}")
    from formation_env.warmup import warm_up

    warm_up()
    for name in sections:
        log(f"== {name}")
        t0 = time.perf_counter()
        results[name] = run_section(name, bool(args.quick))
        results[name]["section_wall_s"] = time.perf_counter() - t0
        results[name]["load_average_end"] = load_average()
    results["load_average_end"] = load_average()
    results["summary"] = summarise(results)
    results.update({k: v for k, v in results["summary"].items() if k != "targets"})
    text = render_markdown(results)
    print(text)
    if args.json:
        dump_json(results, args.json, default=float)
        log(f"wrote {args.json}")
    if args.doc:
        write_doc(Path(args.doc), text)
        log(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
