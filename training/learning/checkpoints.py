"""Training checkpoints of ``formation train`` (SB3 backend), without pickled code.

One checkpoint at ``T`` timesteps, in ``<out>/checkpoints/``::

    rl_model_<T>_steps.zip            the SB3 model (weights, optimiser, counters)
    rl_model_<T>_steps.json           its evaluation sidecar
    rl_model_envstate_<T>_steps.npz   arrays: the simulator and controller state
                                      (formation_env.state_io), episode returns, RNG
                                      states, VecNormalize statistics
    rl_model_envstate_<T>_steps.json  plain data: format version, scenario, seed counters,
                                      the layout of the arrays; written last, so its
                                      presence marks a complete checkpoint

The npz is read with ``allow_pickle=False`` and the JSON is JSON: loading an env state
runs no code from the file. (The SB3 model zip is SB3's format; see the README on what
loading a model from elsewhere can do.)

Each file is written atomically (a temporary file, renamed into place), the env state's
JSON last, and a SIGINT or SIGTERM during a checkpoint takes effect once it is complete.
With ``train.keep_checkpoints: N`` only the newest N complete checkpoints are kept.

``--resume`` loads the newest complete checkpoint; if it cannot be loaded (a truncated or
corrupt file), it warns naming the file and the reason and tries the next older one.
"""

from __future__ import annotations

import json
import random
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from training.common.atomic import save_model, write_atomic
from training.common.errors import UserError, warn
from training.common.interrupts import deferred

CHECKPOINT_PREFIX = "rl_model"
ENV_STATE_FORMAT = "formation.train.envstate"
ENV_STATE_VERSION = 1
_CKPT_RE = re.compile(rf"^{CHECKPOINT_PREFIX}_(\d+)_steps\.zip$")


def list_checkpoints(out: str | Path) -> list[tuple[int, Path]]:
    """(timesteps, zip path) of every checkpoint zip in ``out/checkpoints``, oldest first."""
    d = Path(out) / "checkpoints"
    found = []
    if d.is_dir():
        for p in d.iterdir():
            m = _CKPT_RE.match(p.name)
            if m:
                found.append((int(m.group(1)), p))
    return sorted(found)


def ckpt_file(out: Path, kind: str, steps: int, ext: str) -> Path:
    return out / "checkpoints" / f"{CHECKPOINT_PREFIX}_{kind}{steps}_steps.{ext}"


def complete_checkpoints(out: Path) -> list[tuple[int, Path]]:
    """Checkpoints whose env state was written to the end (its JSON exists), oldest first."""
    return [
        (s, p) for s, p in list_checkpoints(out) if ckpt_file(out, "envstate_", s, "json").exists()
    ]


def _rng_state() -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    import torch

    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    meta = {
        "numpy": {
            "kind": kind,
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached).hex(),
        },
        "python": {
            "version": version,
            "gauss_next": None if gauss_next is None else float(gauss_next).hex(),
        },
    }
    arrays = {
        "rng.torch": torch.get_rng_state().numpy().copy(),
        "rng.numpy": np.asarray(keys, dtype=np.uint32),
        "rng.python": np.asarray(internal, dtype=np.int64),
    }
    return meta, arrays


def _set_rng_state(meta: dict[str, Any], arrays: Any) -> None:
    import torch

    n = meta["numpy"]
    torch.set_rng_state(torch.from_numpy(np.array(arrays["rng.torch"], dtype=np.uint8)))
    np.random.set_state(
        (
            n["kind"],
            np.array(arrays["rng.numpy"], dtype=np.uint32),
            n["pos"],
            n["has_gauss"],
            float.fromhex(n["cached_gaussian"]),
        )
    )
    p = meta["python"]
    random.setstate(
        (
            p["version"],
            tuple(int(x) for x in arrays["rng.python"]),
            None if p["gauss_next"] is None else float.fromhex(p["gauss_next"]),
        )
    )


