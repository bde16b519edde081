"""A controller of another installed package works everywhere a built-in name does.

The plug-in is real: a package ``formation_plugin_demo`` and its ``*.dist-info`` folder
with an ``entry_points.txt`` declaring ``[formation_env.controllers] demo-zero =
formation_plugin_demo:make``, written to a temporary folder put on ``sys.path`` (or
``PYTHONPATH`` of a subprocess), so ``importlib.metadata`` finds it as it finds an
installed package. Nothing monkeypatches a list of names: the registry reads the entry
point (formation_env/registry.py), and every layer asks the registry.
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

import numpy as np
import pytest

from formation_env import registry

ROOT = Path(__file__).resolve().parents[2]
NAME = "demo-zero"

PLUGIN = textwrap.dedent('''
    """A demo controller plug-in for formation_env (tests/env/test_controller_plugins.py)."""

    import numpy as np


    class DemoZero:
        """Constant wheel torque ``gain`` [N m] (zero by default), no funnels."""

        def __init__(self, context, gain=0.0):
            self.context, self.gain = context, float(gain)
            self.funnel_violation = np.zeros((0, 0), dtype=bool)

        def reset(self, mask, sensing):
            if self.funnel_violation.shape != sensing.distance.shape:
                self.funnel_violation = np.zeros(sensing.distance.shape, dtype=bool)
            self.funnel_violation[mask] = False

        def step(self, sensing, dt):
            return np.full(sensing.distance.shape + (2,), self.gain)


    def make(context, **overrides):
        """The demo plug-in: a constant wheel torque, zero by default."""
        unknown = sorted(set(overrides) - {"gain"})
        if unknown:
            raise ValueError(f"unknown demo-zero field(s) {unknown}; allowed: ['gain']")
        return DemoZero(context, **overrides)


    make.default_config = {"gain": 0.0}
''')


def write_plugin(folder: Path) -> Path:
    """The package and its distribution metadata, as pip would install them."""
    (folder / "formation_plugin_demo").mkdir(parents=True)
    (folder / "formation_plugin_demo" / "__init__.py").write_text(PLUGIN)
    info = folder / "formation_plugin_demo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: formation-plugin-demo\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(
        f"[formation_env.controllers]\n{NAME} = formation_plugin_demo:make\n"
    )
    return folder


def write_broken(folder: Path, mangled: bool = False) -> Path:
    """A distribution whose entry points are not ``module:function`` or name a module that
    does not exist; with ``mangled`` also one whose entry_points.txt cannot be parsed (not
    in a subprocess that steps the simulator: numba's own scan of every entry point fails
    on it, before the registry is asked)."""
    info = folder / "formation_plugin_broken-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: formation-plugin-broken\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(
        "[formation_env.controllers]\n"
        "demo-bad = no_colon_here\n"
        "demo-missing = formation_plugin_missing:make\n"
    )
    if not mangled:
        return folder
    info = folder / "formation_plugin_mangled-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: formation-plugin-mangled\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(
        "[formation_env.controllers]\na line without an equals sign\n"
    )
    return folder


def _use(folder: Path) -> Iterator[Path]:
    sys.path.insert(0, str(folder))
    registry.refresh()
    try:
        yield folder
    finally:
        sys.path.remove(str(folder))
        for mod in [m for m in sys.modules if m.startswith("formation_plugin_")]:
            del sys.modules[mod]
        registry.refresh()


@pytest.fixture
def plugin(tmp_path: Path) -> Iterator[Path]:
    """The demo plug-in on sys.path, the registry reading entry points afresh."""
    yield from _use(write_plugin(tmp_path / "site"))


@pytest.fixture
def broken(tmp_path: Path) -> Iterator[Path]:
    yield from _use(write_broken(tmp_path / "broken", mangled=True))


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
def test_formation_eval_runs_a_plugin_controller_end_to_end(tmp_path: Path) -> None:
    """``formation eval --policy demo-zero`` in a fresh interpreter that finds the plug-in
    only through its entry point, next to broken distributions that warn, not crash."""
    site = write_plugin(tmp_path / "site")
    bad = write_broken(tmp_path / "broken")
    out = tmp_path / "eval.json"
    res = _run(
        [
            "-m",
            "training.cli",
            "eval",
            "--policy",
            NAME,
            "--task",
            "default",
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
    assert NAME in res.stdout
    doc = json.loads(out.read_text())
    (result,) = doc["results"]
    assert result["policy"] == NAME and result["controller"] == NAME
    assert result["action_mode"] == "residual" and result["episodes"] == 1
    # the broken entry points are named on stderr, and did not stop the run
    assert "demo-bad" in res.stderr and "formation-plugin-broken" in res.stderr

    listing = _run(["-m", "training.cli", "controllers", "--defaults"], site)
    assert listing.returncode == 0, listing.stderr[-3000:]
    line = next(x for x in listing.stdout.splitlines() if x.startswith(NAME))
    assert "a constant wheel torque" in line and "formation-plugin-demo" in line
    assert '{"gain": 0.0}' in listing.stdout


# ------------------------------------------------------------------ every layer, in process
def test_the_registry_lists_and_describes_the_plugin(plugin: Path) -> None:
    import baselines  # noqa: F401  (as training does: its controllers are registered first)

    names = registry.controller_names()
    assert NAME in names and "ppc" in names
    assert names.index("ppc") < names.index(NAME)  # built-ins first, in their order
    row = registry.describe(NAME)
    assert row.description == "The demo plug-in: a constant wheel torque, zero by default."
    assert row.default_config == {"gain": 0.0}
    assert row.source == "entry point of formation-plugin-demo"
    assert row.factory == "formation_plugin_demo:make"  # a string until used
    assert NAME in {r.name for r in registry.controllers()}


def test_formation_sim_and_make_run_the_plugin(plugin: Path) -> None:
    import formation_env
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    sim = FormationSim(
        get_preset("default", **{"sim.duration": 1.0}), batch_size=2, controller=NAME
    )
    assert type(sim.controller).__name__ == "DemoZero"
    sim.reset(np.array([0, 1]))
    sim.step(np.zeros((2, sim.num_followers, 2)))
    env = formation_env.make("default", api="gymnasium", controller=NAME, **{"sim.duration": 1.0})
    env.reset(seed=0)
    env.close()


def test_evaluate_passes_controller_overrides_to_the_plugin(plugin: Path) -> None:
    from training.evaluation.evaluate import evaluate

    r = evaluate(
        NAME, "default", 1, 0, overrides={"sim.duration": 0.5}, controller_overrides={"gain": 0.0}
    )
    assert r["controller"] == NAME and r["controller_overrides"] == {"gain": 0.0}
    with pytest.raises(ValueError, match="unknown demo-zero field"):
        evaluate(
            NAME,
            "default",
            1,
            0,
            overrides={"sim.duration": 0.5},
            controller_overrides={"gian": 1.0},
        )


def test_every_list_of_names_holds_the_plugin(plugin: Path, tmp_path: Path, capsys) -> None:
    pytest.importorskip("stable_baselines3")  # training's run configs
    from training.common import errors
    from training.evaluation.policies import POLICY_NAMES, policy_names, reference_policies
    from training.learning.ppo import resolve_run_config
    from training.suite.ladder import load_ladder
    from training.sweeps.sweep_config import cell_spec, sweep_config_from_dict

    assert NAME in reference_policies() and NAME in policy_names() and NAME in POLICY_NAMES
    # a sweep file naming it is valid, and its cells hash the plug-in's source
    sweep = sweep_config_from_dict(
        {
            "name": "t",
            "grid": {"policies": [NAME, "ppc"], "scenarios": ["default"], "seed": 0, "episodes": 1},
        }
    )
    cells = {c.policy: c for c in sweep.cells}
    assert set(cells) == {NAME, "ppc"}
    assert isinstance(cell_spec(cells[NAME])["policy_sha256"], str)
    assert cell_spec(cells["ppc"])["policy_sha256"] is None  # the code fingerprint has it
    # a run config's env.controller
    cfg = resolve_run_config({"env": {"controller": NAME}})
    errors.check_run_scenario(cfg, "run.yaml")
    # the suite's ladder matches controller names by pattern
    ladder = tmp_path / "ladder.yaml"
    ladder.write_text('tasks: [default]\ncontrollers: ["ppc", "demo-*"]\n')
    assert load_ladder(ladder)["controllers"] == ["ppc", NAME]
    # the help of formation eval
    from training.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["eval", "--help"])
    assert NAME in " ".join(capsys.readouterr().out.split())


def test_an_unknown_name_is_one_line_listing_the_plugin(plugin: Path, capsys) -> None:
    pytest.importorskip("stable_baselines3")  # the training CLI
    from formation_env.adapters.common import check_controller
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset
    from training import cli
    from training.common import errors
    from training.learning.ppo import resolve_run_config

    for call in (
        lambda: FormationSim(get_preset("default"), controller="no-such"),
        lambda: check_controller("no-such"),
    ):
        with pytest.raises(ValueError) as info:
            call()
        assert "'no-such'" in str(info.value) and NAME in str(info.value)
        assert "\n" not in str(info.value)
    assert cli.main(["eval", "--policy", "no-such", "--task", "default", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no-such" in err and NAME in err
    with pytest.raises(
        errors.UserError,
        match=f"env.controller: unknown controller 'no-such'; registered: .*{NAME}",
    ):
        errors.check_run_scenario(
            resolve_run_config({"env": {"controller": "no-such"}}), "run.yaml"
        )
    from training.sweeps.sweep_config import sweep_config_from_dict

    with pytest.raises(ValueError, match=NAME):
        sweep_config_from_dict(
            {
                "name": "t",
                "grid": {
                    "policies": ["no-such"],
                    "scenarios": ["default"],
                    "seed": 0,
                    "episodes": 1,
                },
            }
        )


def test_broken_entry_points_warn_naming_them(broken: Path) -> None:
    with pytest.warns(RuntimeWarning) as record:
        names = registry.controller_names()
    text = " | ".join(str(w.message) for w in record)
    assert "'demo-bad'" in text and "formation-plugin-broken" in text
    assert "formation-plugin-mangled" in text  # its entry_points.txt cannot be parsed
    assert "demo-bad" not in names and "ppc" in names
    assert "demo-missing" in names  # its module is imported only when it is used
    with pytest.warns(RuntimeWarning, match="demo-missing"):
        row = registry.describe("demo-missing")
    assert "cannot be loaded" in row.description
    with pytest.raises(ValueError, match="controller 'demo-missing'.*formation_plugin_missing"):
        registry.make_controller("demo-missing", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # read once: no second warning
        registry.controller_names()
