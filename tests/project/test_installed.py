"""The installed distribution: the right ``baselines`` package (not the archived RL library
of the same import name), both packages side by side, and the ``formation`` entry point."""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path

import pytest

DIST = "formation-env"


def test_baselines_is_ours():
    import baselines

    assert callable(getattr(baselines, "make_controller", None))
    assert "ppc" in baselines.CONTROLLERS


def test_packages_live_side_by_side():
    """formation_env and baselines come from the same site-packages (installed wheel) or the
    same source tree (editable install), never from two different places."""
    import baselines
    import formation_env

    fe = Path(formation_env.__file__).resolve().parent
    bl = Path(baselines.__file__).resolve().parent
    assert fe.name == "formation_env" and bl.name == "baselines"
    assert fe.parent == bl.parent, (fe, bl)


def test_distribution_metadata():
    dist = md.distribution(DIST)
    import formation_env

    assert dist.version == formation_env.__version__
    where = str(getattr(dist, "_path", ""))
    files = [str(p) for p in (dist.files or [])]
    if not where.endswith(".dist-info") or any("__editable__" in f for f in files):
        pytest.skip(f"not an installed wheel ({where}): no file list to check")
    top = {f.replace("\\", "/").split("/")[0] for f in files}
    for pkg in ("formation_env", "baselines", "training"):
        assert pkg in top, top


def test_formation_console_script_declared():
    eps = [ep for ep in md.entry_points(group="console_scripts") if ep.name == "formation"]
    assert len(eps) == 1, eps
    ep = eps[0]
    assert ep.value == "training.cli:main"
    assert ep.dist is not None and ep.dist.metadata["Name"].lower().replace("_", "-") == DIST
    module, _, attr = ep.value.partition(":")
    assert module and attr


def test_gymnasium_registration_entry_points():
    import gymnasium

    import formation_env

    spec = gymnasium.spec(formation_env.ENV_ID)
    assert spec.entry_point == "formation_env.adapters.gymnasium_env:FormationTrackingEnv"
    assert spec.vector_entry_point == "formation_env.adapters.gymnasium_env:FormationVectorEnv"
