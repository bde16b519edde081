"""What a sweep (:mod:`training.sweeps.sweep`) writes of its finished cells: one ``formation
eval`` result per group (:func:`group_result`), ``summary.json`` with the groups, the
version, the git commit and the code fingerprint (:func:`summary_document`), and every
per-episode row in ``episodes.csv`` (:func:`write_episodes_csv`).
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from training.common.jsonio import write_json
from training.sweeps.sweep_config import SweepConfig, cell_id, code_fingerprint, group_cells

EPISODES_FILE = "episodes.csv"
SUMMARY_FILE = "summary.json"


def group_result(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The ``formation eval`` result of one group from its cells' records (seed order):
    the first cell's policy fields, ``episodes``/``seed`` of the whole range,
    :func:`~training.evaluation.evaluate.summarize` of all rows, and the rows."""
    from training.evaluation.statistics import summarize

    recs = sorted(records, key=lambda r: r["cell"]["seed"])
    rows = [row for r in recs for row in r["result"]["per_episode"]]
    first = recs[0]["result"]
    out = {k: first[k] for k in ("policy", "scenario")}
    out["episodes"] = len(rows)
    out["seed"] = int(recs[0]["cell"]["seed"])
    for k in (
        "action_mode",
        "controller",
        "controller_overrides",
        "policy_scenario_overrides",
        "ignored_model_overrides",
        "success_slot_error",
        "training_config_differences",
    ):
        out[k] = first[k]
    out.update(summarize(rows))
    out["per_episode"] = rows
    return out


def summary_document(
    config: SweepConfig, records: Mapping[str, Mapping[str, Any]], command: str | None = None
) -> dict[str, Any]:
    """``summary.json``: ``results`` (one ``formation eval`` result per group, in sweep
    order), ``groups`` (aligned: policy, scenario, label, overrides, config, cell ids),
    version, git commit, code fingerprint, command. Groups with unfinished cells are left
    out and listed in ``incomplete``."""
    from formation_env import __version__
    from formation_env.config import to_dict
    from formation_env.presets import resolve
    from training.common.jsonio import jsonable
    from training.common.provenance import git_commit

    results, groups, incomplete = [], [], []
    for key, cells in group_cells(config.cells).items():
        ids = [cell_id(c) for c in cells]
        info = {
            "policy": key[0],
            "scenario": key[1],
            "label": key[2],
            "overrides": dict(cells[0].overrides),
            "cells": ids,
        }
        if not all(i in records for i in ids):
            incomplete.append({**info, "missing": [i for i in ids if i not in records]})
            continue
        cfg = resolve(key[1])
        if cells[0].overrides:
            cfg = cfg.replace(**dict(cells[0].overrides))
        results.append(group_result([records[i] for i in ids]))
        groups.append({**info, "config": to_dict(cfg)})
    doc = {
        "sweep": config.name,
        "results": results,
        "groups": groups,
        "incomplete": incomplete,
        "version": __version__,
        "git_commit": git_commit(),
        "code": code_fingerprint(),
        "command": command,
    }
    return jsonable(doc)


def write_episodes_csv(
    config: SweepConfig, records: Mapping[str, Mapping[str, Any]], path: str | Path
) -> Path:
    """Every per-episode row of the finished cells with policy, scenario, label and
    cell id columns (then :func:`training.evaluation.episodes.per_episode_keys`); a metric with
    ``channels`` (``max_abs_z``) as a JSON list; nan/inf written as such."""
    from formation_env.metric_table import METRICS
    from training.evaluation.episodes import per_episode_keys

    keys = per_episode_keys()
    lists = {m.name for m in METRICS if m.channels}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["policy", "scenario", "label", "cell_id", *keys])
        for c in config.cells:
            rec = records.get(cell_id(c))
            if rec is None:
                continue
            for row in rec["result"]["per_episode"]:
                vals = [json.dumps(row[k]) if k in lists else row[k] for k in keys]
                w.writerow([c.policy, c.scenario, c.label, rec["cell_id"], *vals])
    os.replace(tmp, path)
    return path


def write_outputs(
    config: SweepConfig,
    out: str | Path,
    records: Mapping[str, Mapping[str, Any]],
    command: str | None = None,
) -> dict[str, Any]:
    """Write ``episodes.csv`` and ``summary.json`` (atomically) and return the summary."""
    out = Path(out)
    doc = summary_document(config, records, command)
    write_episodes_csv(config, records, out / EPISODES_FILE)
    tmp = write_json(doc, out / (SUMMARY_FILE + ".tmp"))
    os.replace(tmp, out / SUMMARY_FILE)
    return doc


__all__ = [
    "EPISODES_FILE",
    "SUMMARY_FILE",
    "group_result",
    "summary_document",
    "write_episodes_csv",
    "write_outputs",
]
