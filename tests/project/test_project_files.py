"""CITATION.cff holds what CFF 1.2.0 requires (with the paper under ``references``),
CHANGELOG.md is in Keep a Changelog form with an Unreleased section, no test folder
shadows a package and no source file is over 600 lines."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import yaml

import formation_env

ROOT = Path(__file__).resolve().parents[2]
PAPER = (
    "Connectivity and Obstacle Avoidance Method for Formation Tracking with Uncertain "
    "Multiple Nonholonomic Mobile Robots with Unknown Faults"
)


def test_citation_file():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    for key in ("message", "title", "authors", "type", "version", "license"):
        assert cff.get(key), key
    assert cff["version"] == formation_env.__version__
    assert all("name" in a or "family-names" in a for a in cff["authors"])
    (paper,) = cff["references"]
    assert paper["type"] == "article" and " ".join(paper["title"].split()) == PAPER
    assert paper["authors"], "CFF requires authors for a reference"


def test_changelog():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert text.startswith("# Changelog\n")
    assert "keepachangelog.com" in text
    headings = re.findall(r"^## \[(.+?)\]", text, flags=re.M)
    assert headings[0] == "Unreleased"
    sections = re.findall(r"^### (\w+)", text, flags=re.M)
    assert set(sections) <= {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}
    assert {"Added", "Changed", "Fixed"} <= set(sections)
    assert not re.search(r"#\d+|issue ?\d+", text, flags=re.I), "no issue numbers"


def test_no_test_folder_shadows_a_package():
    """The tests' root is on ``sys.path``: a folder there named like a top-level package is a
    namespace package that an editable install's finder never gets to overrule, so
    ``import training`` would import the tests (``__file__`` None) instead of the source."""
    packages = ("formation_env", "baselines", "training")
    folders = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir()}
    assert not folders & set(packages), sorted(folders & set(packages))
    for name in packages:
        module = importlib.import_module(name)
        assert module.__file__ is not None and Path(module.__file__).name == "__init__.py", name


def test_no_source_file_is_over_600_lines():
    """The packages as installed (the tests may run outside the source tree) and the tests."""
    folders = [ROOT / "tests"]
    for name in ("formation_env", "baselines", "training"):
        folders.append(Path(importlib.import_module(name).__file__).parent)
    lengths = {p: len(p.read_text().splitlines()) for f in folders for p in f.rglob("*.py")}
    assert len(lengths) > 100
    assert {str(p): n for p, n in lengths.items() if n > 600} == {}
