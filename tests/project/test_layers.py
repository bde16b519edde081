"""The layers: the simulator works without the controller and training packages, and finds
controllers only through its registry."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from formation_env import registry


def blocked(*packages: str) -> str:
    """Code that makes every import of ``packages`` (and their submodules) fail."""
    return textwrap.dedent(f"""
        import importlib.abc, sys

        class Blocker(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {packages!r}:
                    raise ModuleNotFoundError(f"{{name}} is blocked in this test", name=name)
                return None

        sys.meta_path.insert(0, Blocker())
    """)


BLOCKED = blocked("baselines", "training")


def test_simulator_runs_without_baselines_and_training() -> None:
    """formation_env imported and stepped with a controller passed as an object, while any
    import of baselines or training fails; a controller name then fails with a message."""
    code = BLOCKED + textwrap.dedent("""
        import numpy as np
        import formation_env

        class Hold:
            def __init__(self):
                self.funnel_violation = np.zeros((1, 3), bool)
            def reset(self, mask, sensing):
                pass
            def step(self, sensing, dt):
                e = sensing.distance - sensing.desired_distance
                return np.stack([10 * e + 8, 10 * e + 8], axis=-1)

        env = formation_env.parallel_env("obstacles", controller=Hold(),
                                         **{"sim.duration": 1.0})
        obs, infos = env.reset(seed=0)
        for _ in range(5):
            obs, rew, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
        assert abs(infos["follower_0"]["inner_torque"]).max() > 1.0
        gym = formation_env.make("default", api="gymnasium", controller=None)
        gym.reset(seed=0)
        try:
            formation_env.parallel_env("default", controller="ppc")
        except (ValueError, ModuleNotFoundError) as exc:
            print("name:", exc)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("baselines", "training"))
        print("loaded:", loaded)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "loaded: []" in res.stdout
    assert "name:" in res.stdout and "ppc" in res.stdout


def test_registry_register_make_and_errors() -> None:
    class Zero:
        def __init__(self, context, gain=0.0):
            self.context, self.gain = context, gain

    registry.register("test-zero", Zero, "a test controller", override=True)
    assert "test-zero" in registry.names()
    made = registry.make_controller("test-zero", None, gain=2.0)
    assert isinstance(made, Zero) and made.gain == 2.0
    with pytest.raises(ValueError, match="already registered"):
        registry.register("test-zero", Zero)
    with pytest.raises(ValueError, match="unknown controller 'no-such'"):
        registry.make_controller("no-such", None)
    registry.register("test-string", "formation_env.controller:ZeroController", override=True)
    assert type(registry.make_controller("test-string", None)).__name__ == "ZeroController"


def test_reference_controllers_are_registered_through_entry_points() -> None:
    pytest.importorskip("baselines")
    from importlib import metadata

    from baselines import CONTROLLERS

    names = {ep.name for ep in metadata.entry_points(group=registry.ENTRY_POINT_GROUP)}
    assert set(CONTROLLERS) <= names
    assert set(CONTROLLERS) <= set(registry.names())


NO_NUMBA = blocked("numba", "llvmlite")

EPISODE = textwrap.dedent("""
    import numpy as np
    import formation_env
    from formation_env.compiled import jit

    env = formation_env.parallel_env("obstacles", controller="ppc", **{"sim.duration": 2.0})
    env.reset(seed=4)
    total = 0.0
    while env.agents:
        _, rew, _, _, infos = env.step({a: np.full(2, 0.1) for a in env.agents})
        total += sum(rew.values())
    print("available:", jit.AVAILABLE, "fast:", env.sim.fast)
    print("result:", repr(total), repr(infos["follower_0"]["distance_error"]))
""")


def _episode(prefix: str, env: dict[str, str] | None = None) -> tuple[str, list[float]]:
    import os

    res = subprocess.run(
        [sys.executable, "-c", prefix + EPISODE],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, **(env or {})},
    )
    assert res.returncode == 0, res.stderr[-3000:]
    lines = dict(line.split(": ", 1) for line in res.stdout.strip().splitlines())
    return lines["available"], [float(x) for x in lines["result"].split()]


def test_numpy_path_where_numba_is_missing_or_switched_off() -> None:
    """numba is a core dependency, but the numpy reference path still runs everything: where
    numba cannot be imported and under FORMATION_ENV_DISABLE_NUMBA=1, an episode with the
    PPC runs on it and agrees with the compiled path's to 1e-9."""
    pytest.importorskip("numba")
    compiled = _episode("")
    missing = _episode(NO_NUMBA)
    switched = _episode("", {"FORMATION_ENV_DISABLE_NUMBA": "1"})
    assert compiled[0].startswith("True fast: True")
    assert missing[0].startswith("False fast: False")
    assert switched[0].startswith("False fast: False")
    assert missing[1] == switched[1]  # the same numpy path
    for a, b in zip(compiled[1], missing[1], strict=True):
        assert abs(a - b) <= 1e-9 * (1.0 + abs(b))
