"""Sphinx configuration of the API reference (build: see docs/api/README.md)."""

from __future__ import annotations

import sys
from pathlib import Path

# Document the source tree this file belongs to (not an installed copy elsewhere).
ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import formation_env  # noqa: E402

project = "formation_env"
author = "formation_env developers"
copyright = "formation_env developers"
release = formation_env.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]

# The optional extras' libraries are mocked, so the reference builds with the core
# dependencies and Sphinx alone (the docs extra).
autodoc_mock_imports = [
    "benchmarl",
    "ray",
    "stable_baselines3",
    "tensorboard",
    "tensordict",
    "torch",
    "torchrl",
]
# ``members`` (and ``show-inheritance``, on the classes with a base other than object) are
# given in each directive: a default ``members`` of True would override their lists.
autodoc_member_order = "bysource"
# A member's docstring is its own: the docstrings of the base classes (Gymnasium's,
# PettingZoo's, SB3's) describe their APIs, not these classes (the env classes' methods
# without one are listed by signature, :undoc-members:).
autodoc_inherit_docstrings = False
autodoc_typehints = "signature"
autoclass_content = "both"

napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "alabaster"
html_title = f"formation_env {release} API reference"
exclude_patterns = ["_build"]


# This project's attribute docstrings are prose; napoleon would read a first line
# "some words: more words" as "type: description". They skip napoleon: their lines are
# kept before it runs and put back after.
_ATTRIBUTES = ("attribute", "data", "property")
_KEPT: dict[str, list[str]] = {}


def _keep_attribute_docstring(app, what, name, obj, options, lines):
    if what in _ATTRIBUTES:
        _KEPT[name] = list(lines)


def _restore_attribute_docstring(app, what, name, obj, options, lines):
    if what in _ATTRIBUTES and name in _KEPT:
        lines[:] = _KEPT.pop(name)


def setup(app):
    # napoleon listens at the default priority, 500
    app.connect("autodoc-process-docstring", _keep_attribute_docstring, priority=400)
    app.connect("autodoc-process-docstring", _restore_attribute_docstring, priority=600)
