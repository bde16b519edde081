"""The privileged ceiling of the suite's ladder, kept per task: :func:`ceiling` runs the
planner (:mod:`training.suite.planner`, seeded with a calibrated rung) once per task, episode
count and first seed, and reuses the kept result while its settings and its seed rung's
contents are the same (``python -m training.suite ceiling`` runs it apart from
``evaluate``, which then reads it)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def _rung_digest(path: str) -> str:
    """The seed rung's file hash (:func:`training.sweeps.sweep_config.sha256_path`), "" for none."""
    from training.sweeps.sweep_config import sha256_path

    return sha256_path(Path(path)) if path else ""


def ceiling(
    out: Path,
    task: str,
    episodes: int,
    seed: int,
    rungs: Mapping[str, Any],
    policies: Mapping[str, str],
    overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The ladder's privileged planner on ``episodes`` episodes of ``task`` from ``seed``
    (:func:`training.suite.planner.evaluate_planner`, seeded with the ladder's ``seed_rung``
    policy of ``policies``). Kept in ``out/ceiling/<task>-s<seed>-k<episodes>.json`` and
    reused while its planner settings and its seed rung's contents are the same (at ~40 s
    an episode it can run apart, ``suite ceiling``, beside the training); ``overrides``
    (quick checks) bypass it."""
    from training.common.jsonio import write_json
    from training.common.provenance import git_commit
    from training.suite.ladder import LABELS, planner_for
    from training.suite.planner import PlannerSettings, evaluate_planner

    conf = planner_for(rungs, task)
    seeded = (
        {} if conf["seed_rung"] is None else {"seed_policy": policies[LABELS[conf["seed_rung"]]]}
    )
    settings = {**conf["settings"], **seeded}
    path = Path(out) / "ceiling" / f"{task}-s{seed}-k{episodes}.json"
    wanted = PlannerSettings(**settings).to_dict()
    rung = _rung_digest(wanted["seed_policy"])
    if not overrides and path.is_file():
        kept = json.loads(path.read_text())
        had = dict(kept.get("planner") or {})
        # the seed rung by its contents: the same policy file read from another checkout
        if {**had, "seed_policy": ""} == {**wanted, "seed_policy": ""} and (
            kept.get("seed_policy_sha256", _rung_digest(had.get("seed_policy", ""))) == rung
        ):
            print(f"suite: {task}: the ceiling of {path}", flush=True)
            return kept
    result = evaluate_planner(task, episodes, seed, overrides=overrides, **settings)
    if not overrides:
        result["seed_policy_sha256"] = rung
        result["git_commit"] = git_commit()
        write_json(result, path)
    return result


__all__ = ["ceiling"]
