"""``formation train --backend rllib --config FILE``: multi-agent PPO on RLlib.

One policy is shared by every follower: RLlib's own PettingZoo wrapper
(:class:`ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv`) over our
:class:`~formation_env.adapters.pettingzoo_env.FormationParallelEnv`, a multi-agent config
whose ``policy_mapping_fn`` maps every ``follower_k`` to the module :data:`POLICY_ID`, RLlib's
new API stack (RLModule, Learner, EnvRunner). Rollout workers (``num_env_runners``) are
Ray actors, so the same run scales from this machine to a cluster (``--address``). The SB3
path (``formation train`` without ``--backend``) stays the default for one machine.

Run config (YAML; every key checked against :data:`DEFAULTS`, unknown keys are errors;
:mod:`training.learning.rllib_config`)::

    name: rllib_tiny
    seed: 1000000            # RLlib's seed: torch, numpy, and env runner k's first
                             # episode (seed + k); later episodes draw their seeds from
                             # that env's generator
    env:      {scenario, scenario_overrides,
               action_mode (residual | reference | torque), controller}
    resources:
      num_cpus: 2            # CPUs of a started local Ray instance (ignored with --address)
      num_env_runners: 0     # rollout actors; 0 samples in the driver process
      num_envs_per_env_runner: 1
      num_cpus_per_env_runner: 1
      torch_threads: 1
    ppo:      keyword arguments of ``PPOConfig.training`` (train_batch_size_per_learner
              [env steps], minibatch_size, num_epochs, lr, gamma, lambda_, clip_param, ...)
    model:    RLModule ``model_config`` (fcnet_hiddens, fcnet_activation, vf_share_layers, ...)
    train:    {iterations, checkpoint_every (iterations), rollout_fragment_length,
               sample_timeout_s: how long an iteration waits for its env runners' samples
               (RLlib's default 60 s drops every sample of an iteration that takes longer,
               as a single env runner on a busy 2-core machine does)}
    init:     zero_action_mean: true sets the action-mean rows of the policy head's last
              layer to exactly zero before training (its log-std rows keep RLlib's init),
              so the fresh deterministic policy outputs 0: in residual mode it IS the inner
              controller and training starts there, as in the SB3 path

Output folder (default ``runs/<name>``)::

    config.yaml        the resolved run config
    run_info.json      versions (ray, torch, gymnasium, formation_env), command
    progress.jsonl     one line per training iteration: env and agent (follower) steps,
                       mean episode return (summed over the followers), seconds
    checkpoint/        the RLlib algorithm checkpoint (``Algorithm.save_to_path``), replaced
                       atomically every ``checkpoint_every`` iterations and at the end
    checkpoint.json    the evaluation sidecar (as SB3's ``<model>.json``): action mode,
                       inner controller, scenario and its overrides

``formation eval --policy runs/<name>/checkpoint`` loads the shared RLModule from the
checkpoint (no Ray cluster is started) and runs it deterministically (the mean of its
Gaussian, clipped to [-1, 1], as RLlib does for a [-1, 1] box) on the batched
(B * F, obs) observations: the same machinery as every other policy. ``--resume``
restores the checkpoint and trains on to ``--iterations``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from training.common.jsonio import dump_json, finite_or_none
from training.learning.rllib_config import (
    DEFAULTS,
    env_overrides,
    load_config,
    resolve_config,
    sidecar,
)

POLICY_ID = "shared_follower"
"""The one RLModule every follower agent maps to."""
ENV_NAME = "formation_parallel_v0"
CHECKPOINT_DIR = "checkpoint"
MODULE_SUBPATH = ("learner_group", "learner", "rl_module")
"""Where an algorithm checkpoint keeps its RLModules (``<checkpoint>/<...>/<module id>``)."""


# --------------------------------------------------------------------------- RLlib
def make_env(cfg: Mapping[str, Any]):
    """RLlib's ParallelPettingZooEnv over a FormationParallelEnv of the run's scenario."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from formation_env.adapters.pettingzoo_env import FormationParallelEnv

    env = cfg["env"]
    controller = env["controller"] if env["action_mode"] != "torque" else None
    return ParallelPettingZooEnv(
        FormationParallelEnv(env["scenario"], controller=controller, **env_overrides(cfg))
    )