def _vecnormalize_state(vec_norm: Any) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    arrays = {"vecnormalize.returns": np.array(vec_norm.returns, copy=True)}
    counts = {}
    for name in ("obs_rms", "ret_rms"):
        rms = vars(vec_norm).get(name)  # obs_rms exists only when observations are normalised
        if rms is None:
            continue
        arrays[f"vecnormalize.{name}.mean"] = np.array(rms.mean, copy=True)
        arrays[f"vecnormalize.{name}.var"] = np.array(rms.var, copy=True)
        counts[name] = float(rms.count).hex()
    return {"counts": counts}, arrays


def _set_vecnormalize_state(vec_norm: Any, meta: dict[str, Any], arrays: Any) -> None:
    for name in ("obs_rms", "ret_rms"):
        rms = vars(vec_norm).get(name)
        if (rms is None) != (name not in meta["counts"]):
            raise ValueError(
                f"VecNormalize statistics {name}: the checkpoint and the run's "
                "normalisation settings differ"
            )
        if rms is None:
            continue
        mean = _checked(arrays, f"vecnormalize.{name}.mean", np.shape(rms.mean))
        var = _checked(arrays, f"vecnormalize.{name}.var", np.shape(rms.var))
        count = float.fromhex(meta["counts"][name])
        if (var < 0).any() or not (np.isfinite(count) and count > 0):
            raise ValueError(
                f"vecnormalize.{name}.var or its count: a negative variance or a count that "
                f"is not a positive number ({count!r})"
            )
        rms.mean, rms.var, rms.count = mean, var, count
    vec_norm.returns = _checked(arrays, "vecnormalize.returns", np.shape(vec_norm.returns))
    vec_norm.training = True


