"""The markdown tables of the reference-controller study (``tables.md`` of
``formation study``, pasted into docs/results.md).

:func:`tables_markdown` renders a study results document (training/studies/study.py): the
matrices preset x controller of the main grid, the max |z| per channel, the options
beyond the paper against ``ppc`` on the same seeds, the rate sensitivity and the
analyses (error growth with tree depth, the obstacle gap). Numbers are written with
:func:`training.common.formatting.fmt_cell`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from training.common.formatting import fmt_cell as _f
from training.evaluation.statistics import Z_CHANNELS


def _z(mz: Mapping[str, float] | None) -> str:
    if not mz:
        return "-"
    return ", ".join(_f(mz[c], 2) for c in Z_CHANNELS)


def _funnel_count(r: Mapping[str, Any]) -> str:
    return (
        "-"
        if r["funnel_violation_rate"] is None
        else f"{round(r['funnel_violation_rate'] * r['episodes'])}/{r['episodes']}"
    )


def _main_grid(doc: Mapping[str, Any]) -> list[str]:
    """The preset x controller matrices, one per metric."""
    presets = doc["settings"]["presets"]
    ctrls = doc["settings"]["controllers"]
    cell = {(r["preset"], r["controller"]): r for r in doc["main"]}
    lines: list[str] = []

    def matrix(title: str, fn: Callable[[Mapping[str, Any]], str]) -> None:
        lines.append(f"**{title}**")
        lines.append("")
        lines.append("| preset | " + " | ".join(f"`{c}`" for c in ctrls) + " |")
        lines.append("|---|" + "---|" * len(ctrls))
        for p in presets:
            vals = [fn(cell[(p, c)]) if (p, c) in cell else "-" for c in ctrls]
            lines.append(f"| {p} | " + " | ".join(vals) + " |")
        lines.append("")

    def frac(key: str) -> Callable[[Mapping[str, Any]], str]:
        return lambda r: f"{r[key]}/{r['episodes']}"

    matrix(
        "Connectivity kept on every edge at every physics sub-step (episodes)",
        lambda r: f"{r['episodes'] - r['disconnected_episodes']}/{r['episodes']}",
    )
    matrix(
        "Episodes with a robot-robot collision (any pair, centre distance < R_m)",
        frac("robot_collision_episodes"),
    )
    matrix(
        "Episodes with an obstacle collision (clearance < 0)", frac("obstacle_collision_episodes")
    )
    matrix(
        "Minimum obstacle clearance over all episodes [m]",
        lambda r: _f(r["min_obstacle_clearance"], 2),
    )
    matrix("Episodes with a funnel violation (any |z| >= 1; PPC family only)", _funnel_count)
    matrix(
        "Steady-state distance error RMS [m], mean over episodes "
        "(share of episodes <= rho(inf) = 0.1 m)",
        lambda r: (
            f"{_f(r['distance_error_rms'])} ({_f(r['share_distance_rms_within_rho_inf'], 2)})"
        ),
    )
    matrix(
        "Steady-state bearing error RMS [rad] against the nominal bearing, mean "
        "(share <= rho(inf) = 0.1 rad)",
        lambda r: f"{_f(r['bearing_error_rms'])} ({_f(r['share_bearing_rms_within_rho_inf'], 2)})",
    )
    matrix("Applied torque RMS [N m], mean over episodes", lambda r: _f(r["torque_rms"], 1))
    matrix(
        "Applied torque total variation [N m/s], mean (median)",
        lambda r: f"{_f(r['torque_variation'], 1)} ({_f(r['torque_variation_median'], 1)})",
    )
    matrix("Peak |applied torque| [N m]", lambda r: _f(r["peak_torque"], 0))
    return lines


def _max_abs_z(doc: Mapping[str, Any]) -> list[str]:
    cell = {(r["preset"], r["controller"]): r for r in doc["main"]}
    lines = [
        "**Max |z| per channel (z1 distance, z2 bearing, z3 heading, z4 linear velocity, "
        "z5 angular velocity): maximum over all episodes / 95th percentile over episodes**",
        "",
        "| preset | controller | max | p95 |",
        "|---|---|---|---|",
    ]
    for p in doc["settings"]["presets"]:
        for c in doc["settings"]["controllers"]:
            r = cell.get((p, c))
            if r is None or not r["max_abs_z"]:
                continue
            lines.append(f"| {p} | `{c}` | {_z(r['max_abs_z'])} | {_z(r['max_abs_z_p95'])} |")
    lines.append("")
    return lines


def _paired(doc: Mapping[str, Any]) -> list[str]:
    if not doc.get("paired"):
        return []
    lines = [
        "**Options beyond the paper vs `ppc`, same seeds: episodes with the event "
        "under ppc -> under the option (removed / introduced)**",
        "",
        "| preset | option | robot-robot | obstacle | disconnected | funnel violation | "
        "median change of min clearance [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in doc["paired"]:

        def ev(k: str, row: Mapping[str, Any] = row) -> str:
            e = row[k]
            return f"{e['base']} -> {e['option']} (-{e['removed']} / +{e['introduced']})"

        lines.append(
            f"| {row['preset']} | `{row['option']}` | {ev('robot_collision')} | "
            f"{ev('obstacle_collision')} | {ev('disconnected')} | {ev('funnel_violation')} | "
            f"{_f(row['median_clearance_change'], 3)} |"
        )
    lines.append("")
    return lines


def _sensitivity(doc: Mapping[str, Any]) -> list[str]:
    if not doc.get("sensitivity"):
        return []
    lines = [
        "**Rate sensitivity (physics step, controller period)**",
        "",
        "| preset | controller | setting | connected | robot / obstacle collisions | "
        "funnel viol. | max \\|z\\| (z1..z5) | e_d RMS [m] | e_psi RMS [rad] | "
        "tau RMS [N m] | TV [N m/s] | peak [N m] | diverged |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["sensitivity"]:
        lines.append(
            f"| {r['preset']} | `{r['controller']}` | {r['setting']} | "
            f"{r['episodes'] - r['disconnected_episodes']}/{r['episodes']} | "
            f"{r['robot_collision_episodes']} / {r['obstacle_collision_episodes']} | "
            f"{_funnel_count(r)} | "
            f"{_z(r['max_abs_z'])} | {_f(r['distance_error_rms'])} | "
            f"{_f(r['bearing_error_rms'])} | "
            f"{_f(r['torque_rms'], 1)} | {_f(r['torque_variation'], 1)} | "
            f"{_f(r['peak_torque'], 0)} | "
            f"{r['diverged_episodes']} |"
        )
    lines.append("")
    return lines


def _analyses(doc: Mapping[str, Any], depth_preset: str) -> list[str]:
    an = doc.get("analyses", {})
    lines: list[str] = []
    if an.get("depth"):
        a = an["depth"]
        lines += [
            f"**`{a['controller']}` on `{depth_preset}` by tree depth "
            f"({a['episodes']} episodes, seeds {a['seed']}..)**",
            "",
            "| depth | followers | median max \\|z\\| (10-90 %) | episodes with a violation | "
            "median first-violation time [s] | first channel (counts) |",
            "|---|---|---|---|---|---|",
        ]
        for r in a["by_depth"]:
            lines.append(
                f"| {r['depth']} | {r['followers']} | {_f(r['max_abs_z_median'], 2)} "
                f"({_f(r['max_abs_z_p10'], 2)}-{_f(r['max_abs_z_p90'], 2)}) | "
                f"{_f(r['violation_share'], 2)} | {_f(r['first_violation_time_median'], 1)} | "
                f"{r['first_channel_counts']} |"
            )
        lines.append("")
    for a in an.get("depth_variants", []):
        lines.append(
            f"- `{a['controller']}` on `{depth_preset}` with {a['overrides']}: median max |z| "
            "by depth "
            + ", ".join(f"{r['depth']}: {_f(r['max_abs_z_median'], 2)}" for r in a["by_depth"])
        )
    if an.get("depth_variants"):
        lines.append("")
    if an.get("gap"):
        g = an["gap"]
        lines.append(
            f"**`{g['preset']}` obstacle geometry ({g['episodes']} seeds):** surface-to-surface "
            f"gap between the two obstacles {_f(g['gap_min'], 2)}-{_f(g['gap_max'], 2)} m "
            f"(median {_f(g['gap_median'], 2)}); two followers passing between them side by "
            f"side need 3 R_m = {_f(g['needed'], 2)} m; gap below that in "
            f"{_f(100 * g['share_gap_below_needed'], 0)} % of the seeds."
        )
        lines.append("")
    return lines


def tables_markdown(doc: Mapping[str, Any], depth_preset: str) -> str:
    """Every table of a study results document (``depth_preset``: the preset of its depth
    analysis)."""
    lines = [
        f"Produced by `{doc['command']}` (git {doc['git_commit']}, formation_env "
        f"{doc['version']}); episode k of every cell uses seed {doc['settings']['seed']} + k; "
        "termination on collision off (every episode runs its full length).",
        "",
    ]
    lines += _main_grid(doc)
    lines += _max_abs_z(doc)
    lines += _paired(doc)
    lines += _sensitivity(doc)
    lines += _analyses(doc, depth_preset)
    return "\n".join(lines) + "\n"


__all__ = ["tables_markdown"]
