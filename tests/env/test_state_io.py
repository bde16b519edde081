"""The simulator state saved as plain arrays + JSON (formation_env.state_io) restores into a
fresh simulator that continues bit for bit; the files hold no pickled objects."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import TestController, assert_same_state, state_arrays

from formation_env import get_preset, state_io
from formation_env.compiled import jit
from formation_env.core import FormationSim

FAST = jit.AVAILABLE  # the compiled paths where numba is installed
CASES = [("ppc", False), ("ppc", FAST), ("ppc-safe", FAST), ("test", False)]


def _run(sim: FormationSim, rng: np.random.Generator, steps: int) -> list[np.ndarray]:
    obs = []
    for _ in range(steps):
        out = sim.step(rng.uniform(-1, 1, (sim.batch_size, sim.num_followers, 2)))
        obs.append(out.observation.copy())
        done = out.terminated | out.truncated
        if done.any():
            sim.reset(np.arange(int(done.sum())) + 100, mask=done)
    return obs


@pytest.mark.parametrize("controller,fast", CASES)
def test_saved_state_continues_bit_for_bit(tmp_path, controller, fast):
    pytest.importorskip("baselines")
    cfg = get_preset(
        "faults-heavy",
        **{"sim.duration": 1.0, "sensing.distance_noise": 0.02, "sensing.message_loss": 0.1},
    )

    def build():
        ctrl = TestController() if controller == "test" else controller
        return FormationSim(cfg, batch_size=2, controller=ctrl, fast=fast)

    a = build()
    a.reset([1, 2])
    _run(a, np.random.default_rng(0), 8)
    npz, js = state_io.save(a, tmp_path / "state")
    meta = json.loads(js.read_text())
    assert meta["format"] == state_io.FORMAT and meta["version"] == state_io.VERSION
    with np.load(npz, allow_pickle=False) as data:  # plain arrays only
        assert all(data[k].dtype != object for k in data.files)
    b = build()
    state_io.load(b, tmp_path / "state")
    assert_same_state(state_arrays(a), state_arrays(b), "restored")
    ra, rb = np.random.default_rng(1), np.random.default_rng(1)
    for oa, ob in zip(
        _run(a, ra, 25), _run(b, rb, 25), strict=True
    ):  # across episode ends (20 steps)
        np.testing.assert_array_equal(oa, ob)
    assert_same_state(state_arrays(a), state_arrays(b), "after 25 steps")


def test_reference_mode_with_a_relative_reward_continues_bit_for_bit(tmp_path):
    """The reference offsets, the residual and the twin of a relative reward are saved too:
    the rewards (relative to the twin) continue identically across a restore."""
    pytest.importorskip("baselines")
    cfg = get_preset(
        "faults-heavy",
        **{
            "sim.duration": 1.0,
            "action.mode": "reference",
            "reward.relative": True,
            "observation.controller_state": True,
        },
    )
    a = FormationSim(cfg, batch_size=2, controller="ppc", fast=FAST)
    a.reset([3, 4])
    _run(a, np.random.default_rng(0), 8)
    state_io.save(a, tmp_path / "state")
    b = FormationSim(cfg, batch_size=2, controller="ppc", fast=FAST)
    state_io.load(b, tmp_path / "state")
    assert a.twin is not None and b.twin is not None
    assert_same_state(state_arrays(a.twin), state_arrays(b.twin), "twin restored")
    assert np.abs(a.require_state().reference_offset).max() > 0
    ra, rb = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(12):
        act = ra.uniform(-1, 1, (2, 3, 2))
        assert np.array_equal(act, rb.uniform(-1, 1, (2, 3, 2)))
        oa, ob = a.step(act), b.step(act)
        np.testing.assert_array_equal(oa.reward, ob.reward)
        np.testing.assert_array_equal(oa.observation, ob.observation)


def test_the_controller_state_matters():
    """Without its controller state the restored simulator diverges from the saved one (so
    the test above checks something)."""
    cfg = get_preset("default", **{"sim.duration": 2.0})
    a = FormationSim(cfg, batch_size=2, controller=TestController())
    a.reset([4, 5])
    _run(a, np.random.default_rng(0), 10)
    meta, arrays = state_io.sim_state(a)
    meta["controller"] = {"skip": "test"}
    b = FormationSim(cfg, batch_size=2, controller=TestController())
    state_io.restore_sim_state(b, meta, arrays)
    oa = _run(a, np.random.default_rng(1), 5)
    ob = _run(b, np.random.default_rng(1), 5)
    assert not np.array_equal(oa[-1], ob[-1])


def test_restore_refuses_another_scenario_batch_or_version():
    cfg = get_preset("default", **{"sim.duration": 2.0})
    a = FormationSim(cfg, batch_size=2, controller=None)
    a.reset([0, 1])
    meta, arrays = state_io.sim_state(a)
    with pytest.raises(ValueError, match="scenario"):
        state_io.restore_sim_state(
            FormationSim(get_preset("obstacles"), batch_size=2), meta, arrays
        )
    with pytest.raises(ValueError, match="batch size"):
        state_io.restore_sim_state(FormationSim(cfg, batch_size=3), meta, arrays)
    with pytest.raises(ValueError, match="version"):
        state_io.restore_sim_state(FormationSim(cfg, batch_size=2), {**meta, "version": 99}, arrays)
