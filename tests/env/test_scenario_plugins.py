"""A scenario of another installed package, or one registered at run time, works everywhere
a built-in preset name does.

The plug-in is real, as in tests/env/test_controller_plugins.py: a package
``formation_scenes_demo`` and its ``*.dist-info`` folder with an ``entry_points.txt``
declaring ``[formation_env.scenarios] demo-scene = formation_scenes_demo:demo_scene``,
written to a temporary folder put on ``sys.path`` (or ``PYTHONPATH`` of a subprocess), so
``importlib.metadata`` finds it as it finds an installed package. This is the recipe "Add a
scenario from your own package" of docs/architecture.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import formation_env
from formation_env import scenario_registry
from formation_env.presets import load_config, resolve

ROOT = Path(__file__).resolve().parents[2]
NAME = "demo-scene"
DIST = "formation-scenes-demo"

PLUGIN = textwrap.dedent('''
    """Demo scenarios for formation_env (tests/env/test_scenario_plugins.py)."""

    from formation_env import get_preset
    from formation_env.presets import chain


    def demo_scene():
        """Two followers in a chain, no faults, 4 s: the demo plug-in scenario.

        (Only the first paragraph is the one-line description.)
        """
        return get_preset("no-faults").replace(formation=chain(2), **{"sim.duration": 4.0})


    def raises():
        raise RuntimeError("boom inside the plug-in")


    def not_config():
        return {"sim": {"duration": 4.0}}


    def invalid():
        return get_preset("default", **{"sim.duration": -1.0})


    NOT_CALLABLE = 3
''')


def _dist(folder: Path, dist: str, entry_points: str) -> None:
    info = folder / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)


def write_plugin(folder: Path) -> Path:
    """The package and its distribution metadata, as pip would install them."""
    (folder / "formation_scenes_demo").mkdir(parents=True)
    (folder / "formation_scenes_demo" / "__init__.py").write_text(PLUGIN)
    _dist(folder, DIST, f"[formation_env.scenarios]\n{NAME} = formation_scenes_demo:demo_scene\n")
    return folder


BROKEN = {
    "demo-missing": "formation_scenes_missing:scene",  # the module does not exist
    "demo-raises": "formation_scenes_demo:raises",  # the factory raises
    "demo-not-config": "formation_scenes_demo:not_config",  # returns a dict
    "demo-invalid": "formation_scenes_demo:invalid",  # EnvConfig validation fails
    "demo-not-callable": "formation_scenes_demo:NOT_CALLABLE",
}


def write_broken(folder: Path) -> Path:
    """A distribution whose entry points are broken in every way (and one that is not
    ``module:function``, skipped with a warning when the entry points are read)."""
    lines = "".join(f"{k} = {v}\n" for k, v in BROKEN.items())
    _dist(
        folder,
        "formation-scenes-broken",
        f"[formation_env.scenarios]\ndemo-bad = no_colon_here\n{lines}",
    )
    return folder


def write_clashing(folder: Path) -> Path:
    """Two distributions: one declares the built-in ``default``, one ``demo-scene`` again."""
    _dist(
        folder,
        "formation-scenes-clash",
        "[formation_env.scenarios]\ndefault = formation_scenes_demo:demo_scene\n",
    )
    _dist(
        folder,
        "formation-scenes-again",
        f"[formation_env.scenarios]\n{NAME} = formation_scenes_demo:raises\n",
    )
    return folder


def _use(*folders: Path) -> Iterator[None]:
    before = set(scenario_registry.scenario_names())  # the entry points read again below
    sys.path[:0] = [str(f) for f in folders]
    scenario_registry.refresh()
    try:
        yield
    finally:
        for name in set(scenario_registry.scenario_names()) - before:
            try:
                scenario_registry.unregister(name)
            except ValueError:
                pass  # an entry point's
        for f in folders:
            sys.path.remove(str(f))
        for mod in [m for m in sys.modules if m.startswith("formation_scenes_")]:
            del sys.modules[mod]
        scenario_registry.refresh()


@pytest.fixture
def plugin(tmp_path: Path) -> Iterator[None]:
    """The demo plug-in on sys.path, the registry reading entry points afresh."""
    yield from _use(write_plugin(tmp_path / "site"))


@pytest.fixture
def broken(tmp_path: Path) -> Iterator[None]:
    """The demo plug-in next to a distribution of broken entry points."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # demo-bad: tested below
        yield from _use(write_plugin(tmp_path / "site"), write_broken(tmp_path / "broken"))


