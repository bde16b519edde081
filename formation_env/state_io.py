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

import copy
import dataclasses
import json
import math
import os
import secrets
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from formation_env.config import from_dict, to_dict
from formation_env.sensing import Sensing

FORMAT = "formation_env.sim_state"
VERSION = 2
ADDED_FIELDS = {
    2: ("state.stats.steady_steps", "state.stats.steady_slot_sq", "state.stats.steady_slot_sq_max")
}
"""Version -> the fields it added. A state of an older version is refused, naming what it
lacks: its episode statistics cannot be completed after the fact (version 2 added the
slot-error accumulators of the steady-state window, ``formation_env.metrics``)."""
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
        return {
            "object": {
                f.name: _encode(getattr(obj, f.name), f"{key}.{f.name}", arrays)
                for f in dataclasses.fields(obj)
            }
        }
    if hasattr(obj, "__dict__") and not callable(obj):
        return {"object": {k: _encode(v, f"{key}.{k}", arrays) for k, v in vars(obj).items()}}
    return {"skip": type(obj).__name__}


def _checked_array(arr: np.ndarray, current: Any, where: str) -> None:
    """A saved array must match what the fresh simulator holds at the same place: the
    same shape and dtype, and non-finite values only of a kind the fresh one holds there
    (+-inf marks "no fault" or "no obstacle"; NaN is never saved). Compiled code indexes
    these arrays without bounds checks, so a wrong shape must never reach it."""
    if isinstance(current, (np.ndarray, np.generic)):
        cur = np.asarray(current)
        if arr.shape != cur.shape or arr.dtype != cur.dtype:
            raise ValueError(
                f"saved state: {where} has shape {arr.shape} and dtype {arr.dtype}; "
                f"the simulator needs shape {cur.shape} and dtype {cur.dtype}"
            )
    else:
        cur = None
    if arr.dtype.kind in "fc":
        nan, inf = bool(np.isnan(arr).any()), bool(np.isinf(arr).any())
        cur_inf = cur is not None and cur.dtype.kind in "fc" and bool(np.isinf(cur).any())
        if nan or (inf and not cur_inf):
            raise ValueError(
                f"saved state: {where} holds {'NaN' if nan else 'infinite'} "
                "values; only finite numbers (and +-inf where the simulator "
                "uses it) are allowed"
            )
    elif arr.dtype.kind not in "biu":
        raise ValueError(f"saved state: {where} has dtype {arr.dtype}; numbers only")


_NODE_KINDS = ("array", "value", "float", "dict", "list", "tuple", "object")
_HOLDS: dict[str, tuple[type, ...]] = {
    "array": (np.ndarray, np.generic, int, float),
    "float": (float, int, np.generic),
    "dict": (dict,),
    "list": (list,),
    "tuple": (tuple,),
}
"""Node kind -> what the fresh simulator may hold where a saved node of that kind goes
(an array may replace a plain number: some attributes become arrays on the first step)."""


