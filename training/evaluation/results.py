"""Results documents and recorded episodes on disk.

- :func:`results_document`: the file ``formation eval`` writes: the results of every
  policy (without their recordings), the package version, the git commit, the full
  scenario config and the command, as strict JSON data.
- :func:`save_record` / :func:`load_record`: one recorded episode as ``.npz`` (arrays and
  scalars, read back without pickles).
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.config import EnvConfig, to_dict
from training.common.jsonio import jsonable
from training.common.provenance import git_commit


def results_document(
    results: Sequence[Mapping[str, Any]], config: EnvConfig, command: str | None = None
) -> dict[str, Any]:
    """The results file: ``{"results", "version", "git_commit", "config", "command"}``
    (``record`` entries dropped; numbers made JSON-safe, non-finite -> null)."""
    from formation_env import __version__

    clean = [{k: v for k, v in r.items() if k != "record"} for r in results]
    doc = {
        "results": clean,
        "version": __version__,
        "git_commit": git_commit(),
        "config": to_dict(config),
        "command": command
        if command is not None
        else shlex.join([os.path.basename(sys.argv[0]), *sys.argv[1:]]),
    }
    return jsonable(doc)


def save_record(record: Mapping[str, Any], path: str | Path) -> Path:
    """Write a recorded episode to ``.npz`` (arrays and scalars)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in record.items()}
    np.savez_compressed(path, **arrays)
    return path


def load_record(path: str | Path) -> dict[str, Any]:
    """A recorded episode written by :func:`save_record` (scalars as Python values)."""
    with np.load(path, allow_pickle=False) as data:
        return {k: (data[k].item() if data[k].ndim == 0 else data[k]) for k in data.files}


__all__ = ["load_record", "results_document", "save_record"]
