"""Where an evaluated scenario differs from the one a model was trained on.

A learned policy is only known to work on what it was trained on. ``formation eval``
therefore compares the scenario an evaluation runs with the training scenario recorded in
the model's sidecar (its preset name plus overrides) field by field, and names every
difference: a changed fault model, formation, follower count, leader path or episode
length, not only a changed scenario name. The differences are written into the result
(``training_config_differences``) and raised as a :class:`TrainingConfigWarning`.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

from formation_env.config import EnvConfig

IGNORED_FIELDS = ("name", "description", "random_per_seed")
IGNORED_PREFIXES = ("reward.",)
"""Fields whose difference says nothing about what the policy meets: the scenario's label
and the shaped reward (an evaluation reports no reward; the policy's observations and the
dynamics do not depend on it)."""


class TrainingConfigWarning(UserWarning):
    """An evaluation runs a model on a scenario other than its training scenario."""


def flat_config(config: EnvConfig) -> dict[str, Any]:
    """Every leaf field of ``config`` by dotted name (``"faults.kind"``), tuples as lists."""
    out: dict[str, Any] = {}

    def walk(value: Any, prefix: str) -> None:
        if isinstance(value, Mapping):
            for key, sub in value.items():
                walk(sub, f"{prefix}{key}.")
        else:
            out[prefix[:-1]] = list(value) if isinstance(value, tuple) else value

    walk(config.to_dict(), "")
    return out


def config_differences(trained: EnvConfig, evaluated: EnvConfig) -> dict[str, list[Any]]:
    """``{dotted field: [training value, evaluated value]}`` for every field that differs
    (sorted by name; :data:`IGNORED_FIELDS` and :data:`IGNORED_PREFIXES` left out)."""
    a, b = flat_config(trained), flat_config(evaluated)
    return {
        k: [a.get(k), b.get(k)]
        for k in sorted(set(a) | set(b))
        if k not in IGNORED_FIELDS and not k.startswith(IGNORED_PREFIXES) and a.get(k) != b.get(k)
    }


def describe(differences: Mapping[str, list[Any]], label: str, limit: int = 8) -> str:
    """One line naming the differing fields (the first ``limit`` with their values)."""
    items = [f"{k} {v[0]!r} -> {v[1]!r}" for k, v in differences.items()]
    more = f" and {len(items) - limit} more" if len(items) > limit else ""
    return (
        f"{label}: evaluated on a scenario that differs from its training scenario in "
        f"{len(items)} field(s): {'; '.join(items[:limit])}{more}"
    )


def warn_differences(
    trained: EnvConfig | None, evaluated: EnvConfig, label: str
) -> dict[str, list[Any]]:
    """The differences (empty without a recorded training scenario), warned about once
    as a :class:`TrainingConfigWarning` when there are any."""
    if trained is None:
        return {}
    diff = config_differences(trained, evaluated)
    if diff:
        warnings.warn(describe(diff, label), TrainingConfigWarning, stacklevel=3)
    return diff


__all__ = [
    "IGNORED_FIELDS",
    "IGNORED_PREFIXES",
    "TrainingConfigWarning",
    "config_differences",
    "describe",
    "flat_config",
    "warn_differences",
]