def _decode(tree: dict[str, Any], current: Any, arrays: Any, where: str) -> Any:
    """The value ``tree`` describes, checked against ``current`` (what the fresh simulator
    holds there); objects are filled in place."""
    if not isinstance(tree, dict):
        raise ValueError(f"saved state: {where} is not a node of the format")
    kind = next((k for k in _NODE_KINDS if k in tree), None)  # the branch taken below
    if kind in _HOLDS and current is not None and not isinstance(current, _HOLDS[kind]):
        raise ValueError(
            f"saved state: {where} is a {kind}; the simulator holds a "
            f"{type(current).__name__} there"
        )
    if "array" in tree:
        if tree["array"] not in arrays:
            raise ValueError(f"saved state: {where}: array {tree['array']!r} is missing")
        arr = np.array(arrays[tree["array"]], copy=True)
        _checked_array(arr, current, where)
        return arr[()] if tree.get("scalar") else arr
    if "value" in tree:
        value = tree["value"]
        if current is not None and type(value) is not type(current):
            raise ValueError(
                f"saved state: {where} is a {type(value).__name__}; the simulator "
                f"needs a {type(current).__name__}"
            )
        return value
    if "float" in tree:
        value = float.fromhex(tree["float"])
        if isinstance(current, float) and math.isfinite(current) and not math.isfinite(value):
            raise ValueError(f"saved state: {where} is {value}; it must be finite")
        return value
    if "dict" in tree:
        cur = current if isinstance(current, dict) else {}
        return {k: _decode(t, cur.get(k), arrays, f"{where}.{k}") for k, t in tree["dict"].items()}
    for kind in ("list", "tuple"):
        if kind in tree:
            seq: Any = current if isinstance(current, (list, tuple)) else []
            items = [
                _decode(t, seq[i] if i < len(seq) else None, arrays, f"{where}[{i}]")
                for i, t in enumerate(tree[kind])
            ]
            return items if kind == "list" else tuple(items)
    if "object" in tree:
        if current is None or not hasattr(current, "__dict__"):
            raise ValueError(
                f"saved state: {where} is an object, but the fresh simulator has "
                f"{type(current).__name__} there (another controller?)"
            )
        if dataclasses.is_dataclass(current):
            missing = [
                f.name
                for f in dataclasses.fields(current)
                if f.name not in tree["object"] and f.name not in _NOT_RESTORED
            ]
            if missing:
                raise ValueError(
                    f"saved state: {where} has no {', '.join(missing)} (saved by an older version?)"
                )
        constants = frozenset(getattr(current, "STATE_CONSTANTS", ()))
        for name, t in tree["object"].items():
            if name in _NOT_RESTORED:
                continue
            if name in constants:  # built from the config: a file may not change the law
                saved = _decode(t, getattr(current, name, None), arrays, f"{where}.{name}")
                if not _same(saved, getattr(current, name, None)):
                    raise ValueError(
                        f"saved state: {where}.{name} differs from the one this "
                        "simulator built from its configuration (a saved state "
                        "cannot change the controller's parameters)"
                    )
                continue
            if not hasattr(current, name):
                raise ValueError(
                    f"saved state: {where}.{name} does not exist in the fresh "
                    "simulator (saved by another version or controller?)"
                )
            value = _decode(t, getattr(current, name), arrays, f"{where}.{name}")
            object.__setattr__(current, name, value)
        return current
    return current  # "skip": keep what the fresh object has


