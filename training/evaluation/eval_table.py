"""The plain-text tables of ``formation eval`` and ``formation demo`` (and ``formation
sweep``): one row per evaluated policy with the 95 % intervals in brackets
(:func:`format_table`; its columns are those of the metrics table
:data:`formation_env.metric_table.METRICS` with a ``title``, :func:`table_columns`), and the
task's headline metrics (:func:`format_headline`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

from formation_env.metric_table import printed_metrics, summary_key
from training.common.formatting import MISSING, fmt_metric


def _fmt_ci(result: dict[str, Any], key: str, digits: int = 3) -> str:
    ci = result.get(f"{key}_ci95")
    base = fmt_metric(result.get(key), digits)
    if not ci or ci[0] is None:
        return base
    return f"{base} [{fmt_metric(ci[0], digits)}, {fmt_metric(ci[1], digits)}]"


def _cell(style: str, key: str, digits: int, result: dict[str, Any]) -> str:
    """The cell of summary ``key`` of ``result`` in ``style`` (``Metric.style``)."""
    if style == "interval":
        return _fmt_ci(result, key, digits)
    if style == "of_episodes":
        return f"{fmt_metric(result.get(key))}/{result['episodes']}"
    if style == "channel_max":
        channels = result.get(key)
        return MISSING if not channels else fmt_metric(max(channels.values()), digits)
    return fmt_metric(result.get(key), digits)


Column = tuple[str, str, Callable[[dict[str, Any]], str]]
"""(title, summary key, the cell of a result)."""


def table_columns() -> tuple[Column, ...]:
    """The columns of :func:`format_table`: ``policy``, then every metric of the metrics
    table with a ``title`` (read now), showing its first summary statistic."""
    cols: list[Column] = [("policy", "policy", lambda r: str(r["policy"]))]
    for m in printed_metrics():
        key = summary_key(m, m.summary[0])
        cols.append((m.title, key, functools.partial(_cell, m.style, key, m.digits)))
    return tuple(cols)


TABLE_COLUMNS = table_columns()
"""The columns of :func:`format_table` (:func:`table_columns`)."""


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """A plain-text metrics table, one row per result (95 % intervals in brackets)."""
    columns = table_columns()
    header = [c[0] for c in columns]
    rows = [[c[2](r) for c in columns] for r in results]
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


__all__ = ["TABLE_COLUMNS", "format_headline", "format_table", "table_columns"]
