"""The baseline ladder of the task suite: the non-learned policies each task is evaluated
with beside the learned runs, read from ``training/configs/suite/ladder.yaml``.

The rungs, in the order the results list them:

- ``ppc``: the paper's controller (residual mode, zero action); then every registered
  variant of it (the registered controller names,
  :func:`formation_env.registry.controller_names`, matching the config's ``controllers``
  patterns: ``ppc-deep``, ``ppc-safe``, ..., and a controller of another installed package
  whose name matches), each by its name;
- ``ppc+offset``: the PPC with the constant reference offset of the joint search
  (:func:`training.studies.calibration.calibrate_offset`);
- ``ppc+pi-loop``: the PPC with the integral loop on the reference
  (:mod:`training.evaluation.pi_policy`, :func:`training.studies.calibration.calibrate_pi`);
- ``privileged-planner`` on the config's ``planner.tasks`` only: the ceiling
  (:mod:`training.suite.planner`, it sees the whole simulator), its search seeded with the
  calibrated rung ``planner.seed_rung``, its ``planner.settings`` fields of
  :class:`training.suite.planner.PlannerSettings`. It is not a baseline a learned policy could
  be: it says how much headroom the interface leaves.

The two calibrated rungs are tuned on training seeds only, with the budget, episodes and
objective of the config, in the interface of the task's learned reference-shaping policy
(the suite passes its ``action.*`` settings), and written to
``training/models/ladder_<kind>_<task>.json`` when that file is missing; an existing file
is used as it is (its ``calibration`` record says how it was made).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping
from pathlib import Path
from typing import Any

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "suite" / "ladder.yaml"
CALIBRATED = ("offset", "pi-loop")
"""The calibrated rungs (``formation calibrate --kind``), in order."""
LABELS = {"offset": "ppc+offset", "pi-loop": "ppc+pi-loop"}
"""Result names of the calibrated rungs."""
KEYS = {"budget", "episodes", "objective", "max_torque_ratio"}


def load_ladder(path: str | Path = CONFIG) -> dict[str, Any]:
    """The ladder config, checked (ValueError naming the file and field): ``{"tasks":
    [names], "controllers": [names], "calibrated": {kind: {budget, episodes, objective,
    max_torque_ratio}}, "planner": {"tasks": [names], "seed_rung": kind or None,
    "settings": {field: value}}}`` with the patterns and ``all`` resolved."""
    from formation_env import yamlio
    from formation_env.tasks import TASKS
    from training.evaluation.policies import reference_policies

    data = yamlio.load_file(path) or {}  # names the file; limits, no duplicate keys
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must be a mapping")
    unknown = sorted(set(data) - {"tasks", "controllers", "calibrated", "planner"})
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}")
    tasks = data.get("tasks", "all")
    tasks = list(TASKS) if tasks == "all" else tasks
    if not isinstance(tasks, list) or any(t not in TASKS for t in tasks):
        raise ValueError(f"{path}: tasks must be 'all' or a list of {tuple(TASKS)}; got {tasks!r}")
    patterns = data.get("controllers", ["ppc*"])
    if not isinstance(patterns, list) or not all(isinstance(p, str) for p in patterns):
        raise ValueError(f"{path}: controllers must be a list of name patterns")
    controllers = [
        c for c in reference_policies() if any(fnmatch.fnmatchcase(c, p) for p in patterns)
    ]
    if "ppc" not in controllers:
        raise ValueError(
            f"{path}: controllers must include ppc (the reference of every "
            f"comparison); got {controllers}"
        )
    calibrated = data.get("calibrated", {}) or {}
    if not isinstance(calibrated, dict) or any(k not in CALIBRATED for k in calibrated):
        raise ValueError(f"{path}: calibrated must map kinds among {CALIBRATED} to settings")
    for kind, settings in calibrated.items():
        if not isinstance(settings, dict) or set(settings) - KEYS:
            raise ValueError(
                f"{path}: calibrated.{kind} must be a mapping with keys among "
                f"{sorted(KEYS)}; got {settings!r}"
            )
    return {
        "tasks": tasks,
        "controllers": ["ppc"] + [c for c in controllers if c != "ppc"],
        "calibrated": {k: dict(calibrated[k]) for k in CALIBRATED if k in calibrated},
        "planner": _planner_settings(data.get("planner") or {}, calibrated, path),
    }


def _planner_settings(data: Any, calibrated: Mapping[str, Any], path: Any) -> dict[str, Any]:
    """The ``planner`` entry of the ladder config, checked (ValueError naming the field):
    ``tasks``, ``seed_rung``, ``settings`` and ``per_task`` (task -> its own ``seed_rung``
    and ``settings``, over the shared ones; read with :func:`planner_for`)."""
    from formation_env.tasks import TASKS

    keys = {"tasks", "seed_rung", "settings", "per_task"}
    if not isinstance(data, dict) or set(data) - keys:
        raise ValueError(
            f"{path}: planner must be a mapping with keys among {sorted(keys)}; got {data!r}"
        )
    tasks = data.get("tasks", [])
    if not isinstance(tasks, list) or any(t not in TASKS for t in tasks):
        raise ValueError(f"{path}: planner.tasks must be a list of {tuple(TASKS)}; got {tasks!r}")
    shared = _planner_entry(data, calibrated, f"{path}: planner")
    per_task = data.get("per_task", {}) or {}
    if not isinstance(per_task, dict) or set(per_task) - set(tasks):
        raise ValueError(
            f"{path}: planner.per_task must map tasks of planner.tasks {tasks} to "
            f"{{seed_rung, settings}}; got {per_task!r}"
        )
    own = {}
    for task, entry in per_task.items():
        if not isinstance(entry, dict) or set(entry) - {"seed_rung", "settings"}:
            raise ValueError(
                f"{path}: planner.per_task.{task} must be a mapping with keys among "
                f"['seed_rung', 'settings']; got {entry!r}"
            )
        merged = {
            "seed_rung": entry.get("seed_rung", shared["seed_rung"]),
            "settings": {**shared["settings"], **(entry.get("settings") or {})},
        }
        own[task] = _planner_entry(merged, calibrated, f"{path}: planner.per_task.{task}")
    return {"tasks": list(tasks), **shared, "per_task": own}


def _planner_entry(data: Mapping[str, Any], calibrated: Mapping[str, Any], where: str) -> dict:
    """``seed_rung`` and ``settings`` of a planner entry, checked."""
    from training.suite.planner import PlannerSettings

    rung = data.get("seed_rung")
    if rung is not None and rung not in calibrated:
        raise ValueError(
            f"{where}.seed_rung must be a calibrated rung of this "
            f"config {sorted(calibrated)} or null; got {rung!r}"
        )
    settings = data.get("settings", {}) or {}
    if not isinstance(settings, dict) or "seed_policy" in settings:
        raise ValueError(
            f"{where}.settings must map PlannerSettings fields (not "
            f"seed_policy: use seed_rung) to values; got {settings!r}"
        )
    try:
        PlannerSettings(**settings)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{where}.settings: {e}") from None
    return {"seed_rung": rung, "settings": dict(settings)}


def planner_for(rungs: Mapping[str, Any], task: str) -> dict[str, Any]:
    """The planner's ``seed_rung`` and ``settings`` on ``task`` (its ``per_task`` entry,
    else the shared ones) from a loaded ladder config."""
    conf = rungs["planner"]
    own = conf.get("per_task", {}).get(task) or conf
    return {"seed_rung": own["seed_rung"], "settings": dict(own["settings"])}


def policy_path(models: Path, kind: str, task: str) -> Path:
    """``models/ladder_<kind>_<task>.json`` (dashes as underscores)."""
    return Path(models) / f"ladder_{kind.replace('-', '_')}_{task.replace('-', '_')}.json"


def calibrated_policy(
    kind: str, task: str, interface: Mapping[str, Any], models: Path, settings: Mapping[str, Any]
) -> Path:
    """The policy file of rung ``kind`` for ``task``, calibrated on training seeds (with
    the dotted ``interface`` overrides and the config's ``settings``) when missing."""
    from training.common.jsonio import write_json
    from training.studies.calibration import calibrate

    path = policy_path(models, kind, task)
    if not path.exists():
        doc = calibrate(task, kind, overrides=dict(interface), **dict(settings))
        write_json(doc, path)
        cal = doc["calibration"]
        print(
            f"suite: calibrated {path} ({cal['candidates']} candidates x {cal['episodes']} "
            f"training episodes, {cal['wall_time_s']} s)",
            flush=True,
        )
    return path


def ladder_policies(
    task: str, interfaces: Mapping[str, Mapping[str, Any]], models: Path, ladder: Mapping[str, Any]
) -> dict[str, str]:
    """Result name -> policy (a controller name or a policy file) of every rung for
    ``task``; ``interfaces``: per calibrated kind its dotted ``action.*`` overrides."""
    out: dict[str, str] = {c: c for c in ladder["controllers"]}
    for kind, settings in ladder["calibrated"].items():
        out[LABELS[kind]] = str(
            calibrated_policy(kind, task, interfaces.get(kind, {}), models, settings)
        )
    return out


__all__ = [
    "CALIBRATED",
    "CONFIG",
    "LABELS",
    "calibrated_policy",
    "ladder_policies",
    "load_ladder",
    "policy_path",
]
