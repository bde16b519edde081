"""Where a result came from: the git commit of the code that produced it.

Every results file, run record and benchmark report names the commit; this module is the
one place that asks git. Outside a git checkout (an installed wheel) the commit is None.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

_HERE = Path(__file__).resolve().parent


def _git(args: list[str], where: str | Path | None, timeout: float
         ) -> subprocess.CompletedProcess[str] | None:
    """``git ARGS`` run in ``where`` (this package by default); None when git cannot run."""
    try:
        return subprocess.run(["git", *args], cwd=Path(where) if where is not None else _HERE,
                              capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.SubprocessError):
        return None


def git_head(where: str | Path | None = None, timeout: float = 10) -> str | None:
    """The commit checked out (HEAD) in the checkout holding ``where``; None outside one."""
    out = _git(["rev-parse", "HEAD"], where, timeout)
    if out is None or out.returncode != 0:
        return None
    return out.stdout.strip() or None


def git_dirty(where: str | Path | None = None, untracked: bool = True,
              timeout: float = 10) -> bool | None:
    """True when the checkout holding ``where`` differs from HEAD: a tracked file changed,
    or (``untracked``) a file git does not track yet; False outside a checkout; None when
    git cannot run."""
    args = ["status", "--porcelain"] + ([] if untracked else ["--untracked-files=no"])
    out = _git(args, where, timeout)
    return None if out is None else out.stdout.strip() != ""


def git_commit(path: str | Path | None = None) -> str | None:
    """HEAD of the git checkout holding ``path`` (this package by default), with
    ``-dirty`` when tracked files are modified; None outside a checkout."""
    head = git_head(path)
    if head is None:
        return None
    return head + ("-dirty" if git_dirty(path, untracked=False) else "")


__all__ = ["git_commit", "git_dirty", "git_head"]