def _same(a: Any, b: Any) -> bool:
    """Bit-for-bit equality of nested tuples/lists of arrays and numbers."""
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (
            isinstance(a, (list, tuple))
            and isinstance(b, (list, tuple))
            and len(a) == len(b)
            and all(_same(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, (np.ndarray, np.generic)) or isinstance(b, (np.ndarray, np.generic)):
        x, y = np.asarray(a), np.asarray(b)
        return x.shape == y.shape and x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)
    return bool(a == b)


def sim_state(sim: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON-able meta, arrays) of a simulator that has been reset."""
    from formation_env import __version__

    st = sim.require_state()
    arrays: dict[str, np.ndarray] = {}
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "package_version": __version__,
        "config": to_dict(sim.config),
        "batch_size": int(sim.batch_size),
        "resets": int(getattr(sim, "resets", 0)),
        "state": _encode(st, "state", arrays),
        "sensing": None
        if sim.last_sensing is None
        else _encode(sim.last_sensing, "sensing", arrays),
        "controller": _encode(sim.controller, "controller", arrays),
    }
    if getattr(sim, "twin", None) is not None:  # reward.relative: the twin's episode too
        twin_meta, twin_arrays = sim_state(sim.twin)
        meta["twin"] = twin_meta
        meta["twin_valid"] = _encode(sim._twin_valid, "twin_valid", arrays)
        arrays.update({f"twin/{k}": v for k, v in twin_arrays.items()})
    json.dumps(meta)  # plain data only (raises otherwise)
    return meta, arrays


def restore_sim_state(sim: Any, meta: dict[str, Any], arrays: Any) -> None:
    """Restore ``meta``/``arrays`` (from :func:`sim_state`) into ``sim``, a fresh simulator
    with the same scenario, batch size and kind of controller.

    Every array is checked against the simulator before use (shape, dtype, finiteness:
    see :func:`_checked_array`) and the controller's configuration-built constants
    (its ``STATE_CONSTANTS``) must equal the fresh controller's. On any error the
    simulator is left as it was and a ValueError names the offending entry."""
    if not isinstance(meta, dict):
        raise ValueError("saved state: the JSON document is not an object")
    backup = copy.deepcopy(sim.__getstate__())
    try:
        _restore(sim, meta, arrays)
    except (KeyError, TypeError, IndexError, AttributeError, OverflowError, RecursionError) as exc:
        sim.__setstate__(backup)
        raise ValueError(f"saved state: malformed ({type(exc).__name__}: {exc})") from None
    except Exception:
        sim.__setstate__(backup)
        raise


def _restore(sim: Any, meta: dict[str, Any], arrays: Any) -> None:
    version = meta.get("version")
    if meta.get("format") == FORMAT and isinstance(version, int) and 0 < version < VERSION:
        lacks = [name for v in range(version + 1, VERSION + 1) for name in ADDED_FIELDS.get(v, ())]
        raise ValueError(
            f"saved state: version {version} has no {', '.join(lacks)}; this "
            f"version reads {FORMAT!r} {VERSION} (run the episodes again from "
            "their start)"
        )
    if meta.get("format") != FORMAT or version != VERSION:
        raise ValueError(
            f"saved state: format {meta.get('format')!r} version "
            f"{meta.get('version')!r}; this version reads {FORMAT!r} {VERSION}"
        )
    saved_cfg = from_dict(meta["config"])
    if saved_cfg != sim.config:
        raise ValueError("saved state: its scenario differs from the simulator's")
    if int(meta["batch_size"]) != sim.batch_size:
        raise ValueError(
            f"saved state: batch size {meta['batch_size']}, simulator {sim.batch_size}"
        )
    seeds = np.asarray(arrays["state.episode.seeds"])
    if seeds.shape != (sim.batch_size,) or seeds.dtype.kind not in "iu" or (seeds < 0).any():
        raise ValueError(
            f"saved state: state.episode.seeds must be {sim.batch_size} "
            f"integers >= 0; got shape {seeds.shape}, dtype {seeds.dtype}"
        )
    sim.reset(seeds.astype(np.int64))  # builds every structure (episode arrays, controller shapes)
    sim.state = _decode(meta["state"], sim.state, arrays, "state")
    sim.controller = _decode(meta["controller"], sim.controller, arrays, "controller")
    if meta["sensing"] is not None:
        fresh = sim.last_sensing
        sim.last_sensing = Sensing(
            **{
                name: _decode(t, getattr(fresh, name, None), arrays, f"sensing.{name}")
                for name, t in meta["sensing"]["object"].items()
            }
        )
    sim.engine.forget()  # the compiled engine senses again into fresh buffers
    sim.resets = int(meta.get("resets", sim.resets))
    if meta.get("twin") is not None:
        if getattr(sim, "twin", None) is None:
            raise ValueError("saved state: it has a twin (reward.relative), the simulator not")
        restore_sim_state(
            sim.twin, meta["twin"], {k[5:]: v for k, v in arrays.items() if k.startswith("twin/")}
        )
        sim._twin_valid = _decode(meta["twin_valid"], None, arrays, "twin_valid")


def save(sim: Any, path: str | Path) -> tuple[Path, Path]:
    """Write ``<path>.npz`` and then ``<path>.json`` (written last: marks a complete save)."""
    meta, arrays = sim_state(sim)
    base = Path(path)
    npz, js = base.with_suffix(".npz"), base.with_suffix(".json")
    write_npz(npz, arrays)
    write_json(js, meta)
    return npz, js


MAX_BYTES = 1 << 30
"""Largest total size [bytes] of a saved state's arrays once unpacked (1 GiB): a larger
archive is refused before it is read (a state of 4096 environments of 16 followers is a
few MB)."""


def load(sim: Any, path: str | Path) -> None:
    """Restore ``<path>.npz`` + ``<path>.json`` into ``sim`` (see :func:`restore_sim_state`).
    Any problem with the files, including a truncated or corrupt one, is a ValueError that
    names the file; the simulator is then unchanged."""
    base = Path(path)
    js, npz = base.with_suffix(".json"), base.with_suffix(".npz")
    try:
        meta = json.loads(js.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ValueError(
            f"{js}: not a readable saved state ({type(exc).__name__}: {str(exc)[:200]})"
        ) from None
    try:
        with zipfile.ZipFile(npz) as archive:
            size = sum(info.file_size for info in archive.infolist())
            if size > MAX_BYTES:
                raise ValueError(f"its arrays unpack to {size} bytes, more than {MAX_BYTES}")
            _check_headers(archive)
        with np.load(npz, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (
        OSError,
        ValueError,
        EOFError,
        MemoryError,
        NotImplementedError,
        zipfile.BadZipFile,
        zlib.error,
    ) as exc:  # NotImplemented: a compression method
        raise ValueError(
            f"{npz}: not a readable saved state ({type(exc).__name__}: {str(exc)[:200]})"
        ) from None
    try:
        restore_sim_state(sim, meta, arrays)
    except ValueError as exc:
        raise ValueError(f"{base}: {exc}") from None


def _check_headers(archive: zipfile.ZipFile) -> None:
    """Every member of ``archive`` is an ``.npy`` (format 1.0 or 2.0, as ``np.savez``
    writes) whose header claims at most ``MAX_BYTES`` in all: ``np.load`` allocates the
    shape a header claims before it reads the data."""
    claimed = 0
    for info in archive.infolist():
        with archive.open(info) as fh:
            version = np.lib.format.read_magic(fh)
            if version not in ((1, 0), (2, 0)):
                raise ValueError(
                    f"array {info.filename}: .npy format {version}; this version reads 1.0 and 2.0"
                )
            read = (
                np.lib.format.read_array_header_1_0
                if version == (1, 0)
                else np.lib.format.read_array_header_2_0
            )
            shape, _, dtype = read(fh)
        claimed += math.prod(shape) * dtype.itemsize
        if claimed > MAX_BYTES:
            raise ValueError(
                f"array {info.filename} claims shape {shape} of {dtype}: more "
                f"than {MAX_BYTES} bytes of arrays in all"
            )


def _write_atomic(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """``write(fh)`` into a temporary file of its own beside ``path`` (a unique name: two
    writers of the same file do not collide), flushed to disk and renamed to ``path``.
    On any failure the temporary file is removed and ``path`` is left as it was."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(6)}.tmp")
    fh = open(tmp, "xb")  # "x": never another writer's file
    try:
        with fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` of ``arrays`` into ``path``, atomically (a unique temporary file beside
    it, renamed into place)."""
    _write_atomic(Path(path), lambda fh: np.savez(fh, **arrays))  # type: ignore[arg-type]


def write_json(path: Path, data: Any) -> None:
    """``data`` as one line of JSON into ``path``, atomically (as :func:`write_npz`)."""
    text = (json.dumps(data) + "\n").encode("utf-8")
    _write_atomic(Path(path), lambda fh: fh.write(text))


__all__ = [
    "ADDED_FIELDS",
    "FORMAT",
    "MAX_BYTES",
    "VERSION",
    "load",
    "restore_sim_state",
    "save",
    "sim_state",
    "write_json",
    "write_npz",
]