def _checked(arrays: Any, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """``arrays[key]`` as a float64 copy, refused (ValueError naming it) unless it has the
    run's ``shape`` and only finite values: a checkpoint of another run's layout would
    load and then fail mid-training."""
    value = np.array(arrays[key], dtype=np.float64, copy=True)
    if value.shape != tuple(shape):
        raise ValueError(f"{key}: shape {value.shape}, the run's is {tuple(shape)}")
    if not np.isfinite(value).all():
        raise ValueError(f"{key}: values that are not finite")
    return value


def save_checkpoint(
    model: Any,
    out: Path,
    cfg: dict[str, Any],
    wall_clock_before: float,
    segment_start: float,
    write_sidecar: Callable[[Path, dict], Any],
) -> Path:
    """Save the model (+ optimiser, counters), its sidecar, and the env, VecNormalize and
    RNG state at the current (rollout-boundary) point; then, with
    ``train.keep_checkpoints: N``, delete the complete checkpoints older than the newest N
    (:func:`prune_checkpoints`).

    Every file is written atomically (:mod:`training.common.atomic`: a temporary file beside it,
    renamed into place; an OSError names the file), the env state's JSON last, and a
    SIGINT or SIGTERM meanwhile takes effect after the checkpoint is complete
    (:func:`training.common.interrupts.deferred`)."""
    from training.learning.ppo import base_env

    steps = int(model.num_timesteps)
    zip_path = ckpt_file(out, "", steps, "zip")
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    with deferred():
        save_model(model, zip_path)
        write_sidecar(zip_path, cfg)
        env_meta, arrays = base_env(model.get_env()).get_state()
        rng_meta, rng_arrays = _rng_state()
        meta: dict[str, Any] = {
            "format": ENV_STATE_FORMAT,
            "version": ENV_STATE_VERSION,
            "num_timesteps": steps,
            "env": env_meta,
            "rng": rng_meta,
            "wall_clock_s": wall_clock_before + (time.time() - segment_start),
            "vecnormalize": None,
        }
        arrays.update(rng_arrays)
        vec_norm = model.get_vec_normalize_env()
        if vec_norm is not None:
            meta["vecnormalize"], vn_arrays = _vecnormalize_state(vec_norm)
            arrays.update(vn_arrays)
        write_atomic(ckpt_file(out, "envstate_", steps, "npz"), lambda fh: np.savez(fh, **arrays))  # type: ignore[arg-type]
        text = (json.dumps(meta) + "\n").encode("utf-8")
        write_atomic(
            ckpt_file(out, "envstate_", steps, "json"),  # last: complete
            lambda fh: fh.write(text),
        )
        prune_checkpoints(out, cfg["train"].get("keep_checkpoints"))
    return zip_path


def checkpoint_files(out: Path, steps: int) -> tuple[Path, ...]:
    """The files of the checkpoint at ``steps``: model zip, sidecar, env state npz and
    JSON (the order in which :func:`prune_checkpoints` deletes them)."""
    return (
        ckpt_file(out, "", steps, "zip"),
        ckpt_file(out, "", steps, "json"),
        ckpt_file(out, "envstate_", steps, "npz"),
        ckpt_file(out, "envstate_", steps, "json"),
    )


def prune_checkpoints(out: Path, keep: int | None) -> list[int]:
    """Delete the complete checkpoints older than the newest ``keep`` (None: keep all);
    the timesteps of those deleted. The model zip goes first, so a deletion cut short
    leaves files no checkpoint listing sees rather than a checkpoint that looks complete;
    incomplete checkpoints are left alone. A file that cannot be deleted is warned about
    and kept."""
    if keep is None:
        return []
    complete = complete_checkpoints(out)
    removed = []
    for steps, _ in complete[: max(len(complete) - int(keep), 0)]:
        try:
            for p in checkpoint_files(out, steps):
                p.unlink(missing_ok=True)
        except OSError as exc:
            warn(
                "formation train",
                f"cannot delete the old checkpoint {p} ({exc.strerror or exc}); it is kept",
            )
            continue
        removed.append(steps)
    return removed


def _load_one(out: Path, cfg: dict[str, Any], steps: int, zip_path: Path):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from training.learning.ppo import base_env, make_vec_env

    meta = json.loads(ckpt_file(out, "envstate_", steps, "json").read_text())
    if meta.get("format") != ENV_STATE_FORMAT or meta.get("version") != ENV_STATE_VERSION:
        raise ValueError(
            f"env state format {meta.get('format')!r} version "
            f"{meta.get('version')!r}, this version reads {ENV_STATE_VERSION}"
        )
    with np.load(ckpt_file(out, "envstate_", steps, "npz"), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    env = make_vec_env(cfg)
    if isinstance(env, VecNormalize):
        if meta["vecnormalize"] is None:
            raise ValueError("the run normalises rewards but the checkpoint has no statistics")
        _set_vecnormalize_state(env, meta["vecnormalize"], arrays)
    base_env(env).set_state(meta["env"], arrays)
    torch.set_num_threads(int(cfg["train"]["torch_threads"]))
    model = PPO.load(
        zip_path,
        env=env,
        device=cfg["train"]["device"],
        force_reset=False,
        tensorboard_log=str(out / "tb"),
    )
    if model.num_timesteps != steps:
        raise ValueError(f"the model holds num_timesteps={model.num_timesteps}, not {steps}")
    _set_rng_state(meta["rng"], arrays)
    return model, float(meta["wall_clock_s"])


def load_checkpoint(out: Path, cfg: dict[str, Any], warn: Callable[[str], None]):
    """The model of the newest checkpoint in ``out`` that loads, with its env, VecNormalize
    statistics, RNG states and counters restored: (model, wall_clock_s). Checkpoints that
    are incomplete or do not load are skipped with a warning naming them."""
    complete = complete_checkpoints(out)
    names = {p.name for _, p in complete}
    for steps, p in reversed(list_checkpoints(out)):
        if p.name in names:
            continue
        old = ckpt_file(out, "envstate_", steps, "pkl").exists()
        warn(
            f"skipping checkpoint {p.name}: "
            + (
                "its env state is in the pickle format of older versions, which is not loaded"
                if old
                else "incomplete (no env state)"
            )
        )
    for steps, zip_path in reversed(complete):
        try:
            return _load_one(out, cfg, steps, zip_path)
        except Exception as exc:  # noqa: BLE001 - any failure to load: try an older one
            warn(
                f"skipping checkpoint {zip_path.name}: it does not load "
                f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"
            )
    raise UserError(f"--resume: no checkpoint in {out / 'checkpoints'} can be loaded")


__all__ = [
    "CHECKPOINT_PREFIX",
    "checkpoint_files",
    "ckpt_file",
    "complete_checkpoints",
    "list_checkpoints",
    "load_checkpoint",
    "prune_checkpoints",
    "save_checkpoint",
]
