"""How far a policy carries beyond its training task: each policy on the other tasks and on
variations of its own (fault intensity, leader path, formation, follower count), beside
the PPC and the policy's base rung on the same episodes.

    python -m training.suite generalise --policy training/models/ppo_base_faults_heavy.zip \\
        [--policy ...] [--episodes 16] [--split validation|test] [--json FILE]
    python -m training.suite table --generalisation FILE

A policy's home task is the scenario its sidecar or policy file names (a task of
:data:`formation_env.tasks.TASKS`). The conditions are:

- every other task, as that task is judged (its settings, seeds and success bound);
- the home task with one change each (:data:`VARIATIONS`): faults switched off; harsher
  faults (random intervals with effectiveness in [0.2, 0.6] and bias up to 3 N m); the
  leader on a figure eight or on a straight line that turns at 0.15 rad/s; the formation
  25 % wider; only the first two followers.

Each condition evaluates the policy, the PPC and, for a residual on a calibrated rung
(``env.base_policy``, :mod:`training.evaluation.base_policy`), that rung alone, on the same seeds.
The policy's interface (sidecar overrides) is imposed as always; the rest of its
training configuration differs on purpose, and every difference is recorded in the
result (``training_config_differences``). A condition the scenario cannot take (a
variation that leaves a per-follower setting of the task the wrong length) is recorded
with its error instead of results.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from formation_env.config import EnvConfig

VARIATIONS: tuple[tuple[str, Callable[[EnvConfig], dict[str, Any]]], ...] = (
    ("faults off", lambda c: {"faults.kind": "none"}),
    (
        "faults harsher",
        lambda c: {
            "faults.kind": "random",
            "faults.effectiveness_floor": 0.2,
            "faults.effectiveness_ceiling": 0.6,
            "faults.max_bias": 3.0,
        },
    ),
    ("leader figure eight", lambda c: {"leader.kind": "figure_eight"}),
    (
        "leader straight, then turning",
        lambda c: {"leader.kind": "straight_turn", "leader.turn_rate": 0.15},
    ),
    (
        "formation 25 % wider",
        lambda c: {"formation.distance": tuple(1.25 * d for d in c.formation.distance)},
    ),
    (
        "two followers",
        lambda c: {
            "formation.parents": tuple(c.formation.parents[:2]),
            "formation.distance": tuple(c.formation.distance[:2]),
            "formation.bearing": tuple(c.formation.bearing[:2]),
        },
    ),
)
"""(label, the home task's config -> dotted overrides): one change of the home task each."""
BRIEF = (
    "success_rate",
    "slot_error_rms",
    "robot_collision_episodes",
    "obstacle_collision_episodes",
    "connectivity_rate",
    "distance_error_rms",
    "bearing_error_rms",
    "torque_variation",
)


def home_task(policy: str) -> str:
    """The task a saved model or policy file was trained or calibrated on; ValueError
    naming the policy when it records none."""
    from formation_env.tasks import TASKS
    from training.evaluation.policies import policy_file_kind, read_model_metadata

    if policy_file_kind(policy) is not None:
        import json

        name = json.loads(Path(policy).read_text()).get("task")
    else:
        name = read_model_metadata(policy).get("scenario")
    if name not in TASKS:
        raise ValueError(
            f"--policy {policy}: its training task {name!r} is not one of {sorted(TASKS)}"
        )
    return str(name)


def base_rung(policy: str) -> dict[str, Any] | None:
    """The embedded base policy of a residual model (None otherwise)."""
    from training.evaluation.policies import policy_file_kind, read_model_metadata

    if policy_file_kind(policy) is not None:
        return None
    return read_model_metadata(policy).get("base_policy")


def conditions(task_name: str) -> list[tuple[str, str, dict[str, Any]]]:
    """(label, task, overrides) of every condition of a policy whose home is ``task_name``."""
    from formation_env.tasks import TASKS, get_task

    home = get_task(task_name).config()
    out: list[tuple[str, str, dict[str, Any]]] = [
        (f"task {name}", name, {}) for name in TASKS if name != task_name
    ]
    out += [(label, task_name, make(home)) for label, make in VARIATIONS]
    return out


def _brief(result: Mapping[str, Any]) -> dict[str, Any]:
    return {k: result.get(k) for k in BRIEF} | {
        "episodes": result["episodes"],
        "training_config_differences": result.get("training_config_differences"),
    }


def generalisation_report(
    policies: Sequence[str], episodes: int, split: str = "validation", commit: str | None = None
) -> dict[str, Any]:
    """The JSON document of ``python -m training.suite generalise`` (module docstring)."""
    from formation_env.tasks import get_task
    from training.common.provenance import git_commit
    from training.evaluation.evaluate import evaluate
    from training.evaluation.policies import make_policy

    doc: dict[str, Any] = {
        "git_commit": commit or git_commit(),
        "split": split,
        "episodes": episodes,
        "policies": {},
    }
    for policy in policies:
        home = home_task(policy)
        base = base_rung(policy)
        entry: dict[str, Any] = {"home_task": home, "conditions": {}}
        for label, task_name, overrides in conditions(home):
            t0 = time.perf_counter()
            task = get_task(task_name)
            first, _ = task.seeds(split)
            row: dict[str, Any] = {"task": task_name, "overrides": overrides}
            try:
                cfg = task.config(**overrides)
                runs = {"policy": policy, "ppc": "ppc"}
                with warnings.catch_warnings():  # the differences are the point; recorded
                    warnings.simplefilter("ignore")
                    row["results"] = {
                        k: _brief(evaluate(p, cfg, episodes, first)) for k, p in runs.items()
                    }
                    if base is not None:
                        spec = _base_spec(make_policy, base)
                        row["results"]["base rung"] = _brief(evaluate(spec, cfg, episodes, first))
            except ValueError as exc:
                row["error"] = " ".join(str(exc).split())
            row["wall_time_s"] = round(time.perf_counter() - t0, 1)
            entry["conditions"][label] = row
            print(
                f"generalise: {Path(policy).name} / {label} in {row['wall_time_s']} s", flush=True
            )
        doc["policies"][policy] = entry
    return doc


def _base_spec(make_policy: Callable[[Any], Any], base: Mapping[str, Any]) -> Any:
    """The base rung as a policy spec (the embedded content, as its file would run)."""
    import dataclasses

    from training.evaluation import base_policy

    spec = make_policy("ppc")
    return dataclasses.replace(
        spec,
        label=f"base {base['kind']}",
        action_mode="reference",
        controller=base["controller"],
        scenario_overrides=base_policy.interface_overrides(base, {}),
        act=base_policy.actions(base),
    )


def generalisation_markdown(doc: Mapping[str, Any]) -> str:
    """Per policy: one row per condition, the policy's success, slot RMS and collisions
    beside the PPC's and its base rung's."""
    lines: list[str] = []
    k = doc["episodes"]
    for policy, entry in doc["policies"].items():
        has_base = any("base rung" in c.get("results", {}) for c in entry["conditions"].values())
        who = ["policy", "PPC"] + (["base rung"] if has_base else [])
        keys = ["policy", "ppc"] + (["base rung"] if has_base else [])
        lines += [
            f"**`{Path(policy).name}`** (trained on `{entry['home_task']}`; {k} "
            f"{doc['split']} episodes per condition)",
            "",
            "| condition | "
            + " | ".join(f"success: {w}" for w in who)
            + " | "
            + " | ".join(f"slot RMS [m]: {w}" for w in who)
            + " | robot / obstacle collision eps: policy | ... PPC |",
            "|---" * (2 * len(who) + 3) + "|",
        ]
        for label, c in entry["conditions"].items():
            if "error" in c:
                lines.append(f"| {label} | n/a: {c['error'][:80]} |")
                continue
            r = c["results"]
            succ = [_fraction(r[x]["success_rate"], k) for x in keys]
            slot = [_num(r[x]["slot_error_rms"]) for x in keys]
            coll = [
                f"{r[x]['robot_collision_episodes']} / {r[x]['obstacle_collision_episodes']}"
                for x in ("policy", "ppc")
            ]
            lines.append(f"| {label} | " + " | ".join(succ + slot + coll) + " |")
        lines.append("")
    return "\n".join(lines)


def _fraction(rate: Any, episodes: int) -> str:
    return "-" if rate is None else f"{round(float(rate) * episodes)}/{episodes}"


def _num(x: Any) -> str:
    return "-" if x is None else f"{float(x):.3g}"


__all__ = [
    "BRIEF",
    "VARIATIONS",
    "base_rung",
    "conditions",
    "generalisation_markdown",
    "generalisation_report",
    "home_task",
]
