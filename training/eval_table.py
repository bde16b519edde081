"""The plain-text tables of ``formation eval`` and ``formation demo`` (and ``formation
sweep``): one row per evaluated policy with the 95 % intervals in brackets
(:func:`format_table`), and the task's headline metrics (:func:`format_headline`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from training.formatting import fmt_metric


def _fmt_ci(result: dict[str, Any], key: str, digits: int = 3) -> str:
    ci = result.get(f"{key}_ci95")
    base = fmt_metric(result.get(key), digits)
    if not ci or ci[0] is None:
        return base
    return f"{base} [{fmt_metric(ci[0], digits)}, {fmt_metric(ci[1], digits)}]"


TABLE_COLUMNS = (
    ("policy", "policy", lambda r: str(r["policy"])),
    ("success", "success_rate", lambda r: _fmt_ci(r, "success_rate", 2)),
    ("slot RMS [m]", "slot_error_rms", lambda r: _fmt_ci(r, "slot_error_rms")),
    ("slot max [m]", "slot_error_max", lambda r: fmt_metric(r.get("slot_error_max"))),
    ("dist RMS [m]", "distance_error_rms", lambda r: _fmt_ci(r, "distance_error_rms")),
    ("bear RMS [rad]", "bearing_error_rms", lambda r: _fmt_ci(r, "bearing_error_rms")),
    ("connected", "connectivity_rate", lambda r: fmt_metric(r["connectivity_rate"], 2)),
    (
        "robot coll",
        "robot_collision_episodes",
        lambda r: f"{r['robot_collision_episodes']}/{r['episodes']}",
    ),
    (
        "obst coll",
        "obstacle_collision_episodes",
        lambda r: f"{r['obstacle_collision_episodes']}/{r['episodes']}",
    ),
    (
        "min clear [m]",
        "min_obstacle_clearance",
        lambda r: fmt_metric(r["min_obstacle_clearance"], 2),
    ),
    ("funnel viol", "funnel_violation_rate", lambda r: fmt_metric(r["funnel_violation_rate"], 2)),
    (
        "max|z|",
        "max_abs_z",
        lambda r: "-" if not r.get("max_abs_z") else fmt_metric(max(r["max_abs_z"].values()), 2),
    ),
    ("torque RMS [N m]", "torque_rms", lambda r: fmt_metric(r["torque_rms"], 2)),
    ("torque TV [N m/s]", "torque_variation", lambda r: fmt_metric(r["torque_variation"], 1)),
    ("peak [N m]", "peak_torque", lambda r: fmt_metric(r["peak_torque"], 1)),
)


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """A plain-text metrics table, one row per result (95 % intervals in brackets)."""
    header = [c[0] for c in TABLE_COLUMNS]
    rows = [[c[2](r) for c in TABLE_COLUMNS] for r in results]
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(header)]
    line = "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in rows]
    if results:
        r0 = results[0]
        out.append(
            f"scenario {r0['scenario']}, {r0['episodes']} episodes, seeds "
            f"{r0['seed']}..{r0['seed'] + r0['episodes'] - 1}; errors over the second "
            "half of each episode; success: safe, connected and slot RMS <= "
            f"{r0.get('success_slot_error', '?')} m; [95 % CI]: "
            f"{r0['ci_method']['means']}; rates: {r0['ci_method']['rates']}"
        )
    return "\n".join(out)


def format_headline(task: str, headline: Sequence[str], results: Sequence[dict[str, Any]]) -> str:
    """One line per result with the task's headline metrics."""
    lines = [f"task {task}, headline metrics:"]
    for r in results:
        vals = ", ".join(f"{m} {fmt_metric(r.get(m))}" for m in headline)
        lines.append(f"  {r['policy']}: {vals}")
    return "\n".join(lines)


__all__ = ["TABLE_COLUMNS", "format_headline", "format_table"]
