"""JSON files of the training package: plain data, strict or as Python writes it.

- :func:`jsonable`: numpy -> Python, tuples -> lists, non-finite floats -> None (JSON
  null), paths -> strings; the form of every results document.
- :func:`write_json`: a strict JSON file of :func:`jsonable` data (no NaN, parent folders
  made), for results documents.
- :func:`dump_json`: ``json.dumps(data, indent=...)`` plus a newline, for run records,
  sidecars and benchmark results written as they are.
- :func:`finite_or_none`: a float, or None where the value is not a finite number.
- :func:`plain`: a ``json.dumps`` fallback for numpy scalars and arrays.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """Plain JSON data: numpy -> Python, tuples -> lists, non-finite floats -> None."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_text_atomic(path: str | Path, text: str) -> Path:
    """``text`` into ``path`` through a temporary file beside it, renamed into place: a
    reader never sees a half-written file, and a full disk or a kill leaves the previous
    file (if any) intact. An OSError names the file
    (:func:`training.common.atomic.write_atomic`)."""
    from training.common.atomic import write_atomic

    data = text.encode("utf-8")
    return write_atomic(path, lambda fh: fh.write(data))


def write_json(doc: Mapping[str, Any], path: str | Path) -> Path:
    """``doc`` as strict JSON (non-finite numbers -> null), indented, into ``path``
    (parent folders created; written atomically, :func:`write_text_atomic`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(path, json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")


def dump_json(
    data: Any, path: str | Path, indent: int = 2, default: Callable[[Any], Any] | None = None
) -> Path:
    """``json.dumps(data, indent=indent, default=default)`` and a newline into ``path``
    (Python's JSON: NaN and Infinity are written as such; written atomically)."""
    return write_text_atomic(path, json.dumps(data, indent=indent, default=default) + "\n")


def finite_or_none(x: Any) -> float | None:
    """``float(x)`` when it is a finite number, else None."""
    if x is None:
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def plain(obj: Any) -> Any:
    """``json.dumps`` fallback: numpy scalars and arrays -> Python (non-finite floats kept)."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


__all__ = ["dump_json", "finite_or_none", "jsonable", "plain", "write_json", "write_text_atomic"]
