"""The report of a ``formation bench`` run: headline numbers, targets, markdown.

:func:`summarise` picks the headline numbers (the JSON top level) and checks them against
the speed targets; :func:`render_markdown` writes the machine, the targets table and
every section's own markdown (its module's ``markdown``) in :data:`REPORT_ORDER`;
:func:`write_doc` puts that block between the bench markers of a markdown file.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from training.benchmarks.common import table
from training.benchmarks.repeats import (
    cell,
    is_number,
    merge_rounds,
    repeats_of,
    spread,
    spread_note,
)

BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"

# Speed targets on the 2-core CPU machine of docs/performance.md.
TARGET_BATCHED = 5e6  # robot-sub-steps/s, physics + PPC, large batch
TARGET_BARE_RATIO = 0.75  # physics + PPC >= 3/4 of the bare numpy kernel rate
TARGET_REALTIME = 100.0  # single default episode, PPC at its default rate
TARGET_ENV_SHARE = 0.15  # of PPO training wall time
TARGET_COLD_START = 8.0  # s, first PPC env step with an empty numba cache
TARGET_FIRST_DEMO = 20.0  # s, formation demo with an empty cache (first after an install)
TARGET_WARM_DEMO = 4.0  # s, formation demo with the cache filled, figures included

MODULES = {
    "compile": "compile_bench",
    "single": "single_bench",
    "batched": "batched_bench",
    "profile": "profile_bench",
    "scaling": "scaling_bench",
    "float32": "float32_bench",
    "sb3": "sb3_bench",
    "memory": "memory_bench",
    "render": "render_bench",
    "figures": "figures_bench",
    "reset": "reset_bench",
    "vmas": "vmas_compare",
}
"""Section -> its module in ``training.benchmarks``."""
STANDALONE = ("render", "figures", "reset", "vmas")
"""Sections that also run on their own; their results say whether they ``available``-ly
ran, and they add rows to the targets table."""
STANDALONE_HEADLINE = {
    "render": "render_step_fps",
    "figures": "demo_figures_s",
    "reset": "obstacle_reset_ms",
    "vmas": "physics_over_vmas",
}
"""Standalone section -> the summary key of the value of its (first) targets row: frames/s
of env step + render, seconds of the demo's figures, ms of the slowest obstacle-preset
reset, the worst ratio of our physics alone over VMAS."""
REPORT_ORDER = (
    "compile",
    "single",
    "batched",
    "profile",
    "scaling",
    "float32",
    "sb3",
    "memory",
    *STANDALONE,
)


def section_module(section: str) -> Any:
    """The module of ``section`` (``run``, ``markdown``; ``target_rows`` if standalone)."""
    return importlib.import_module(f"training.benchmarks.{MODULES[section]}")


# --------------------------------------------------------------------------- summary
_TARGET_KEYS = (
    "batched_robot_substeps_per_s",
    "batched_over_bare",
    "single_env_realtime_factor",
    "env_share_of_training",
    "compile_cold_s",
    "demo_cold_s",
    "demo_warm_s",
    "rss_growth_mb",
    "peak_rss_mb",
)
"""Summary keys the targets read (a missing median leaves its target out)."""


def _headline_batched(batched: dict[str, Any]) -> dict[str, Any]:
    rows = [
        r for r in batched["rows"] if r["followers"] == max(x["followers"] for x in batched["rows"])
    ]
    big = max(rows, key=lambda r: r["batch"])
    path = "fast" if "fast_ppc" in big else "numpy"
    return {
        "batched_robot_substeps_per_s": big[f"{path}_ppc"],
        "batched_physics_only_robot_substeps_per_s": big[f"{path}_physics"],
        "bare_kernel_robot_steps_per_s": big["bare_numpy"],
        "batched_at": {"batch": big["batch"], "followers": big["followers"], "path": path},
        "batched_over_bare": big[f"{path}_ppc"] / big["bare_numpy"],
    }


def _targets(out: dict[str, Any]) -> dict[str, bool]:
    out = {k: v for k, v in out.items() if not (k in _TARGET_KEYS and not is_number(v))}
    targets = {}
    if "batched_robot_substeps_per_s" in out:
        targets["batched_ge_5e6"] = out["batched_robot_substeps_per_s"] >= TARGET_BATCHED
    if "batched_over_bare" in out:
        targets["batched_ge_075_bare"] = out["batched_over_bare"] >= TARGET_BARE_RATIO
    if "single_env_realtime_factor" in out:
        targets["single_ge_100x_realtime"] = out["single_env_realtime_factor"] >= TARGET_REALTIME
    if "env_share_of_training" in out:
        targets["env_le_15pct_of_training"] = out["env_share_of_training"] <= TARGET_ENV_SHARE
    for key, limit in (
        ("compile_cold_s", TARGET_COLD_START),
        ("demo_cold_s", TARGET_FIRST_DEMO),
        ("demo_warm_s", TARGET_WARM_DEMO),
    ):
        if key in out:
            targets[f"{key}_le_{limit:g}"] = out[key] <= limit
    if "rss_growth_mb" in out and "peak_rss_mb" in out:
        targets["memory_flat"] = out["rss_growth_mb"] < 0.05 * out["peak_rss_mb"] + 5.0
    return targets


def standalone_headlines(results: dict[str, Any]) -> dict[str, float]:
    """The value of each available standalone section's targets row
    (:data:`STANDALONE_HEADLINE` keys); a section whose data does not fit is left out."""
    out: dict[str, float] = {}
    for section, key in STANDALONE_HEADLINE.items():
        res = results.get(section)
        if not (isinstance(res, dict) and res.get("available")):
            continue
        try:
            rows = section_module(section).target_rows(res)
        except (KeyError, TypeError, ValueError, IndexError):
            continue
        if rows and is_number(rows[0][1]):
            out[key] = float(rows[0][1])
    return out


def summarise(results: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers of one round (JSON top level) and the targets."""
    out: dict[str, Any] = {}
    single = results.get("single")
    if single:
        best = single["rows"][0]
        out["single_env_realtime_factor"] = best["realtime_factor"]
        out["single_env_steps_per_s"] = best["env_steps_per_s"]
        out["single_env_path"] = best["path"]
    if results.get("batched"):
        out.update(_headline_batched(results["batched"]))
    sb3 = results.get("sb3")
    if sb3 and sb3.get("available"):
        out["env_share_of_training"] = sb3["rows"][0]["env_share_of_training"]
        out["sb3_env_steps_per_s"] = sb3["rows"][0]["env_steps_per_s"]
    mem = results.get("memory")
    if mem and "peak_rss_mb" in mem:
        out["peak_rss_mb"] = mem["peak_rss_mb"]
        out["rss_growth_mb"] = mem["rss_growth_mb"]
    comp = results.get("compile")
    if comp and "cold_s" in comp:
        out["compile_cold_s"] = comp["cold_s"]
        out["compile_warm_s"] = comp["warm_s"]
        for key in ("demo_cold_s", "demo_warm_s"):
            if key in comp:
                out[key] = comp[key]
    out.update(standalone_headlines(results))
    out["targets"] = _targets(out)
    return out


