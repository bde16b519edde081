"""Results are written atomically: a failed write leaves the previous file and no stray
temporary file, and the error names the file."""

from __future__ import annotations

import json
import os

import pytest

from training.common import jsonio


def test_a_failed_write_keeps_the_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "res.json"
    jsonio.write_json({"a": 1}, path)
    real_replace = os.replace

    def full_disk(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OSError, match="cannot write .*res.json"):
        jsonio.write_json({"a": 2}, path)
    monkeypatch.setattr(os, "replace", real_replace)
    assert json.loads(path.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.json"]
    jsonio.dump_json({"b": float("nan")}, path)
    assert "NaN" in path.read_text()
