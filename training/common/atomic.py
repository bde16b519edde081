"""Files written atomically: into a temporary file beside the target, flushed to disk,
then renamed into place (``os.replace``).

A reader never sees a half-written file; a full disk, an exception or a signal in the
middle of the write leaves the previous file (if any) as it was and no temporary file
behind (the temporary file is ``.<name>.<pid>.tmp``: hidden, and matched by no pattern of
the files it stands for, e.g. ``*.zip``).

- :func:`write_atomic`: ``write(fh)`` into a binary file handle, then renamed.
- :func:`save_model`: a stable-baselines3 model's ``save`` (its zip) through
  :func:`write_atomic`.

An ``OSError`` names the target file (``cannot write <path>: <reason>``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any


def temporary_path(path: str | Path) -> Path:
    """The temporary file :func:`write_atomic` writes ``path`` through."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write(fh)`` on a binary file beside ``path``, flush it to disk and rename it
    to ``path``. Whatever goes wrong (an OSError, another exception, KeyboardInterrupt),
    the temporary file is removed and ``path`` is left as it was; an OSError is re-raised
    naming ``path``."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        reason = exc.strerror or str(exc) or type(exc).__name__
        raise OSError(exc.errno, f"cannot write {path}: {reason}") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def save_model(model: Any, path: str | Path, exclude: Sequence[str] | None = None) -> Path:
    """``model.save`` (stable-baselines3: a zip of weights, optimiser and counters) into
    ``path`` atomically (:func:`write_atomic`). ``path`` is used as given (SB3 itself would
    append ``.zip`` to a name without a suffix)."""
    return write_atomic(
        path, lambda fh: model.save(fh, exclude=None if exclude is None else list(exclude))
    )


__all__ = ["save_model", "temporary_path", "write_atomic"]