def combine_rounds(rounds: list[dict[str, Any]], sections: tuple[str, ...]) -> dict[str, Any]:
    """The sections and the summary of a run from its rounds (each a dict of section ->
    result and ``summary`` -> :func:`summarise` of that round): every section and the
    summary merged by :func:`merge_rounds` (medians, ``<key>_repeats``), the summary's
    ``spread`` ({key: [min, max]} over the rounds) added and its targets judged anew on
    the medians."""
    out: dict[str, Any] = {}
    for name in sections:
        present = [r[name] for r in rounds if name in r]
        if present:
            out[name] = merge_rounds(present)
    summary = (
        merge_rounds(
            [{k: v for k, v in r.get("summary", {}).items() if k != "targets"} for r in rounds]
        )
        or {}
    )
    summary["spread"] = {
        k: [min(reps), max(reps)] for k in list(summary) if (reps := repeats_of(summary, k))
    }
    summary["targets"] = _targets(summary)
    out["summary"] = summary
    return out


def headline_values(results: dict[str, Any]) -> dict[str, float]:
    """A run's headline numbers as one flat dict: the numbers of its ``summary`` (written by
    the revision that ran, so an older tree's own headlines count), the standalone
    sections' targets values, and per batch size (``batched_F<f>_B<b>_ppc`` /
    ``_physics``, robot-sub-steps/s on the headline path) the batched core's rates."""
    summary = results.get("summary") or {}
    out = {k: float(v) for k, v in summary.items() if is_number(v) and not k.endswith("_repeats")}
    for k, v in standalone_headlines(results).items():
        out.setdefault(k, v)
    rows = (results.get("batched") or {}).get("rows") or []
    if rows:
        path = (summary.get("batched_at") or {}).get("path") or (
            "fast" if "fast_ppc" in rows[0] else "numpy"
        )
        for r in rows:
            for kind in ("ppc", "physics"):
                if is_number(r.get(f"{path}_{kind}")):
                    out[f"batched_F{r['followers']}_B{r['batch']}_{kind}"] = float(
                        r[f"{path}_{kind}"]
                    )
    return out