def _map_to_shared(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    return POLICY_ID


def algorithm_config(cfg: Mapping[str, Any]):
    """The ``PPOConfig``: multi-agent, one shared module, workers sized by ``resources``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    run = copy.deepcopy(dict(cfg))
    register_env(ENV_NAME, lambda _ctx: make_env(run))
    res, train = cfg["resources"], cfg["train"]
    return (
        PPOConfig()
        .environment(ENV_NAME)
        .framework("torch")
        .env_runners(
            num_env_runners=res["num_env_runners"],
            num_envs_per_env_runner=res["num_envs_per_env_runner"],
            num_cpus_per_env_runner=res["num_cpus_per_env_runner"],
            rollout_fragment_length=train["rollout_fragment_length"],
            sample_timeout_s=float(train["sample_timeout_s"]),
        )
        .learners(num_learners=0)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=_map_to_shared)
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={
                    POLICY_ID: RLModuleSpec(model_config=copy.deepcopy(dict(cfg["model"])))
                }
            )
        )
        .training(**copy.deepcopy(dict(cfg["ppo"])))
        .debugging(seed=int(cfg["seed"]))
    )


def zero_action_mean(algo: Any) -> None:
    """Zero the action-mean part (the first half of the outputs: RLlib's diagonal Gaussian
    inputs are [mean, log_std]) of the shared module's policy head, in the learner, then
    copy the weights to every env runner (local and remote)."""
    import torch

    def zero(learner: Any) -> None:
        head = learner.module[POLICY_ID].pi
        last = [m for m in head.modules() if isinstance(m, torch.nn.Linear)][-1]
        n = last.out_features // 2
        with torch.no_grad():
            last.weight[:n].zero_()
            last.bias[:n].zero_()

    algo.learner_group.foreach_learner(zero)
    algo.env_runner_group.sync_weights(
        from_worker_or_learner_group=algo.learner_group, inference_only=True
    )


def _connect(address: str | None, num_cpus: int) -> None:
    """Start a local Ray instance or join ``address``, keeping the SIGINT / SIGTERM
    handlers of :func:`training.common.interrupts.signals_interrupt` (``ray.init`` would install
    its own; see :func:`training.common.interrupts.library_start`). A signal while a local
    instance starts takes effect once it is up."""
    import ray

    from training.common import interrupts

    try:  # what ray.init installs its Python SIGTERM handler with (Ray 2.6x)
        import ray._private.utils as ray_utils

        setters: list[tuple[Any, str]] = [(ray_utils, "set_sigterm_handler")]
    except ImportError:  # another Ray: its handler is replaced once ray.init returns
        setters = []

    with interrupts.library_start(hold=address is None, setters=setters):
        if address is None:
            ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
        else:
            ray.init(address=address)


def save_checkpoint(algo: Any, out: Path, cfg: Mapping[str, Any]) -> Path:
    """Write ``out/checkpoint`` (replacing the previous one only once the new one is
    complete) and its sidecar ``out/checkpoint.json``; SIGINT / SIGTERM meanwhile wait for
    its end (:func:`training.common.interrupts.deferred`)."""
    from training.common import interrupts

    final = out / CHECKPOINT_DIR
    tmp, old = out / (CHECKPOINT_DIR + ".tmp"), out / (CHECKPOINT_DIR + ".old")
    with interrupts.deferred():
        for p in (tmp, old):
            shutil.rmtree(p, ignore_errors=True)
        algo.save_to_path(str(tmp.resolve()))
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
        side = out / (CHECKPOINT_DIR + ".json")
        dump_json(sidecar(cfg), side)
    return final


def _iteration_record(result: Mapping[str, Any], seconds: float) -> dict[str, Any]:
    runners = result.get("env_runners", {}) or {}
    num = finite_or_none
    return {
        "iteration": int(result.get("training_iteration", 0)),
        "env_steps": num(
            result.get(
                "num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime")
            )
        ),
        "agent_steps": num(sum((runners.get("num_agent_steps_sampled_lifetime") or {}).values())),
        # summed over the followers, as RLlib reports a multi-agent episode's return
        "episode_return_mean": num(runners.get("episode_return_mean")),
        "episode_len_mean": num(runners.get("episode_len_mean")),
        "seconds": round(seconds, 3),
    }


def train(
    cfg: Mapping[str, Any],
    out: str | Path,
    iterations: int | None = None,
    resume: bool = False,
    address: str | None = None,
    session: dict[str, Any] | None = None,
) -> Path:
    """Train to ``iterations`` (default the config's) and return the checkpoint folder.

    ``session`` (optional) is kept up to date for an interruption's report: ``target``,
    ``iteration`` (the last one finished) and ``saved`` (the iteration in ``checkpoint/``).
    Ray is shut down at the end, also when interrupted (SIGINT / SIGTERM inside
    :func:`training.common.interrupts.signals_interrupt`) or failed.
    """
    import ray
    import torch

    from training.common import interrupts

    out = Path(out)
    state: dict[str, Any] = {} if session is None else session
    target = int(iterations or cfg["train"]["iterations"])
    state["target"] = target
    torch.set_num_threads(int(cfg["resources"]["torch_threads"]))
    started = not ray.is_initialized()  # this call starts Ray, so it shuts it down
    algo = None
    try:
        if started:
            _connect(address, int(cfg["resources"]["num_cpus"]))
        algo = algorithm_config(cfg).build_algo()
        interrupts.reclaim()  # in case building the algorithm installed handlers of its own
        if resume:
            algo.restore_from_path(str((out / CHECKPOINT_DIR).resolve()))
            state["saved"] = algo.iteration
        elif cfg["init"]["zero_action_mean"]:
            zero_action_mean(algo)
        every = int(cfg["train"]["checkpoint_every"])
        saved = algo.iteration
        state["iteration"] = saved
        while algo.iteration < target:
            t0 = time.perf_counter()
            result = algo.train()
            rec = _iteration_record(result, time.perf_counter() - t0)
            with interrupts.deferred():  # the progress line: all of it or none
                with open(out / "progress.jsonl", "a") as fh:
                    fh.write(json.dumps(rec) + "\n")
                state["iteration"] = algo.iteration
            print(
                f"formation train (rllib): iteration {rec['iteration']}/{target}, "
                f"{rec['env_steps']} env steps, mean return {rec['episode_return_mean']}, "
                f"{rec['seconds']:.1f} s",
                flush=True,
            )
            if algo.iteration - saved >= every:
                with interrupts.deferred():  # the checkpoint and its record: both or neither
                    save_checkpoint(algo, out, cfg)
                    saved = state["saved"] = algo.iteration
        if saved != algo.iteration or not (out / CHECKPOINT_DIR).exists():
            with interrupts.deferred():
                save_checkpoint(algo, out, cfg)
                state["saved"] = algo.iteration
    finally:
        with interrupts.deferred():  # a second signal waits until Ray is shut down
            try:
                if algo is not None:
                    algo.stop()
            finally:
                if started:
                    ray.shutdown()
    return out / CHECKPOINT_DIR


def _run_info(argv: list[str]) -> dict[str, Any]:
    import gymnasium
    import ray
    import torch

    import formation_env
    from training.common.provenance import git_commit

    return {
        "backend": "rllib",
        "formation_env": formation_env.__version__,
        "ray": ray.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "git_commit": git_commit(),
        "command": ["formation", "train", "--backend", "rllib", *argv],
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


# --------------------------------------------------------------------------- evaluation
def is_checkpoint(path: str | Path) -> bool:
    """An RLlib algorithm checkpoint folder?"""
    return (Path(path) / "rllib_checkpoint.json").is_file()


def load_policy(path: str | Path, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """The shared follower policy of a checkpoint: observations (B, F, obs) float32 ->
    actions (B, F, 2) in [-1, 1]. Deterministic: the action distribution's mode (the
    Gaussian mean); otherwise a sample (from torch's global generator)."""
    import torch
    from ray.rllib.core import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    folder = Path(path).joinpath(*MODULE_SUBPATH, POLICY_ID)
    if not folder.is_dir():
        raise ValueError(
            f"{path}: no RLModule {POLICY_ID!r} under {'/'.join(MODULE_SUBPATH)} "
            "(not a checkpoint of `formation train --backend rllib`?)"
        )
    module = RLModule.from_checkpoint(str(folder.resolve()))
    dist_cls = module.get_inference_action_dist_cls()

    def act(obs: np.ndarray) -> np.ndarray:
        b, f, n = obs.shape
        flat = torch.from_numpy(np.ascontiguousarray(obs.reshape(b * f, n), dtype=np.float32))
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: flat})
            dist = dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
            action: Any = (dist.to_deterministic() if deterministic else dist).sample()
        return np.clip(np.asarray(action, dtype=np.float64).reshape(b, f, 2), -1.0, 1.0)

    return act


