"""``formation train --config FILE [--timesteps N] [--out DIR] [--resume]``: PPO / residual
PPO with parameter sharing over followers on the batched vec env.

Output directory (default ``runs/<config name>``)::

    config.yaml          the resolved run config (every hyper-parameter and seed)
    config_source.yaml   the file given with --config, verbatim
    run_info.json        versions, git commit (+ dirty flag), command, machine
    segments.jsonl       one line per finished training session (first run and each
                         --resume): wall-clock, timesteps, follower-steps/s, env-steps/s
    summary.json         totals over all segments, updated at the end of each session
    tb/                  TensorBoard logs (one run continued across resumes)
    checkpoints/rl_model_<T>_steps.{zip,json}     model + optimiser + counters, sidecar
    checkpoints/rl_model_envstate_<T>_steps.{npz,json}  simulator + controller state, seed
                         counter, RNG states, VecNormalize statistics: plain arrays and
                         JSON, no pickled code (training/learning/checkpoints.py)
    final_model.{zip,json}
    summary_interrupted.json  written when SIGINT / SIGTERM ended a session (removed by
                         the next session that finishes): the signal, the timesteps
                         reached, the newest complete checkpoint and how to resume
    .train.lock          the run folder's lock (training/common/runlock.py): a second
                         ``formation train`` into a folder a live one uses is refused

Checkpoints are written at rollout boundaries (right after a PPO update, before the
next rollout starts), so a checkpoint holds no half-collected rollout: ``--resume``
loads the newest one that loads (a corrupt one is skipped with a warning naming it) and
continues exactly where it was; a run resumed from a checkpoint takes the same trajectory
as one never interrupted (tested bit for bit). Configuration and command-line errors are
one line and exit code 2, found before any training starts (training/common/errors.py).
Every model, checkpoint and record is written atomically (training/common/atomic.py). SIGINT
(Ctrl-C) and SIGTERM end a session with one line on stderr and exit code 130 / 143; a
checkpoint being written is finished first, so the newest complete checkpoint is always
one ``--resume`` loads.
``--timesteps N`` is the *total* target (SB3 timesteps, one per follower step); with
``--resume`` it may extend the run (e.g. train N, then ``--resume --timesteps 2N``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from training.common import interrupts, runlock
from training.common.atomic import save_model, write_atomic
from training.common.errors import UserError, check_output_dir, report, warn
from training.common.jsonio import dump_json, write_text_atomic
from training.common.provenance import git_dirty, git_head
from training.learning import checkpoints
from training.learning.checkpoints import list_checkpoints
from training.learning.run_checks import MAX_SEED

BACKENDS = ("sb3", "rllib")


# ---------------------------------------------------------------------- run records
def _git_commit() -> dict[str, Any]:
    return {"commit": git_head(), "dirty": git_dirty()}


def source_hashes() -> dict[str, str]:
    """sha256 (first 16 hex digits) of every source file of the simulator, the inner-loop
    controllers and training: pins the exact code a run used even when it is uncommitted."""
    import hashlib

    root = Path(__file__).resolve().parents[2]
    out = {}
    for pkg in ("formation_env", "baselines", "training"):
        for p in sorted((root / pkg).rglob("*.py")):
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()[:16]
    return out


def run_info(argv: list[str]) -> dict[str, Any]:
    import gymnasium
    import stable_baselines3
    import torch

    import formation_env

    return {
        "formation_env": formation_env.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "git": _git_commit(),
        "source_sha256": source_hashes(),
        "command": ["formation", "train", *argv],
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def write_sidecar(model_zip: str | Path, cfg: dict[str, Any]) -> Path:
    """Write ``<model>.json`` next to ``<model>.zip`` (read by ``formation eval``)."""
    from training.learning.ppo import sidecar

    path = Path(model_zip).with_suffix(".json")
    dump_json(sidecar(cfg), path)
    return path


def _dump_yaml(data: Any, path: Path) -> None:
    import yaml

    write_text_atomic(path, yaml.safe_dump(data, sort_keys=False))


def _copy_atomic(src: str | Path, dst: Path) -> None:
    data = Path(src).read_bytes()
    write_atomic(dst, lambda fh: fh.write(data))


def export_model(src: str | Path, dst: str | Path) -> Path:
    """Copy a saved model without its training-only state (optimiser moments, last
    observations, episode buffers): a small zip that predicts exactly like ``src``, plus
    the sidecar copied from ``src``'s. For shipping under ``training/models/``. Both are
    written atomically (an OSError names the file)."""
    from stable_baselines3 import PPO

    model = PPO.load(src, device="cpu")
    opt = model.policy.optimizer
    model.policy.optimizer = type(opt)(model.policy.parameters(), **opt.defaults)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    save_model(
        model,
        dst,
        exclude=[
            "_last_obs",
            "_last_episode_starts",
            "_last_original_obs",
            "ep_info_buffer",
            "ep_success_buffer",
        ],
    )
    side = Path(src).with_suffix(".json")
    if side.exists():
        _copy_atomic(side, dst.with_suffix(".json"))
    return dst


# ---------------------------------------------------------------------- checkpoints
def save_checkpoint(
    model, out: Path, cfg: dict[str, Any], wall_clock_before: float, segment_start: float
) -> Path:
    """Save model, sidecar and env/RNG state at a rollout boundary
    (training/learning/checkpoints.py)."""
    return checkpoints.save_checkpoint(
        model, out, cfg, wall_clock_before, segment_start, write_sidecar
    )


def load_checkpoint(out: Path, cfg: dict[str, Any]):
    """(model, wall_clock_s) of the newest checkpoint that loads; skipped ones are warned
    about on stderr (training/learning/checkpoints.py)."""
    return checkpoints.load_checkpoint(out, cfg, lambda m: warn("formation train --resume", m))


# ---------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation train", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--config",
        help="run config YAML (training/configs/*.yaml); with --resume "
        "optional (the recorded copy in --out is used)",
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="total SB3 timesteps (follower steps) to reach; default: the config's "
        "train.total_timesteps",
    )
    p.add_argument("--out", default=None, help="output directory (default runs/<config name>)")
    p.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its newest checkpoint"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="training seed N: PPO's seed N and training episode seeds from the "
        "config's env.seed + 100000 N (default: the config's seed, N = 0 "
        "offset); recorded in config.yaml",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="sb3",
        help="sb3 (default: stable-baselines3 PPO on this machine) or rllib "
        "(multi-agent PPO on Ray; `formation train --backend rllib --help`)",
    )
    return p


SEED_STRIDE = 100_000
"""Training seed N starts its episodes at env.seed + N * SEED_STRIDE (disjoint ranges)."""


def with_training_seed(cfg: dict[str, Any], seed: int) -> dict[str, Any]:
    """``cfg`` for training seed ``seed``: PPO's seed, and episode seeds shifted by
    ``seed * SEED_STRIDE`` (every training seed >= TRAIN_SEED, away from evaluation seeds)."""
    out = {**cfg, "seed": int(seed), "env": dict(cfg["env"])}
    out["env"]["seed"] = int(cfg["env"]["seed"]) + SEED_STRIDE * int(seed)
    return out


def _non_train(cfg: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in cfg.items() if k != "train"}


def _load_config(path: str) -> dict[str, Any]:
    """A run config file, resolved against the defaults; UserError naming the file and the
    field otherwise."""
    from formation_env import yamlio
    from training.common.errors import check_run_numbers
    from training.learning.ppo import resolve_run_config

    data = yamlio.load_file(path) or {}
    if not isinstance(data, dict):
        raise UserError(f"{path}: a run config must be a mapping; got {type(data).__name__}")
    check_run_numbers(data, path)
    try:
        return resolve_run_config(data)
    except ValueError as exc:
        raise UserError(f"{path}: {exc}") from None


def check_config(path: str) -> dict[str, Any]:
    """The resolved run config of ``formation train --config path`` after every check that
    runs before training (YAML limits, unknown keys, each field's type and range, the
    scenario with its overrides, the controller); UserError naming the file otherwise.
    Nothing is trained or written."""
    from training.common.errors import check_run_scenario

    cfg = _load_config(path)
    check_run_scenario(cfg, path)
    return cfg


def _prepare(args: argparse.Namespace) -> tuple[dict[str, Any], Path, runlock.RunLock]:
    """The run config, the output folder and its lock (training/common/runlock.py), every user
    error found before any work. The folder is locked before its contents are read when
    it exists, else right after it is created."""
    if args.timesteps is not None and args.timesteps < 1:
        raise UserError(f"--timesteps must be >= 1 (the total to reach); got {args.timesteps}")
    if args.config is None and not args.resume:
        raise UserError("--config is required (unless --resume)")
    given = _load_config(args.config) if args.config else None
    if args.seed is not None:
        if not 0 <= args.seed <= MAX_SEED:
            raise UserError(
                f"--seed must be an integer in [0, {MAX_SEED}] (PPO's seed "
                f"seeds 32-bit generators); got {args.seed}"
            )
        if given is not None:
            given = with_training_seed(given, args.seed)
    out = Path(args.out) if args.out else Path("runs") / (given["name"] if given else "run")
    lock = runlock.acquire(out, "--out") if out.is_dir() else None
    try:
        cfg = _check_folder(args, given, out)
        if lock is None:
            lock = runlock.acquire(out, "--out")
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    return cfg, out, lock


def _check_folder(
    args: argparse.Namespace, given: dict[str, Any] | None, out: Path
) -> dict[str, Any]:
    """The run config for the folder ``out`` (a fresh run, or the recorded one with
    --resume); the folder is created."""
    from training.common.errors import check_run_numbers, check_run_scenario

    if args.resume:
        recorded = out / "config.yaml"
        if not recorded.is_file():
            raise UserError(f"--resume: {recorded} not found (is {out} a run folder?)")
        cfg = _load_config(str(recorded))
        if given is not None and _non_train(given) != _non_train(cfg):
            raise UserError(
                f"--resume: --config differs from the recorded {recorded} outside "
                "the 'train' section; resuming with changed hyper-parameters "
                "would not continue the same run"
            )
        if given is not None:
            cfg["train"] = {**given["train"], "total_timesteps": cfg["train"]["total_timesteps"]}
        if not checkpoints.complete_checkpoints(out):
            partial = [p.name for _, p in list_checkpoints(out)]
            raise UserError(
                f"--resume: no complete checkpoint in {out / 'checkpoints'}"
                + (
                    f" ({', '.join(partial)} lack an env state in this version's "
                    "format: interrupted, or written by an older version as a "
                    "pickle, which is not loaded)"
                    if partial
                    else ""
                )
            )
    else:
        assert given is not None  # --config is required without --resume (checked above)
        cfg = given
        if list_checkpoints(out):
            raise UserError(f"{out} already holds checkpoints; use --resume or another --out")
    if args.timesteps is not None:
        cfg["train"]["total_timesteps"] = int(args.timesteps)
    if args.no_progress:
        cfg["train"]["progress_bar"] = False
    check_run_numbers(cfg, args.config or str(out / "config.yaml"))
    check_run_scenario(cfg, args.config or str(out / "config.yaml"))
    check_output_dir(str(out), "--out")
    return cfg


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    backend = argparse.ArgumentParser(add_help=False)
    backend.add_argument("--backend", choices=BACKENDS, default="sb3")
    known, rest = backend.parse_known_args(argv)
    if known.backend == "rllib":  # multi-agent PPO on Ray (training/learning/rllib_backend.py)
        from training.learning.rllib_backend import main as rllib_main

        return rllib_main(rest)
    args = build_parser().parse_args(argv)
    session: dict[str, Any] = {}  # what _run has reached, for the interruption's report
    lock: runlock.RunLock | None = None
    with interrupts.signals_interrupt():  # SIGINT, SIGTERM -> KeyboardInterrupt
        try:
            try:
                cfg, out, lock = _prepare(args)
                session["out"] = out
                if args.resume:  # before anything is written: a run whose checkpoints all fail
                    model, wall_before = load_checkpoint(out, cfg)
            except (ValueError, OSError) as exc:
                return report("formation train", exc)
            try:
                return _run(
                    args,
                    argv,
                    cfg,
                    out,
                    model if args.resume else None,
                    wall_before if args.resume else 0.0,
                    session,
                )
            except OSError as exc:  # e.g. a full disk: the error names the file
                print(
                    f"formation train: error: {' '.join(str(exc).split())}",
                    file=sys.stderr,
                    flush=True,
                )
                return 1
        except KeyboardInterrupt as exc:
            with interrupts.deferred():  # a second Ctrl-C does not cut the report short
                print(_interrupted(exc, session), file=sys.stderr, flush=True)
            return interrupts.exit_code(exc)
        finally:
            if lock is not None:
                lock.release()


INTERRUPTED_FILE = "summary_interrupted.json"


def _interrupted(exc: BaseException, session: dict[str, Any]) -> str:
    """The one line that reports an interruption; once training started, also
    :data:`INTERRUPTED_FILE` (the partial summary: what the session reached and the
    newest complete checkpoint, the one ``--resume`` continues from)."""
    name = interrupts.signal_name(exc)
    out = session.get("out")
    if session.get("finished"):
        return f"formation train: interrupted by {name} after the run finished ({out})"
    if "model" not in session or out is None:
        return f"formation train: interrupted by {name} before training started"
    newest = checkpoints.complete_checkpoints(out)
    steps, zip_path = newest[-1] if newest else (None, None)
    doc = {
        "name": session["cfg"]["name"],
        "interrupted": True,
        "signal": name,
        "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "session_start": time.strftime(
            "%Y-%m-%dT%H:%M:%S", time.localtime(session["segment_start"])
        ),
        "session_wall_clock_s": round(time.time() - session["segment_start"], 2),
        "timesteps_start": session["start_steps"],
        "timesteps_reached": int(session["model"].num_timesteps),
        "newest_checkpoint": None if zip_path is None else str(zip_path),
        "checkpoint_timesteps": steps,
        "resume": f"formation train --resume --out {out}" if newest else None,
    }
    try:
        dump_json(doc, out / INTERRUPTED_FILE)
    except OSError as err:
        warn("formation train", str(err))
    if zip_path is None:
        return (
            f"formation train: interrupted by {name} at {doc['timesteps_reached']} "
            f"timesteps, before the first checkpoint; {out / INTERRUPTED_FILE}"
        )
    return (
        f"formation train: interrupted by {name} at {doc['timesteps_reached']} timesteps; "
        f"newest complete checkpoint {zip_path.name} ({steps} timesteps); continue with "
        f"formation train --resume --out {out}"
    )


def _run(
    args: argparse.Namespace,
    argv: list[str],
    cfg: dict[str, Any],
    out: Path,
    model: Any,
    wall_before: float,
    session: dict[str, Any],
) -> int:
    """One training session (the model of a resumed run is given); ``session`` records
    how far it got."""
    from training.learning.callbacks import make_callbacks
    from training.learning.ppo import make_model, make_vec_env

    target = int(cfg["train"]["total_timesteps"])
    _dump_yaml(cfg, out / "config.yaml")
    if not args.resume:
        _copy_atomic(args.config, out / "config_source.yaml")
    info = run_info(argv)
    dump_json(
        info,
        out / ("run_info.json" if not args.resume else f"run_info_resume_{int(time.time())}.json"),
    )

    segment_start = time.time()
    if model is None:
        model = make_model(cfg, make_vec_env(cfg), tensorboard_log=str(out / "tb"))
    start_steps = int(model.num_timesteps)
    session.update(model=model, cfg=cfg, segment_start=segment_start, start_steps=start_steps)
    remaining = target - start_steps
    print(
        f"formation train: {cfg['name']} -> {out}; timesteps {start_steps} -> {target}"
        f"{' (resumed)' if args.resume else ''}",
        flush=True,
    )
    if remaining > 0:
        callbacks = make_callbacks(
            out, cfg, start_steps, wall_before, segment_start, save=save_checkpoint
        )
        model.learn(
            total_timesteps=remaining,
            reset_num_timesteps=False,
            callback=callbacks,
            tb_log_name="PPO",
            progress_bar=False,
            log_interval=int(cfg["train"]["log_interval"]),
        )
    with interrupts.deferred():  # the final model and the records: all of them or none
        seconds = time.time() - segment_start
        final, seg = _finish(
            args, cfg, out, model, start_steps, wall_before, seconds, segment_start
        )
        session["finished"] = True
    print(
        f"formation train: done, {seg['timesteps_end']} timesteps; this session "
        f"{seconds:.1f} s, {seg['follower_steps_per_s']} follower-steps/s "
        f"({seg['env_steps_per_s']} env-steps/s); model {final}",
        flush=True,
    )
    return 0


def _finish(
    args: argparse.Namespace,
    cfg: dict[str, Any],
    out: Path,
    model: Any,
    start_steps: int,
    wall_before: float,
    seconds: float,
    segment_start: float,
) -> tuple[Path, dict[str, Any]]:
    """The final model (+ sidecar, VecNormalize statistics), the session's line in
    segments.jsonl and summary.json, each written atomically."""
    import pickle

    end_steps = int(model.num_timesteps)
    final = out / "final_model.zip"
    save_model(model, final)
    write_sidecar(final, cfg)
    vec_norm = model.get_vec_normalize_env()
    if vec_norm is not None:  # as VecNormalize.save writes it
        write_atomic(out / "final_vecnormalize.pkl", lambda fh: pickle.dump(vec_norm, fh))
    f = cfg["env"]  # followers per formation, from the env itself
    followers = model.get_env().num_envs // int(f["num_envs"])
    steps = end_steps - start_steps
    seg = {
        "start": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(segment_start)),
        "resumed": bool(args.resume),
        "timesteps_start": start_steps,
        "timesteps_end": end_steps,
        "wall_clock_s": round(seconds, 2),
        "wall_clock_chain_s": round(wall_before + seconds, 2),
        "follower_steps_per_s": round(steps / max(seconds, 1e-9), 1),
        "env_steps_per_s": round(steps / followers / max(seconds, 1e-9), 1),
        "num_envs": int(f["num_envs"]),
        "followers": followers,
        "torch_threads": int(cfg["train"]["torch_threads"]),
    }
    seg_path = out / "segments.jsonl"
    before = seg_path.read_text() if seg_path.exists() else ""
    if before and not before.endswith("\n"):
        before += "\n"
    write_text_atomic(seg_path, before + json.dumps(seg) + "\n")
    segs = [json.loads(line) for line in seg_path.read_text().splitlines() if line]
    total_wall = sum(s["wall_clock_s"] for s in segs)
    summary = {
        "name": cfg["name"],
        "timesteps": end_steps,
        "env_steps": end_steps // followers,
        "wall_clock_s": round(total_wall, 2),
        # training time along the checkpoint chain that produced this model (a
        # crashed session counts up to its last checkpoint)
        "wall_clock_chain_s": seg["wall_clock_chain_s"],
        "segments": len(segs),
        # rates along that chain (the finished sessions' total would leave out
        # the part of a crashed session up to its last checkpoint)
        "follower_steps_per_s": round(end_steps / max(seg["wall_clock_chain_s"], 1e-9), 1),
        "env_steps_per_s": round(end_steps / followers / max(seg["wall_clock_chain_s"], 1e-9), 1),
        "final_model": str(final),
    }
    dump_json(summary, out / "summary.json")
    (out / INTERRUPTED_FILE).unlink(missing_ok=True)  # an earlier session's, now stale
    return final, seg


if __name__ == "__main__":
    sys.exit(main())