# --------------------------------------------------------------------------- markdown
def _machine(results: dict[str, Any]) -> list[str]:
    m = results["machine"]
    return [
        f"Run of {results['date']} (`{results['command']}`), git `{m.get('git_commit') or '-'}`.",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}; "
        + ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v)
        + f"; kernel threads {m.get('kernel_threads')}; load average {m['load_average_start']} at "
        f"start, {results.get('load_average_end')} at end.",
        "",
        *([note, ""] if (note := spread_note(results)) else []),
    ]


def _meets(value: Any, target: str) -> bool | None:
    """Whether ``value`` meets a target written ``">= 30"`` / ``"<= 5"`` (None: unreadable)."""
    op, _, limit = str(target).partition(" ")
    try:
        bound = float(limit)
    except ValueError:
        return None
    if not is_number(value) or op not in (">=", "<="):
        return None
    return bool(value >= bound) if op == ">=" else bool(value <= bound)


def _targets_table(results: dict[str, Any]) -> list[str]:
    s = results["summary"]
    t = s.get("targets", {})
    head = [
        [
            "single default episode, real-time factor",
            cell(s, "single_env_realtime_factor"),
            ">= 100",
            t.get("single_ge_100x_realtime"),
        ],
        [
            "batched physics + PPC, robot-sub-steps/s",
            cell(s, "batched_robot_substeps_per_s"),
            ">= 5e6",
            t.get("batched_ge_5e6"),
        ],
        [
            "... over the bare numpy RK4 kernel (same run)",
            cell(s, "batched_over_bare"),
            ">= 0.75",
            t.get("batched_ge_075_bare"),
        ],
        [
            "env share of PPO training wall time",
            cell(s, "env_share_of_training"),
            "<= 0.15",
            t.get("env_le_15pct_of_training"),
        ],
        ["peak RSS over the long run [MB]", cell(s, "peak_rss_mb"), "flat", t.get("memory_flat")],
    ]
    for key, label, limit in (
        (
            "compile_cold_s",
            "cold start to a first PPC env step (empty cache) [s]",
            TARGET_COLD_START,
        ),
        (
            "demo_cold_s",
            "first formation demo after an install (empty cache) [s]",
            TARGET_FIRST_DEMO,
        ),
        ("demo_warm_s", "formation demo, cache filled, figures included [s]", TARGET_WARM_DEMO),
    ):
        if key in s:
            head.append([label, cell(s, key), f"<= {limit:g}", t.get(f"{key}_le_{limit:g}")])
    for section in STANDALONE:
        res = results.get(section)
        if res and res.get("available"):
            rows = [list(r) for r in section_module(section).target_rows(res)]
            key = STANDALONE_HEADLINE[section]
            if rows and key in s:  # the median over the rounds, judged on it
                met = _meets(s[key], rows[0][2])
                rows[0][1], rows[0][3] = cell(s, key), rows[0][3] if met is None else met
            head += rows
    parts = ["### Targets", "", table(["quantity", "measured", "target", "met"], head), ""]
    if "batched_at" in s:
        parts += [
            f"Batched headline at B = {s['batched_at']['batch']}, F = "
            f"{s['batched_at']['followers']} ({s['batched_at']['path']} path); bare kernel "
            f"{spread(s, 'bare_kernel_robot_steps_per_s')} robot-steps/s, physics alone "
            f"{spread(s, 'batched_physics_only_robot_substeps_per_s')}.",
            "",
        ]
    return parts


def section_markdown(section: str, res: dict[str, Any]) -> str | None:
    """A section's part of the report (None: nothing to show)."""
    if section in STANDALONE and not res.get("available"):
        return f"{section}: {res.get('note')}"
    text: str | None = section_module(section).markdown(res)
    return text


def render_markdown(results: dict[str, Any]) -> str:
    """The result tables of one run (the block that ``--doc`` writes)."""
    parts = _machine(results) + _targets_table(results)
    for section in REPORT_ORDER:
        res = results.get(section)
        if res:
            text = section_markdown(section, res)
            if text is not None:
                parts += [text, ""]
    return "\n".join(parts)


def write_doc(path: Path, block: str) -> None:
    """Replace the text between the bench markers of ``path`` (append them if missing)."""
    text = path.read_text() if path.exists() else ""
    new = f"{BEGIN}\n{block}\n{END}"
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        text = head + new + tail
    else:
        text = text + ("\n" if text and not text.endswith("\n") else "") + new + "\n"
    path.write_text(text)


__all__ = [
    "BEGIN",
    "END",
    "MODULES",
    "REPORT_ORDER",
    "STANDALONE",
    "STANDALONE_HEADLINE",
    "combine_rounds",
    "headline_values",
    "render_markdown",
    "section_markdown",
    "section_module",
    "standalone_headlines",
    "summarise",
    "write_doc",
]
