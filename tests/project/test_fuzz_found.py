"""What the file fuzzing (tests/project/test_fuzz_files.py) found, as fixed cases: each
was a crash, a wrong exception or a late failure before it was fixed."""

from __future__ import annotations

import copy
import json
import struct
import threading
import zipfile

import numpy as np
import pytest
from fuzz_cases import STATE, npy_with_header, write_zip

from formation_env import get_preset, state_io
from formation_env.core import FormationSim
from formation_env.presets import load_config


@pytest.fixture
def saved(tmp_path):
    """A saved state of the fuzzed simulator (``tmp_path / "s"``) and a fresh simulator."""
    pytest.importorskip("baselines")
    cfg = get_preset(STATE["preset"], **STATE["overrides"])
    sim = FormationSim(cfg, batch_size=2, controller="ppc")
    sim.reset([3, 4])
    sim.step(np.zeros((2, 3, 2)))
    state_io.save(sim, tmp_path / "s")
    fresh = FormationSim(cfg, batch_size=2, controller="ppc")
    fresh.reset([5, 6])
    return tmp_path / "s", fresh


def test_hostile_archives_and_nodes_of_a_saved_state_are_refused(saved):
    base, sim = saved
    npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
    data, text = npz.read_bytes(), js.read_text()
    with zipfile.ZipFile(npz) as z:
        members = {n: z.read(n) for n in z.namelist()}
    write_zip(npz, {**members, "state.followers.npy": npy_with_header((10**12,))})
    with pytest.raises(ValueError, match=r"s.npz: .*state.followers.npy claims shape"):
        state_io.load(sim, base)  # was a MemoryError: np.load allocates what it claims
    at = data.find(b"PK\x01\x02")  # the central directory's compression method: 99
    npz.write_bytes(data[: at + 10] + struct.pack("<H", 99) + data[at + 12 :])
    with pytest.raises(ValueError, match="s.npz: not a readable saved state"):
        state_io.load(sim, base)  # was a NotImplementedError
    npz.write_bytes(data)
    meta = json.loads(text)
    with np.load(npz) as arrays:
        deep: dict = {"value": 1}
        for _ in range(5000):  # nodes nested deeper than the decoder's recursion
            deep = {"dict": {"k": deep}}
        node = copy.deepcopy(meta)
        node["state"]["object"]["episode"]["object"]["true_params"]["dict"]["k"] = deep
        with pytest.raises(ValueError, match=r"saved state: malformed \(RecursionError"):
            state_io.restore_sim_state(sim, node, arrays)  # was a RecursionError
    meta["state"]["object"]["time"] = {"dict": {}}
    state_io.write_json(js, meta)
    with pytest.raises(ValueError, match="state.time is a dict; the simulator holds a ndarray"):
        state_io.load(sim, base)  # was accepted, then failed in the first step


def test_a_json_scenario_has_the_limits_of_a_yaml_one(tmp_path):
    path = tmp_path / "s.json"
    for text, match in [
        ("[" * 5000 + "]" * 5000, "nesting deeper than 64"),  # RecursionError
        ('{"sim": ' * 70 + "{}" + "}" * 70, "nesting deeper than 64"),
        ('{"sim": {"duration": 2, "duration": 3}}', "duplicate key 'duration'"),
        ('{"preset": [1]}', "scenario must be one of"),
    ]:  # TypeError
        path.write_text(text)
        with pytest.raises(ValueError, match=f"s.json: .*{match}"):
            load_config(path)
    path.write_bytes(b'{"name": "\xff"}')  # was a UnicodeDecodeError naming no file
    with pytest.raises(ValueError, match="s.json: cannot be read"):
        load_config(path)


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"formation.switch_distance": 1e308}, r"formation.switch_distance must be a tuple of 3"),
        ({"formation.switch_bearing": [0.0, 3.0, 0.0]}, r"formation.switch_bearing\[1\]"),
        ({"formation.bearing": 5.0}, "formation.bearing must be a tuple of 3"),
        ({"obstacles.stagger": 1.2e21}, "obstacles.encounter_time and obstacles.stagger"),
    ],
)
def test_scenario_values_that_failed_later_are_refused_naming_the_field(overrides, match):
    """Each was accepted (or a TypeError) and then failed when building or resetting."""
    with pytest.raises(ValueError, match=match):
        get_preset("obstacles", **overrides)


def test_concurrent_writers_of_a_state_file_do_not_collide(tmp_path):
    """Each write has a temporary file of its own (a fixed ``<name>.tmp`` was shared)."""
    path = tmp_path / "a.npz"
    errors: list[BaseException] = []

    def write(k: int) -> None:
        try:
            for _ in range(25):
                state_io.write_npz(path, {"x": np.full(20_000, k)})
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    with np.load(path) as data:
        assert data["x"].shape == (20_000,) and len(set(data["x"].tolist())) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]


def test_a_failed_state_write_keeps_the_old_file_and_no_temporary(tmp_path):
    class Unsaveable:
        def __array__(self, *args, **kwargs):
            raise RuntimeError("cannot be saved")

    path = tmp_path / "a.npz"
    state_io.write_npz(path, {"x": np.arange(3)})
    with pytest.raises(RuntimeError, match="cannot be saved"):
        state_io.write_npz(path, {"y": np.arange(5), "z": Unsaveable()})  # type: ignore[dict-item]
    with np.load(path) as data:
        assert data.files == ["x"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz"]
