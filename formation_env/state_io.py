"""Saving and restoring a running :class:`~formation_env.core.FormationSim` as plain data:
arrays (``.npz``, loaded with ``allow_pickle=False``) plus JSON, no pickled code.

What is saved: the scenario (``EnvConfig.to_dict``), the batch size, every array of the
simulator state (robots, time, counters, held measurements, episode statistics and the
sampled episodes), the last sensing record, and the evolving data of the inner-loop
controller (its arrays and plain numbers, found by walking its attributes). What is not:
code. A state is restored into a *fresh* simulator built by the caller with the same
scenario, batch size and controller; it then continues bit for bit as the saved one would.

Format (``FORMAT``, ``VERSION``): ``meta = {"format", "version", "package_version",
"config", "batch_size", "state", "sensing", "controller"}`` where the last three are trees
of ``{"array": key}``, ``{"value": x}``, ``{"float": hex}``, ``{"dict": {...}}``,
``{"list": [...]}``, ``{"tuple": [...]}``, ``{"object": {...}}`` and ``{"skip": type}``
nodes, ``key`` naming an entry of the arrays.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.config import from_dict, to_dict
from formation_env.sensing import Sensing

FORMAT = "formation_env.sim_state"
VERSION = 1
_NOT_RESTORED = frozenset({"fast", "context", "config"})
"""Attributes (at any depth) taken from the fresh simulator's controller: the choice of
compiled paths belongs to the machine that resumes; context and config are construction
arguments (the fresh controller is built from the same ones)."""


def _encode(obj: Any, key: str, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    if isinstance(obj, np.ndarray):
        arrays[key] = np.array(obj, copy=True)
        return {"array": key}
    if isinstance(obj, np.generic):
        arrays[key] = np.array(obj)
        return {"array": key, "scalar": True}
    if obj is None or isinstance(obj, (bool, int, str)):
        return {"value": obj}
    if isinstance(obj, float):
        return {"float": obj.hex()}
    if isinstance(obj, dict) and all(isinstance(k, str) for k in obj):
        return {"dict": {k: _encode(v, f"{key}.{k}", arrays) for k, v in obj.items()}}
    if isinstance(obj, (list, tuple)):
        kind = "list" if isinstance(obj, list) else "tuple"
        return {kind: [_encode(v, f"{key}[{i}]", arrays) for i, v in enumerate(obj)]}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"object": {f.name: _encode(getattr(obj, f.name), f"{key}.{f.name}", arrays)
                           for f in dataclasses.fields(obj)}}
    if hasattr(obj, "__dict__") and not callable(obj):
        return {"object": {k: _encode(v, f"{key}.{k}", arrays) for k, v in vars(obj).items()}}
    return {"skip": type(obj).__name__}


def _decode(tree: dict[str, Any], current: Any, arrays: Any, where: str) -> Any:
    """The value ``tree`` describes; objects are filled in place (``current``)."""
    if "array" in tree:
        arr = np.array(arrays[tree["array"]], copy=True)
        return arr[()] if tree.get("scalar") else arr
    if "value" in tree:
        return tree["value"]
    if "float" in tree:
        return float.fromhex(tree["float"])
    if "dict" in tree:
        cur = current if isinstance(current, dict) else {}
        return {k: _decode(t, cur.get(k), arrays, f"{where}.{k}") for k, t in tree["dict"].items()}
    for kind in ("list", "tuple"):
        if kind in tree:
            seq: Any = current if isinstance(current, (list, tuple)) else []
            items = [_decode(t, seq[i] if i < len(seq) else None, arrays, f"{where}[{i}]")
                     for i, t in enumerate(tree[kind])]
            return items if kind == "list" else tuple(items)
    if "object" in tree:
        if current is None or not hasattr(current, "__dict__"):
            raise ValueError(f"saved state: {where} is an object, but the fresh simulator has "
                             f"{type(current).__name__} there (another controller?)")
        for name, t in tree["object"].items():
            if name in _NOT_RESTORED:
                continue
            if not hasattr(current, name):
                raise ValueError(f"saved state: {where}.{name} does not exist in the fresh "
                                 "simulator (saved by another version or controller?)")
            value = _decode(t, getattr(current, name), arrays, f"{where}.{name}")
            object.__setattr__(current, name, value)
        return current
    return current  # "skip": keep what the fresh object has


def sim_state(sim: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON-able meta, arrays) of a simulator that has been reset."""
    from formation_env import __version__

    st = sim.require_state()
    arrays: dict[str, np.ndarray] = {}
    meta = {"format": FORMAT, "version": VERSION, "package_version": __version__,
            "config": to_dict(sim.config), "batch_size": int(sim.batch_size),
            "resets": int(getattr(sim, "resets", 0)),
            "state": _encode(st, "state", arrays),
            "sensing": None if sim.last_sensing is None
            else _encode(sim.last_sensing, "sensing", arrays),
            "controller": _encode(sim.controller, "controller", arrays)}
    if getattr(sim, "twin", None) is not None:  # reward.relative: the twin's episode too
        twin_meta, twin_arrays = sim_state(sim.twin)
        meta["twin"] = twin_meta
        meta["twin_valid"] = _encode(sim._twin_valid, "twin_valid", arrays)
        arrays.update({f"twin/{k}": v for k, v in twin_arrays.items()})
    json.dumps(meta)  # plain data only (raises otherwise)
    return meta, arrays


