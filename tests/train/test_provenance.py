"""training.common.provenance: published results only from a committed tree."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from training.common.provenance import DirtyTreeError, git_commit, require_clean_tree

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs the git command")


def _git(repo, *args):
    subprocess.run(
        ["git", *args],
        cwd=repo,
        check=True,
        capture_output=True,
        env={
            "GIT_AUTHOR_NAME": "t",
            "GIT_AUTHOR_EMAIL": "t@t",
            "GIT_COMMITTER_NAME": "t",
            "GIT_COMMITTER_EMAIL": "t@t",
            "HOME": str(repo),
            "PATH": "/usr/bin:/bin:/usr/local/bin",
        },
    )


def test_clean_dirty_and_untracked_trees(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    head = require_clean_tree("tables", where=tmp_path)
    assert head is not None and len(head) == 40 and not head.endswith("-dirty")
    (tmp_path / "a.txt").write_text("2")  # a modified tracked file
    with pytest.raises(DirtyTreeError, match="refusing to write tables"):
        require_clean_tree("tables", where=tmp_path)
    assert require_clean_tree("tables", allow_dirty=True, where=tmp_path) == head + "-dirty"
    assert git_commit(tmp_path) == head + "-dirty"
    _git(tmp_path, "commit", "-q", "-am", "two")
    (tmp_path / "new.txt").write_text("x")  # an untracked file counts too
    with pytest.raises(DirtyTreeError):
        require_clean_tree("tables", where=tmp_path)


def test_outside_a_checkout_there_is_no_commit(tmp_path):
    assert require_clean_tree("tables", where=tmp_path) is None
