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
from training.formatting import fmt_rate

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
    "compile": "compile_bench", "single": "single_bench", "batched": "batched_bench",
    "profile": "profile_bench", "scaling": "scaling_bench", "float32": "float32_bench",
    "sb3": "sb3_bench", "memory": "memory_bench", "render": "render_bench",
    "figures": "figures_bench", "reset": "reset_bench", "vmas": "vmas_compare",
}
"""Section -> its module in ``training.benchmarks``."""
STANDALONE = ("render", "figures", "reset", "vmas")
"""Sections that also run on their own; their results say whether they ``available``-ly
ran, and they add rows to the targets table."""
REPORT_ORDER = ("compile", "single", "batched", "profile", "scaling", "float32", "sb3",
                "memory", *STANDALONE)


def section_module(section: str) -> Any:
    """The module of ``section`` (``run``, ``markdown``; ``target_rows`` if standalone)."""
    return importlib.import_module(f"training.benchmarks.{MODULES[section]}")


# --------------------------------------------------------------------------- summary
def _headline_batched(batched: dict[str, Any]) -> dict[str, Any]:
    rows = [r for r in batched["rows"]
            if r["followers"] == max(x["followers"] for x in batched["rows"])]
    big = max(rows, key=lambda r: r["batch"])
    path = "fast" if "fast_ppc" in big else "numpy"
    return {"batched_robot_substeps_per_s": big[f"{path}_ppc"],
            "batched_physics_only_robot_substeps_per_s": big[f"{path}_physics"],
            "bare_kernel_robot_steps_per_s": big["bare_numpy"],
            "batched_at": {"batch": big["batch"], "followers": big["followers"], "path": path},
            "batched_over_bare": big[f"{path}_ppc"] / big["bare_numpy"]}


def _targets(out: dict[str, Any]) -> dict[str, bool]:
    targets = {}
    if "batched_robot_substeps_per_s" in out:
        targets["batched_ge_5e6"] = out["batched_robot_substeps_per_s"] >= TARGET_BATCHED
        targets["batched_ge_075_bare"] = out["batched_over_bare"] >= TARGET_BARE_RATIO
    if "single_env_realtime_factor" in out:
        targets["single_ge_100x_realtime"] = out["single_env_realtime_factor"] >= TARGET_REALTIME
    if "env_share_of_training" in out:
        targets["env_le_15pct_of_training"] = out["env_share_of_training"] <= TARGET_ENV_SHARE
    for key, limit in (("compile_cold_s", TARGET_COLD_START), ("demo_cold_s", TARGET_FIRST_DEMO),
                       ("demo_warm_s", TARGET_WARM_DEMO)):
        if key in out:
            targets[f"{key}_le_{limit:g}"] = out[key] <= limit
    if "rss_growth_mb" in out:
        targets["memory_flat"] = out["rss_growth_mb"] < 0.05 * out["peak_rss_mb"] + 5.0
    return targets


def summarise(results: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers (JSON top level) and the targets."""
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
    out["targets"] = _targets(out)
    return out


# --------------------------------------------------------------------------- markdown
def _machine(results: dict[str, Any]) -> list[str]:
    m = results["machine"]
    return [f"Run of {results['date']} (`{results['command']}`), git `{m.get('git_commit') or '-'}`.",
            "",
            f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}; " +
            ", ".join(f"{k} {v}" for k, v in m["packages"].items() if v) +
            f"; kernel threads {m.get('kernel_threads')}; load average {m['load_average_start']} at "
            f"start, {results.get('load_average_end')} at end.", ""]


def _targets_table(results: dict[str, Any]) -> list[str]:
    s = results["summary"]
    t = s.get("targets", {})
    head = [
        ["single default episode, real-time factor", s.get("single_env_realtime_factor"), ">= 100",
         t.get("single_ge_100x_realtime")],
        ["batched physics + PPC, robot-sub-steps/s", s.get("batched_robot_substeps_per_s"), ">= 5e6",
         t.get("batched_ge_5e6")],
        ["... over the bare numpy RK4 kernel (same run)", s.get("batched_over_bare"), ">= 0.75",
         t.get("batched_ge_075_bare")],
        ["env share of PPO training wall time", s.get("env_share_of_training"), "<= 0.15",
         t.get("env_le_15pct_of_training")],
        ["peak RSS over the long run [MB]", s.get("peak_rss_mb"), "flat", t.get("memory_flat")],
    ]
    for key, label, limit in (
            ("compile_cold_s", "cold start to a first PPC env step (empty cache) [s]",
             TARGET_COLD_START),
            ("demo_cold_s", "first formation demo after an install (empty cache) [s]",
             TARGET_FIRST_DEMO),
            ("demo_warm_s", "formation demo, cache filled, figures included [s]",
             TARGET_WARM_DEMO)):
        if key in s:
            head.append([label, s[key], f"<= {limit:g}", t.get(f"{key}_le_{limit:g}")])
    for section in STANDALONE:
        res = results.get(section)
        if res and res.get("available"):
            head += section_module(section).target_rows(res)
    parts = ["### Targets", "", table(["quantity", "measured", "target", "met"], head), ""]
    if "batched_at" in s:
        parts += [f"Batched headline at B = {s['batched_at']['batch']}, F = "
                  f"{s['batched_at']['followers']} ({s['batched_at']['path']} path); bare kernel "
                  f"{fmt_rate(s.get('bare_kernel_robot_steps_per_s'))} robot-steps/s, physics alone "
                  f"{fmt_rate(s.get('batched_physics_only_robot_substeps_per_s'))}.", ""]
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


__all__ = ["BEGIN", "END", "MODULES", "REPORT_ORDER", "STANDALONE", "render_markdown",
           "section_markdown", "section_module", "summarise", "write_doc"]