def restore_sim_state(sim: Any, meta: dict[str, Any], arrays: Any) -> None:
    """Restore ``meta``/``arrays`` (from :func:`sim_state`) into ``sim``, a fresh simulator
    with the same scenario, batch size and kind of controller."""
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise ValueError(f"saved state: format {meta.get('format')!r} version "
                         f"{meta.get('version')!r}; this version reads {FORMAT!r} {VERSION}")
    saved_cfg = from_dict(meta["config"])
    if saved_cfg != sim.config:
        raise ValueError("saved state: its scenario differs from the simulator's")
    if int(meta["batch_size"]) != sim.batch_size:
        raise ValueError(f"saved state: batch size {meta['batch_size']}, simulator "
                         f"{sim.batch_size}")
    seeds = np.asarray(arrays["state.episode.seeds"], dtype=np.int64)
    sim.reset(seeds)  # builds every structure (episode arrays, controller shapes)
    sim.state = _decode(meta["state"], sim.state, arrays, "state")
    sim.controller = _decode(meta["controller"], sim.controller, arrays, "controller")
    if meta["sensing"] is not None:
        sim.last_sensing = Sensing(**{name: _decode(t, None, arrays, f"sensing.{name}")
                                      for name, t in meta["sensing"]["object"].items()})
    sim._sense_buffers = None  # the compiled path senses again into fresh buffers
    sim._compiled_episode = None
    sim.resets = int(meta.get("resets", sim.resets))
    if meta.get("twin") is not None:
        if getattr(sim, "twin", None) is None:
            raise ValueError("saved state: it has a twin (reward.relative), the simulator not")
        restore_sim_state(sim.twin, meta["twin"], {k[5:]: v for k, v in arrays.items()
                                                   if k.startswith("twin/")})
        sim._twin_valid = _decode(meta["twin_valid"], None, arrays, "twin_valid")


def save(sim: Any, path: str | Path) -> tuple[Path, Path]:
    """Write ``<path>.npz`` and then ``<path>.json`` (written last: marks a complete save)."""
    meta, arrays = sim_state(sim)
    base = Path(path)
    npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
    write_npz(npz, arrays)
    write_json(js, meta)
    return npz, js


def load(sim: Any, path: str | Path) -> None:
    """Restore ``<path>.npz`` + ``<path>.json`` into ``sim`` (see :func:`restore_sim_state`)."""
    base = Path(path)
    meta = json.loads(base.with_suffix(".json").read_text())
    with np.load(base.with_suffix(".npz"), allow_pickle=False) as data:
        restore_sim_state(sim, meta, {k: data[k] for k in data.files})


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` through a temporary file, renamed into place."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data) + "\n")
    os.replace(tmp, path)


__all__ = ["FORMAT", "VERSION", "load", "restore_sim_state", "save", "sim_state", "write_json",
           "write_npz"]
