"""``formation bench [--quick] [--repeats N] [--against REV] [--json FILE] [--doc FILE]``: the
performance benchmarks.

Every number is measured in the same run on the same machine, so compare ratios within
one run (the absolute rates move with machine load; the load average is recorded).
``--repeats N`` (default 5; 3 with ``--quick``) runs every section N times, round after
round, and reports each number as its median over the rounds with the smallest and
largest round beside it (JSON: the old key holds the median, ``<key>_repeats`` the
per-round values; the summary's ``spread`` is [min, max]); ``profile``, ``scaling``,
``float32`` and ``memory`` (:data:`MEASURED_ONCE`) run in the first round only.
``--against REV`` runs the same rounds
from a temporary ``git worktree`` of REV as well, old and new alternating, and adds the
table old / new / new-over-old of every headline median
(:mod:`training.benchmarks.against`).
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
    combine_rounds,
    render_markdown,
    section_module,
    summarise,
    write_doc,
)
from training.common.errors import UserError
from training.common.jsonio import dump_json

SECTIONS = (
    "compile",
    "single",
    "batched",
    "profile",
    "scaling",
    "float32",
    "sb3",
    "vmas",
    "memory",
    "render",
    "figures",
    "reset",
)
"""The sections in the order they run."""
MEASURED_ONCE = ("profile", "scaling", "float32", "memory")
"""Sections run in the first round only: their tables are read as ratios within one run
(profile, scaling, float32; no headline number), or they do not move with machine load
(memory: peak RSS, a 10^6-step run)."""
DEFAULT_REPEATS, QUICK_REPEATS = 5, 3
"""Rounds of a run without ``--repeats``; with ``--quick``."""


def run_section(name: str, quick: bool) -> dict[str, Any]:
    """The results of one section (a standalone one's say ``available``)."""
    res = section_module(name).run(quick)
    return {"available": True, **res} if name in STANDALONE else res


def round_sections(sections: tuple[str, ...], index: int) -> tuple[str, ...]:
    """The sections of round ``index`` (0-based): all of them first, then all but
    :data:`MEASURED_ONCE`."""
    return sections if index == 0 else tuple(s for s in sections if s not in MEASURED_ONCE)


def run_rounds(sections: tuple[str, ...], quick: bool, repeats: int) -> list[dict[str, Any]]:
    """``repeats`` rounds in this process; each: section -> result (plus its
    ``section_wall_s`` [s] and ``load_average_end``), and ``summary`` of the round."""
    rounds = []
    for r in range(repeats):
        res: dict[str, Any] = {}
        for name in round_sections(sections, r):
            log(f"== {name}" + (f" (round {r + 1}/{repeats})" if repeats > 1 else ""))
            t0 = time.perf_counter()
            res[name] = run_section(name, quick)
            res[name]["section_wall_s"] = time.perf_counter() - t0
            res[name]["load_average_end"] = load_average()
        res["summary"] = summarise(res)
        rounds.append(res)
    return rounds


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="formation bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="shorter runs (about 3 minutes a round; 3 rounds by default)",
    )
    p.add_argument(
        "--repeats",
        metavar="N",
        default=None,
        help=f"rounds of every section; each number is their median, with min "
        f"and max (default {DEFAULT_REPEATS}, {QUICK_REPEATS} with --quick; "
        f"{','.join(MEASURED_ONCE)} run in the first round only)",
    )
    p.add_argument(
        "--against",
        metavar="REV",
        default=None,
        help="also run the rounds from a temporary git worktree of REV (a commit, "
        "branch or tag), alternating with this tree, and report old, new and "
        "new/old of every headline median",
    )
    p.add_argument("--json", metavar="FILE", help="write all results as JSON")
    p.add_argument("--doc", metavar="FILE", help="rewrite the results block of this markdown file")
    p.add_argument(
        "--only", metavar="SECTIONS", help=f"comma-separated subset of {','.join(SECTIONS)}"
    )
    return p


def check_args(args: argparse.Namespace) -> tuple[tuple[str, ...], int]:
    """(the sections in run order, the rounds) of the command line, or a UserError naming
    the option; the output files are checked too. No benchmark runs here."""
    from training.common.errors import check_output_file

    chosen = None if args.only is None else [s.strip() for s in args.only.split(",")]
    unknown = [s for s in chosen if s not in SECTIONS] if chosen is not None else []
    if unknown or chosen == []:
        raise UserError(
            f"--only: unknown section(s) {unknown}; choose from "
            f"{','.join(SECTIONS)} (comma-separated)"
        )
    sections = SECTIONS if chosen is None else tuple(s for s in SECTIONS if s in chosen)
    if args.repeats is None:
        repeats = QUICK_REPEATS if args.quick else DEFAULT_REPEATS
    else:
        try:
            repeats = int(args.repeats)
        except ValueError:
            repeats = 0
        if repeats < 1 or str(repeats) != str(args.repeats).strip():
            raise UserError(f"--repeats: expected a whole number >= 1, got {args.repeats!r}")
    check_output_file(args.json, "--json")
    check_output_file(args.doc, "--doc")
    return sections, repeats


def main(argv: list[str] | None = None) -> int:
    from training.benchmarks import against
    from training.common import interrupts
    from training.common.errors import report

    args = build_parser().parse_args(argv)
    try:
        sections, repeats = check_args(args)
        plan = against.resolve(args.against) if args.against is not None else None
    except UserError as exc:
        return report("formation bench", exc)
    argv_list = sys.argv[1:] if argv is None else list(argv)
    results: dict[str, Any] = {
        "command": "formation bench " + " ".join(argv_list),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "quick": bool(args.quick),
        "repeats": repeats,
        "measured_once": [s for s in MEASURED_ONCE if s in sections],
        "machine": machine_info(),
    }
    log(f"machine: {json.dumps(results['machine'])}")
    comparison = None
    if plan is None:
        from formation_env.warmup import warm_up

        warm_up()
        rounds = run_rounds(sections, bool(args.quick), repeats)
    else:
        try:
            with interrupts.signals_interrupt():  # SIGTERM too ends in the worktree's removal
                old, new = against.run(plan, sections, bool(args.quick), repeats, round_sections)
        except UserError as exc:
            return report("formation bench", exc)
        rounds = new.rounds
        comparison = against.compare(plan, old, new)
    results["load_average_end"] = load_average()
    results.update(combine_rounds(rounds, sections))
    results.update({k: v for k, v in results["summary"].items() if k != "targets"})
    text = render_markdown(results)
    if comparison is not None:
        results["against"] = comparison
        text = against.markdown(comparison) + "\n\n" + text
    if args.json:  # the files first: a closed stdout (| head) must not lose them
        dump_json(results, args.json, default=float)
        log(f"wrote {args.json}")
    if args.doc:
        write_doc(Path(args.doc), text)
        log(f"wrote {args.doc}")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