@pytest.fixture
def only_broken(tmp_path: Path) -> Iterator[None]:
    """The broken distribution alone (its warnings left to the test)."""
    yield from _use(write_broken(tmp_path / "broken"))


@pytest.fixture
def clashing(tmp_path: Path) -> Iterator[None]:
    """The demo plug-in next to distributions declaring ``default`` and ``demo-scene``."""
    yield from _use(write_plugin(tmp_path / "site"), write_clashing(tmp_path / "clash"))


@pytest.fixture
def registered() -> Iterator[None]:
    """Scenarios registered in the test are forgotten after it."""
    yield from _use()


def _run(args: list[str], *paths: Path) -> subprocess.CompletedProcess[str]:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(
            [*map(str, paths), str(ROOT), os.environ.get("PYTHONPATH", "")]
        ).rstrip(os.pathsep),
    }
    return subprocess.run(
        [sys.executable, *args], capture_output=True, text=True, cwd=ROOT, env=env, timeout=600
    )


# ------------------------------------------------------------------ end to end, a subprocess
def test_formation_eval_runs_a_plugin_scenario_end_to_end(tmp_path: Path) -> None:
    """The recipe: ``formation eval --scenario demo-scene`` in a fresh interpreter that finds
    the scenario only through its entry point, next to broken entry points."""
    site, bad = write_plugin(tmp_path / "site"), write_broken(tmp_path / "broken")
    out = tmp_path / "eval.json"
    res = _run(
        [
            "-m",
            "training.cli",
            "eval",
            "--scenario",
            NAME,
            "--policy",
            "ppc",
            "--episodes",
            "1",
            "--set",
            "sim.duration=1.0",
            "--no-progress",
            "--json",
            str(out),
        ],
        site,
        bad,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"scenario {NAME}" in res.stdout
    (result,) = json.loads(out.read_text())["results"]
    assert result["scenario"] == NAME and result["policy"] == "ppc"
    assert result["episodes"] == 1
    assert "demo-bad" in res.stderr and "formation-scenes-broken" in res.stderr


# ------------------------------------------------------------------ every layer, in process
def test_the_registry_lists_and_describes_the_plugin(plugin: None, capsys) -> None:
    names = scenario_registry.scenario_names()
    builtins = tuple(formation_env.list_presets())
    assert names[: len(builtins)] == builtins and NAME in names  # built-ins first
    row = scenario_registry.spec(NAME)
    assert row.factory == "formation_scenes_demo:demo_scene"  # a string until used
    assert row.source == f"entry point of {DIST}" and row.distribution == DIST
    described = scenario_registry.describe(NAME)
    assert described.description == (
        "Two followers in a chain, no faults, 4 s: the demo plug-in scenario."
    )
    assert formation_env.list_scenarios()[NAME] == described.description
    assert NAME not in formation_env.list_presets()  # the built-in presets only
    from training import cli

    assert cli.main(["scenarios"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith(NAME))
    assert "the demo plug-in scenario" in line and f"[entry point of {DIST}]" in line


def test_every_constructor_takes_the_plugin_name(plugin: None, tmp_path: Path) -> None:
    cfg = formation_env.get_preset(NAME)
    assert cfg.name == NAME and cfg.num_followers == 2 and cfg.sim.duration == 4.0
    assert cfg.faults.kind == "none"
    assert formation_env.get_preset(NAME, **{"sim.duration": 1.0}).sim.duration == 1.0
    assert resolve(NAME) == cfg

    env = formation_env.make(NAME, api="parallel", **{"sim.duration": 1.0})
    obs, infos = env.reset(seed=0)
    assert env.agents == ["follower_0", "follower_1"]
    obs, rew, term, trunc, infos = env.step(
        {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    )
    assert set(rew) == {"follower_0", "follower_1"}
    assert all(np.isfinite(infos[a]["distance_error"]) for a in env.agents)
    env.close()
    par = formation_env.parallel_env(NAME, **{"sim.duration": 1.0})
    assert par.config.name == NAME
    par.close()
    gym = gymnasium.make(
        "formation_env:FormationTracking-v0", scenario=NAME, **{"sim.duration": 1.0}
    )
    gym.reset(seed=0)
    assert gym.unwrapped.config.num_followers == 2
    gym.close()

    # a scenario file's base
    path = tmp_path / "mine.yaml"
    path.write_text(f"preset: {NAME}\nsim: {{duration: 2.0}}\n")
    from_file = load_config(path)
    assert from_file.num_followers == 2 and from_file.sim.duration == 2.0

    # a training run config's env.scenario (training needs the train extra)
    pytest.importorskip("stable_baselines3")
    from training.common import errors
    from training.learning.ppo import resolve_run_config

    errors.check_run_scenario(resolve_run_config({"env": {"scenario": NAME}}), "run.yaml")


def test_register_scenario_in_code(registered: None, tmp_path: Path) -> None:
    def mine():
        """Mine: obstacles, 5 s."""
        return formation_env.get_preset("obstacles", **{"sim.duration": 5.0})

    formation_env.register_scenario("mine", mine)
    cfg = formation_env.get_preset("mine")
    assert cfg.name == "mine" and cfg.sim.duration == 5.0
    assert scenario_registry.describe("mine").description == "Mine: obstacles, 5 s."
    assert scenario_registry.spec("mine").source == f"registered by {__name__}"

    fixed = formation_env.get_preset("no-faults").replace(description="")
    formation_env.register_scenario("fixed", fixed, description="a fixed config")
    assert formation_env.get_preset("fixed").description == "a fixed config"
    assert formation_env.list_scenarios()["fixed"] == "a fixed config"

    path = tmp_path / "scene.json"  # read when used: its base may be registered later
    path.write_text(json.dumps({"preset": "later", "sim": {"duration": 3.0}}))
    formation_env.register_scenario("from-file", str(path))
    formation_env.register_scenario("later", lambda: formation_env.get_preset("chain-4"))
    from_file = formation_env.make("from-file", api="gymnasium").unwrapped.config
    assert from_file.name == "from-file" and from_file.num_followers == 4
    assert from_file.sim.duration == 3.0

    # a name is declared once
    with pytest.raises(
        ValueError,
        match="'default' is already declared by the built-in "
        "preset of formation_env; register_scenario in",
    ):
        formation_env.register_scenario("default", mine)
    with pytest.raises(
        ValueError,
        match=f"'mine' is already declared by register_scenario in {__name__}.*override=True",
    ):
        formation_env.register_scenario("mine", fixed)
    formation_env.register_scenario("mine", fixed, exist_ok=True)
    assert formation_env.get_preset("mine").sim.duration == 5.0
    formation_env.register_scenario("mine", fixed, override=True)
    assert formation_env.get_preset("mine").faults.kind == "none"

    # bad arguments and bad results
    for bad, match in (
        (3, "factory must be a callable"),
        ("scene.txt", "must end in .yaml"),
        (tmp_path / "none.yaml", "no scenario file"),
    ):
        with pytest.raises(ValueError, match=match):
            formation_env.register_scenario("bad", bad)
    (tmp_path / "loop.yaml").write_text("preset: loop\n")
    formation_env.register_scenario("loop", tmp_path / "loop.yaml")
    with pytest.raises(ValueError, match=r"in terms of itself \(loop -> loop\)"):
        formation_env.get_preset("loop")
    formation_env.register_scenario("dict", lambda: {"sim": {}})
    with pytest.raises(ValueError, match="'dict' .*value of type dict, not an EnvConfig"):
        formation_env.make("dict", api="parallel")


def test_a_registered_name_clashing_with_an_entry_point(plugin: None, registered: None) -> None:
    with pytest.raises(ValueError) as info:
        formation_env.register_scenario(NAME, lambda: formation_env.get_preset("default"))
    text = str(info.value)
    assert (
        f"entry point {NAME} = 'formation_scenes_demo:demo_scene' of distribution '{DIST}'" in text
        and f"register_scenario in {__name__}" in text
    )
    # the package registering its own entry point's factory at import is no clash
    from formation_scenes_demo import demo_scene

    formation_env.register_scenario(NAME, demo_scene)
    try:
        assert scenario_registry.spec(NAME).source == f"registered by {__name__}"
        assert formation_env.get_preset(NAME).num_followers == 2
    finally:
        scenario_registry.unregister(NAME)


def test_broken_entry_points_fail_when_used_naming_them(broken: None, capsys) -> None:
    names = scenario_registry.scenario_names()
    assert "demo-bad" not in names and set(BROKEN) <= set(names)
    for name, target in BROKEN.items():
        with pytest.raises(ValueError) as info:
            formation_env.get_preset(name)
        text = str(info.value)
        assert f"entry point {name} = {target!r}" in text, text
        assert "of distribution 'formation-scenes-broken'" in text
        assert "\n" not in text
    with pytest.raises(ValueError, match="formation_scenes_missing"):
        formation_env.make("demo-missing", api="parallel")
    with pytest.raises(ValueError, match="RuntimeError: boom inside the plug-in"):
        resolve("demo-raises")
    with pytest.raises(ValueError, match="sim.duration"):
        formation_env.get_preset("demo-invalid")
    # listing warns and says so; the other scenarios are unaffected
    with pytest.warns(RuntimeWarning, match="demo-raises"):
        rows = {r.name: r for r in scenario_registry.scenarios()}
    assert rows["demo-raises"].description == "(cannot be built; see the warning)"
    assert rows[NAME].description.startswith("Two followers")
    assert formation_env.get_preset(NAME).num_followers == 2
    assert formation_env.get_preset("obstacles").name == "obstacles"
    from training import cli

    assert cli.main(["eval", "--scenario", "demo-raises", "--policy", "ppc"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "demo-raises" in err and "formation-scenes-broken" in err


def test_an_entry_point_not_module_function_is_skipped_with_a_warning(only_broken: None) -> None:
    with pytest.warns(RuntimeWarning) as record:
        names = scenario_registry.scenario_names()
    text = " | ".join(str(w.message) for w in record)
    assert "'demo-bad'" in text and "formation-scenes-broken" in text
    assert "formation_env.scenarios" in text and "demo-bad" not in names
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # read once, cached: no second warning
        scenario_registry.scenario_names()


def test_entry_point_clashes_are_errors_naming_both(clashing: None) -> None:
    with pytest.warns(RuntimeWarning) as record:
        scenario_registry.scenario_names()
    assert any(
        "'default'" in str(w.message) and "formation-scenes-clash" in str(w.message) for w in record
    )
    with pytest.raises(ValueError) as info:
        formation_env.get_preset("default")
    text = str(info.value)
    assert "the built-in preset of formation_env" in text
    assert "of distribution 'formation-scenes-clash'" in text
    with pytest.raises(ValueError) as info:
        formation_env.make(NAME, api="parallel")
    assert f"'{DIST}'" in str(info.value) and "'formation-scenes-again'" in str(info.value)
    assert formation_env.get_preset("obstacles").name == "obstacles"  # the others work
    with pytest.warns(RuntimeWarning):
        rows = {r.name: r for r in scenario_registry.scenarios()}
    assert "declared more than once" in rows["default"].description


def test_refresh_reads_the_entry_points_again(tmp_path: Path) -> None:
    site = str(write_plugin(tmp_path / "site"))
    assert NAME not in scenario_registry.scenario_names()
    sys.path.insert(0, site)
    try:
        assert NAME not in scenario_registry.scenario_names()  # cached
        scenario_registry.refresh()
        assert formation_env.get_preset(NAME).name == NAME
    finally:
        sys.path.remove(site)
        sys.modules.pop("formation_scenes_demo", None)
        scenario_registry.refresh()
    assert NAME not in scenario_registry.scenario_names()


def test_an_unknown_name_lists_the_registered_ones(plugin: None) -> None:
    for call in (
        lambda: formation_env.get_preset("no-such"),
        lambda: resolve("no-such"),
        lambda: formation_env.make("no-such", api="parallel"),
    ):
        with pytest.raises(ValueError) as info:
            call()
        text = str(info.value)
        assert text.startswith("scenario must be one of") and "'no-such'" in text
        assert NAME in text and "register_scenario" in text and "\n" not in text
