"""Where a result came from: the git commit of the code that produced it.

Every results file, run record and benchmark report names the commit; this module is the
one place that asks git. Outside a git checkout (an installed wheel) the commit is None.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

_HERE = Path(__file__).resolve().parent


def _git(
    args: list[str], where: str | Path | None, timeout: float
) -> subprocess.CompletedProcess[str] | None:
    """``git ARGS`` run in ``where`` (this package by default); None when git cannot run."""
    try:
        return subprocess.run(
            ["git", *args],
            cwd=Path(where) if where is not None else _HERE,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except (OSError, subprocess.SubprocessError):
        return None


def git_head(where: str | Path | None = None, timeout: float = 10) -> str | None:
    """The commit checked out (HEAD) in the checkout holding ``where``; None outside one."""
    out = _git(["rev-parse", "HEAD"], where, timeout)
    if out is None or out.returncode != 0:
        return None
    return out.stdout.strip() or None


def git_dirty(
    where: str | Path | None = None, untracked: bool = True, timeout: float = 10
) -> bool | None:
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


class DirtyTreeError(RuntimeError):
    """Published results were asked for from a checkout with uncommitted changes."""


def require_clean_tree(
    what: str, allow_dirty: bool = False, where: str | Path | None = None
) -> str | None:
    """The commit that ``what`` (e.g. "the suite's tables") will be published from.

    Published results come from committed code only: in a git checkout with a modified
    tracked file or an untracked one, this raises :class:`DirtyTreeError` with one line
    saying so, unless ``allow_dirty`` (then the commit carries ``-dirty``, which reports
    print in bold). Outside a checkout (an installed wheel) it returns None: the version
    installed is the provenance there."""
    head = git_head(where)
    if head is None:
        return None
    dirty = git_dirty(where, untracked=True)
    if dirty and not allow_dirty:
        raise DirtyTreeError(
            f"refusing to write {what} from a checkout with uncommitted "
            "changes (see git status): commit them first, or pass "
            "--allow-dirty to write results marked '-dirty'"
        )
    return head + ("-dirty" if dirty else "")


__all__ = ["DirtyTreeError", "git_commit", "git_dirty", "git_head", "require_clean_tree"]