# --------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="formation train --backend rllib",
        description="Multi-agent PPO (one policy shared by the "
        "followers) on RLlib; see docs/scaleout.md.",
    )
    p.add_argument(
        "--config",
        help="run config YAML (training/configs/rllib_*.yaml); with "
        "--resume optional (the recorded copy in --out is used)",
    )
    p.add_argument("--out", default=None, help="output folder (default runs/<name>)")
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="total training iterations to reach (default: train.iterations)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="restore --out/checkpoint and train on to --iterations",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join (auto, HOST:PORT, ray://HOST:10001); default: a "
        "local instance with resources.num_cpus",
    )
    p.add_argument("--no-progress", action="store_true", help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    """``formation train --backend rllib``. SIGINT and SIGTERM (training/common/interrupts.py;
    Ray's own SIGTERM handlers are replaced) end it with one line on stderr, the newest
    complete checkpoint kept, Ray shut down and exit code 130 / 143."""
    from training.common import interrupts

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    session: dict[str, Any] = {}  # what the run has reached, for the interruption's report
    with interrupts.signals_interrupt():  # SIGINT, SIGTERM -> KeyboardInterrupt
        try:
            return _main(args, argv, session)
        except KeyboardInterrupt as exc:
            print(_interrupted(exc, session), file=sys.stderr, flush=True)
            return interrupts.exit_code(exc)


def _interrupted(exc: BaseException, session: Mapping[str, Any]) -> str:
    """The one line that reports an interruption: where the run got to, what
    ``checkpoint/`` holds and the command that continues it."""
    from training.common import interrupts

    head = f"formation train (rllib): interrupted by {interrupts.signal_name(exc)}"
    out = session.get("out")
    if out is None or "iteration" not in session:
        return f"{head} before training started"
    ckpt = out / CHECKPOINT_DIR
    held = (
        f"{ckpt} holds iteration {session['saved']}"
        if session.get("saved") is not None and is_checkpoint(ckpt)
        else "no checkpoint was written yet"
    )
    return f"{head} after iteration {session['iteration']} of {session['target']}; {held}" + (
        f"; continue: formation train --backend rllib --resume --out {out} "
        f"--iterations {session['target']}"
        if is_checkpoint(ckpt)
        else ""
    )


def _main(args: argparse.Namespace, argv: list[str], session: dict[str, Any]) -> int:
    try:
        import ray  # noqa: F401
    except ImportError:
        print(
            "formation train --backend rllib: needs Ray: pip install 'formation-env[ray]'",
            file=sys.stderr,
        )
        return 2
    import yaml

    if args.config is None and not args.resume:
        raise SystemExit("formation train --backend rllib: --config is required (unless --resume)")
    given = load_config(args.config) if args.config else None
    out = Path(args.out) if args.out else Path("runs") / (given["name"] if given else "rllib")
    if args.resume:
        recorded = out / "config.yaml"
        if not (out / CHECKPOINT_DIR).exists() or not recorded.exists():
            raise SystemExit(f"formation train --resume: no checkpoint in {out}")
        cfg = resolve_config(yaml.safe_load(recorded.read_text()))
        if given is not None and {k: v for k, v in given.items() if k != "train"} != {
            k: v for k, v in cfg.items() if k != "train"
        }:
            raise SystemExit(
                "formation train --resume: --config differs from the recorded "
                f"{recorded} (other than train.*)"
            )
    else:
        assert given is not None
        cfg = given
        if (out / CHECKPOINT_DIR).exists():
            raise SystemExit(
                f"formation train: {out} already holds a run; use --resume or another --out"
            )
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        dump_json(_run_info(argv), out / "run_info.json")
    session["out"] = out
    t0 = time.perf_counter()
    ckpt = train(
        cfg,
        out,
        iterations=args.iterations,
        resume=args.resume,
        address=args.address,
        session=session,
    )
    print(
        f"formation train (rllib): done in {time.perf_counter() - t0:.1f} s; checkpoint "
        f"{ckpt} (evaluate: formation eval --policy {ckpt} --scenario ...)",
        flush=True,
    )
    return 0


__all__ = [
    "CHECKPOINT_DIR",
    "DEFAULTS",
    "ENV_NAME",
    "MODULE_SUBPATH",
    "POLICY_ID",
    "algorithm_config",
    "build_parser",
    "is_checkpoint",
    "load_config",
    "load_policy",
    "main",
    "make_env",
    "resolve_config",
    "save_checkpoint",
    "sidecar",
    "train",
    "zero_action_mean",
]


if __name__ == "__main__":
    sys.exit(main())
