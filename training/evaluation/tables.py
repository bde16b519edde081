"""Markdown tables of ``formation eval`` JSON files, and paired per-seed differences.

Usage: ``python -m training.evaluation.tables FILE.json [FILE.json ...]`` (results of one preset,
concatenated). Prints one table row per policy with the 95 % intervals of the JSON, then
the paired per-episode difference of every policy against ``ppc`` on the same seeds
(mean, percentile bootstrap over episodes: 2000 resamples, generator seed 0, and the
difference relative to the PPC's mean) in slot error, distance error and torque variation.
This is what docs/results.md quotes.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from training.common.formatting import fmt_fixed as _fmt


def _with_ci(r: dict[str, Any], key: str, digits: int = 3) -> str:
    """``value [lo, hi]``; ``-`` when the result has no such metric (an older file)."""
    lo, hi = r.get(key + "_ci95") or [None, None]
    value = r.get(key)
    return (
        f"{_fmt(value, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"
        if value is not None
        else "-"
    )


def _name(r: dict[str, Any]) -> str:
    return str(r["policy"]).split("/")[-1]


def table(results: list[dict[str, Any]]) -> str:
    """One markdown row per result: success rate, slot error (RMS, max), distance and
    bearing RMS, connectivity, robot and obstacle collision episodes, clearance, torques
    (95 % intervals in brackets)."""
    first = results[0]
    lines = [
        f"preset `{first['scenario']}`, {first['episodes']} episodes, seeds "
        f"{first['seed']}..{first['seed'] + first['episodes'] - 1}",
        "",
        "| policy | success rate | slot err RMS [m] | slot err max [m] | "
        "distance err RMS [m] | bearing err RMS [rad] | connectivity rate | "
        "robot-collision episodes | obstacle-collision episodes | "
        "min obstacle clearance [m] | torque RMS [N m] | torque variation [N m/s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lo, hi = r["connectivity_rate_ci95"]
        n = r["episodes"]
        win = (
            "" if r["window_episodes"] == n else f" (window reached in {r['window_episodes']}/{n})"
        )
        lines.append(
            f"| {_name(r)} | {_with_ci(r, 'success_rate', 2)} | "
            f"{_with_ci(r, 'slot_error_rms', 4)}{win} | {_with_ci(r, 'slot_error_max', 4)} | "
            f"{_with_ci(r, 'distance_error_rms', 4)} | "
            f"{_with_ci(r, 'bearing_error_rms', 4)} | {_fmt(r['connectivity_rate'], 2)} "
            f"[{lo:.2f}, {hi:.2f}] | {r['robot_collision_episodes']}/{n} | "
            f"{r['obstacle_collision_episodes']}/{n} | "
            f"{_fmt(r['min_obstacle_clearance'])} | {_with_ci(r, 'torque_rms', 2)} | "
            f"{_with_ci(r, 'torque_variation', 2)} |"
        )
    return "\n".join(lines)


def paired_differences(
    results: list[dict[str, Any]],
    reference: str = "ppc",
    keys: tuple[str, ...] = ("slot_error_rms", "distance_error_rms", "torque_variation"),
) -> str:
    ref = next(r for r in results if r["policy"] == reference)
    rng = np.random.default_rng(0)
    lines = [
        f"paired per-episode difference vs {reference} (same seeds), mean [95 % bootstrap, "
        f"2000 resamples, seed 0], relative to {reference}'s mean:",
        "",
    ]
    for r in results:
        if r is ref:
            continue
        out = []
        for k in keys:
            a = np.array([np.nan if e.get(k) is None else e[k] for e in r["per_episode"]], float)
            b = np.array([np.nan if e.get(k) is None else e[k] for e in ref["per_episode"]], float)
            d = a - b
            if not np.all(np.isfinite(d)):
                out.append(f"{k}: n/a (non-finite episodes)")
                continue
            boot = [d[rng.integers(0, len(d), len(d))].mean() for _ in range(2000)]
            lo, hi = np.percentile(boot, [2.5, 97.5])
            out.append(
                f"{k}: {d.mean():+.5f} [{lo:+.5f}, {hi:+.5f}] ({100 * d.mean() / b.mean():+.2f} %)"
            )
        lines.append(f"- {_name(r)}: " + "; ".join(out))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    paths = list(sys.argv[1:] if argv is None else argv)
    if not paths:
        print(__doc__)
        return 2
    results: list[dict[str, Any]] = []
    for p in paths:
        with open(p) as fh:
            results += json.load(fh)["results"]
    print(table(results))
    print()
    print(paired_differences(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
