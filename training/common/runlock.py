"""The lock of a run folder: one ``formation train`` at a time writes into a folder.

:func:`acquire` takes an exclusive ``fcntl.flock`` on ``<folder>/.train.lock`` (the file
holds the process id of its holder, for the message) and keeps it until
:meth:`RunLock.release` or the end of the process. The operating system drops the lock
when its process ends in any way (even SIGKILL), so a lock file left by a dead process
does not block: only a live holder does. The file itself stays (deleting a lock file
another process may be opening would let two processes lock two different files).

Where ``fcntl`` does not exist (Windows) or the file system refuses locks, the run goes
on unlocked, with a warning.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from training.common.errors import UserError, warn

try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".train.lock"


class RunLock:
    """A held run-folder lock (``path``); :meth:`release` it, or let the process end."""

    def __init__(self, path: Path, fd: int | None) -> None:
        self.path, self._fd = path, fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the file drops the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _holder(fd: int) -> str:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (pid {text})" if text.isdigit() else ""


def acquire(folder: str | Path, option: str = "--out", prog: str = "formation train") -> RunLock:
    """Lock the run folder ``folder`` (it must exist) for this process; UserError naming
    ``option``, the folder and the holder's pid when a live process holds it."""
    folder = Path(folder)
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise UserError(
            f"{option}: cannot create the lock file {path} ({exc.strerror or exc})"
        ) from None
    if fcntl is None:  # pragma: no cover - not on POSIX
        os.close(fd)
        warn(prog, f"{folder} is not locked (no fcntl here): do not run two trainings in it")
        return RunLock(path, None)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        holder = _holder(fd)
        os.close(fd)
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise UserError(
                f"{option}: {folder} is in use by another live formation train"
                f"{holder}, which holds {path}; wait for it to end or choose "
                "another --out"
            ) from None
        warn(
            prog,
            f"{folder} is not locked ({path}: {exc.strerror or exc}): do not run "
            "two trainings in it",
        )
        return RunLock(path, None)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    return RunLock(path, fd)


__all__ = ["LOCK_NAME", "RunLock", "acquire"]
