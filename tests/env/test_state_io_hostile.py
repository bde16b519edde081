"""Hostile saved states: every array is checked against the simulator before compiled code
sees it, a state cannot change the controller's parameters, broken files are errors that
name the file, and a refused load leaves the simulator as it was."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
from conftest import assert_same_state, state_arrays

from formation_env import get_preset, state_io
from formation_env.core import FormationSim

pytest.importorskip("baselines")

CFG = get_preset("faults-heavy", **{"sim.duration": 1.0})


def _sim() -> FormationSim:
    return FormationSim(CFG, batch_size=2, controller="ppc")


@pytest.fixture
def saved(tmp_path):
    sim = _sim()
    sim.reset([3, 4])
    for _ in range(5):
        sim.step(np.zeros((2, 3, 2)))
    state_io.save(sim, tmp_path / "s")
    return tmp_path / "s"


def _rewrite(base, change):
    """Apply ``change(arrays)`` to the saved arrays and write them back."""
    with np.load(base.with_suffix(".npz")) as data:
        arrays = {k: data[k] for k in data.files}
    change(arrays)
    state_io.write_npz(base.with_suffix(".npz"), arrays)


def _fresh_after_steps() -> FormationSim:
    sim = _sim()
    sim.reset([7, 8])
    sim.step(np.zeros((2, 3, 2)))
    return sim


def assert_refused(base, match):
    """Loading ``base`` fails naming ``match``; the simulator is unchanged and still steps."""
    sim = _fresh_after_steps()
    before = _fresh_after_steps()
    with pytest.raises(ValueError, match=match):
        state_io.load(sim, base)
    assert_same_state(state_arrays(sim), state_arrays(before))
    a, b = sim.step(np.zeros((2, 3, 2))), before.step(np.zeros((2, 3, 2)))
    assert np.array_equal(a.observation, b.observation)


@pytest.mark.parametrize(
    "key,bad",
    [
        ("state.followers", np.zeros((50, 30, 5))),  # segfaulted the compiled step before
        ("state.followers", np.zeros((2, 3, 2))),  # aborted with free(): invalid next size
        ("state.followers", np.zeros((2, 3, 5), dtype=np.float32)),
        ("controller._params[0]", np.zeros(3)),  # 29 are read
    ],
)
def test_wrong_shapes_and_dtypes_are_refused(saved, key, bad):
    with np.load(saved.with_suffix(".npz")) as data:
        assert key in data.files, sorted(data.files)
    _rewrite(saved, lambda a: a.__setitem__(key, bad))
    assert_refused(saved, r"state[.:].*(shape|dtype)|controller._params")


def test_nan_in_the_state_is_refused(saved):
    def poison(a):
        a["state.followers"] = a["state.followers"].copy()
        a["state.followers"][0, 1, 2] = np.nan

    _rewrite(saved, poison)
    assert_refused(saved, "state.followers holds NaN")


def test_a_state_cannot_change_the_controller_parameters(saved):
    def edit(a):
        a["controller._params[0]"] = a["controller._params[0]"] * 1.5

    _rewrite(saved, edit)
    assert_refused(saved, "controller._params differs")


def test_bad_seeds_are_refused(saved):
    _rewrite(saved, lambda a: a.__setitem__("state.episode.seeds", np.array([1.5, 2.0])))
    assert_refused(saved, "seeds")


def test_broken_files_name_the_file(saved):
    npz, js = saved.with_suffix(".npz"), saved.with_suffix(".json")
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])  # truncated archive
    assert_refused(saved, f"{npz.name}: not a readable saved state")
    npz.write_bytes(data)
    text = js.read_text()
    js.write_text(text[: len(text) // 2])  # truncated JSON
    assert_refused(saved, f"{js.name}: not a readable saved state")
    js.write_text("[" * 100_000 + "]" * 100_000)  # nesting too deep
    assert_refused(saved, f"{js.name}: not a readable saved state")
    js.write_text(json.dumps([1, 2]))
    assert_refused(saved, "not an object")


def test_an_archive_that_unpacks_too_large_is_refused_unread(saved, monkeypatch):
    monkeypatch.setattr(state_io, "MAX_BYTES", 1000)
    with zipfile.ZipFile(saved.with_suffix(".npz")) as z:
        assert sum(i.file_size for i in z.infolist()) > 1000
    assert_refused(saved, "unpack to")


def test_a_valid_state_still_restores(saved):
    """The checks refuse nothing valid: the restored simulator continues as the one that
    was saved (replayed here from the same seeds and actions), bit for bit."""
    sim = _sim()
    state_io.load(sim, saved)
    replay = _sim()
    replay.reset([3, 4])
    for _ in range(5):
        replay.step(np.zeros((2, 3, 2)))
    assert_same_state(state_arrays(sim), state_arrays(replay))
    a, b = sim.step(np.zeros((2, 3, 2))), replay.step(np.zeros((2, 3, 2)))
    assert np.array_equal(a.observation, b.observation)


FUZZ = textwrap.dedent("""
    import sys
    import numpy as np
    from formation_env import get_preset, state_io
    from formation_env.core import FormationSim

    base, n = sys.argv[1], int(sys.argv[2])
    cfg = get_preset("faults-heavy", **{"sim.duration": 1.0})
    with np.load(base + ".npz") as data:
        clean = {k: data[k] for k in data.files}
    rng = np.random.default_rng(0)
    keys = sorted(clean)
    refused = loaded = 0
    for i in range(n):
        arrays = {k: v.copy() for k, v in clean.items()}
        k = keys[rng.integers(len(keys))]
        a = arrays[k]
        kind = rng.integers(6)
        if kind == 0:
            arrays[k] = np.zeros(tuple(rng.integers(0, 60, rng.integers(0, 4))))
        elif kind == 1 and a.size:
            flat = a.reshape(-1).copy()
            if a.dtype.kind == "f":
                flat[rng.integers(flat.size)] = rng.choice([np.nan, np.inf, -np.inf, 1e308])
            elif a.dtype.kind in "iu":
                flat[rng.integers(flat.size)] = rng.choice([np.iinfo(a.dtype).max, -1, 0])
            arrays[k] = flat.reshape(a.shape)
        elif kind == 2:
            arrays[k] = a.astype(rng.choice([np.float32, np.int32, np.int8, np.bool_]))
        elif kind == 3:
            del arrays[k]
        elif kind == 4 and a.size:
            arrays[k] = a.reshape(-1)[: max(a.size - 1, 0)]
        else:
            arrays[k] = np.full(a.shape, rng.uniform(-1e6, 1e6), dtype=a.dtype)
        sim = FormationSim(cfg, batch_size=2, controller="ppc")
        sim.reset([1, 2])
        try:
            state_io.restore_sim_state(sim, __import__("json").load(open(base + ".json")),
                                       arrays)
        except ValueError:
            refused += 1
            continue
        loaded += 1
        for _ in range(2):  # what was accepted must step without a crash
            if sim.require_state().done.any():  # (a flag flipped: the env asks for a reset)
                break
            out = sim.step(np.zeros((2, 3, 2)))
            if (out.terminated | out.truncated).any():
                break
    print(f"refused {refused} loaded {loaded}")
""")


def test_fuzzed_states_never_crash_the_process(saved):
    """Random mutations of a saved state (shapes, dtypes, NaN/inf, deletions, truncation,
    extreme values), each restored and stepped in one subprocess: a refused one is a
    ValueError, an accepted one steps; never a signal, a hang or another exception."""
    run = subprocess.run(
        [sys.executable, "-c", FUZZ, str(saved), "150"], capture_output=True, text=True, timeout=240
    )
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    refused, loaded = (int(x) for x in run.stdout.split()[1::2])
    assert refused + loaded == 150 and refused > 50, run.stdout
