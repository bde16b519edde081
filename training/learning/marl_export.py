"""The export of a trained BenchMARL experiment (:mod:`training.learning.marl`) as a policy file of
``formation eval`` (:mod:`training.evaluation.marl_policy`): the actor MLP's state dict, the JSON
with the task, the network, the action rule and the run's provenance (every setting that
differs from BenchMARL's defaults), and a check that the exported action equals
BenchMARL's deterministic action. Needs BenchMARL (imported inside the functions).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from training.evaluation.marl_policy import ACTION_RULE, ACTIVATIONS, write_policy_file

GROUP = "follower"
"""BenchMARL's agent group of the formation tasks (all followers)."""
EXPORT_CHECK_STEPS = 16
"""Env steps of the rollout whose observations check the export (x 4 environments)."""


def plain(value: Any) -> Any:
    """A config value as JSON data: classes and callables by their qualified name."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    name = getattr(value, "__qualname__", None) or type(value).__qualname__
    return f"{getattr(value, '__module__', '')}.{name}"


def non_default(config: Any, default: Any) -> dict[str, dict[str, Any]]:
    """The fields of dataclass ``config`` that differ from ``default``'s:
    ``{field: {"value": ..., "default": ...}}`` (JSON data)."""
    ours, theirs = dataclasses.asdict(config), dataclasses.asdict(default)
    return {
        k: {"value": plain(v), "default": plain(theirs.get(k))}
        for k, v in ours.items()
        if plain(v) != plain(theirs.get(k))
    }


def configs(algorithm: str) -> tuple[Any, Any, Any]:
    """BenchMARL's default (algorithm config, actor MLP config, critic MLP config)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
    from benchmarl.models.mlp import MlpConfig

    algo = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[algorithm]
    return algo.get_from_yaml(), MlpConfig.get_from_yaml(), MlpConfig.get_from_yaml()


def actor_network(experiment: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The trained actor of ``experiment``'s follower group as (state dict of the MLP,
    the file's ``network``): the one ``MultiAgentMLP`` of the policy, with parameters
    shared over the followers, not centralised, ``Linear``/activation layers only, under
    a ``TanhNormal`` on [-1, 1] without ``tanh_loc`` (what :data:`ACTION_RULE` computes).
    RuntimeError naming what differs otherwise."""
    import torch
    from torchrl.modules import MultiAgentMLP, TanhNormal

    policy = experiment.group_policies[GROUP]
    mlps = [m for m in policy.modules() if isinstance(m, MultiAgentMLP)]
    if len(mlps) != 1:
        raise RuntimeError(f"the policy has {len(mlps)} MultiAgentMLP modules; one expected")
    mlp = mlps[0]
    if not mlp.share_params or mlp.centralized:
        raise RuntimeError("exports an actor with shared parameters, not centralised, only")
    net = mlp.get_stateful_net(copy=True)
    layers = list(net)
    linear, acts = layers[0::2], layers[1::2]
    names = {v: k for k, v in ACTIVATIONS.items()}
    kinds = {type(a).__name__ for a in acts}
    if not all(isinstance(m, torch.nn.Linear) for m in linear) or len(kinds) > 1:
        raise RuntimeError(f"the actor is not Linear/activation layers: {net}")
    if acts and next(iter(kinds)) not in names:
        raise RuntimeError(f"activation {kinds} not one of {sorted(names)}")
    dists = [m for m in policy.modules() if hasattr(m, "distribution_class")]
    if len(dists) != 1 or dists[0].distribution_class is not TanhNormal:
        raise RuntimeError("exports a TanhNormal actor only (use_tanh_normal: True)")
    kwargs = dists[0].distribution_kwargs
    low, high = kwargs.get("low", -1.0), kwargs.get("high", 1.0)
    if kwargs.get("tanh_loc") or not (
        bool((torch.as_tensor(low) == -1.0).all()) and bool((torch.as_tensor(high) == 1.0).all())
    ):
        raise RuntimeError(f"exports TanhNormal on [-1, 1] without tanh_loc only; got {kwargs}")
    network = {
        "input_size": int(linear[0].in_features),
        "hidden_sizes": [int(m.out_features) for m in linear[:-1]],
        "output_size": int(linear[-1].out_features),
        "activation": names[next(iter(kinds))] if acts else "tanh",
    }
    return dict(net.state_dict()), network


def export_check(experiment: Any, policy_file: Path, seed: int) -> dict[str, Any]:
    """BenchMARL's deterministic action (``ExplorationType.DETERMINISTIC``, as its
    evaluation) against the exported policy's, step by step on a rollout of
    :data:`EXPORT_CHECK_STEPS` steps in 4 environments of the task (episode seeds of the
    training range). Returns ``{"observations", "max_abs_difference", "equal"}``."""
    import numpy as np
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from training.evaluation.policies import make_policy

    act = make_policy(str(policy_file)).act
    assert act is not None
    env = experiment.task.get_env_fun(
        num_envs=4, continuous_actions=True, seed=seed, device="cpu"
    )()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(EXPORT_CHECK_STEPS, policy=experiment.policy, break_when_any_done=False)
    env.close()
    obs = td[GROUP, "observation"].numpy()  # (B, T, F, n)
    ref = td[GROUP, "action"].numpy()  # (B, T, F, 2)
    diff = max(
        float(np.abs(act(obs[:, t]) - ref[:, t].astype(np.float64)).max())
        for t in range(obs.shape[1])
    )
    n = int(obs.shape[0] * obs.shape[1])
    return {"observations": n, "max_abs_difference": diff, "equal": diff == 0.0}


def versions() -> dict[str, str | None]:
    """Versions of the libraries of the run."""
    from importlib import metadata

    out: dict[str, str | None] = {}
    for name in ("benchmarl", "torchrl", "tensordict", "torch", "formation-env"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def export(experiment: Any, args: argparse.Namespace, wall_time: float) -> Path:
    """``--out``/policy.pt and policy.json of the trained ``experiment`` (module
    docstring), then the export check; returns the JSON's path."""
    from benchmarl.experiment import ExperimentConfig

    from training.common.jsonio import write_text_atomic
    from training.common.provenance import git_dirty, git_head
    from training.evaluation.policies import split_model_overrides

    state, network = actor_network(experiment)
    task_cfg = dict(experiment.task.config)
    algo, model, critic = configs(args.algorithm)
    frames = int(experiment.total_frames)
    from formation_env.adapters.common import scenario_config

    mode = scenario_config(task_cfg["preset"], task_cfg["overrides"]).action.mode
    data = {
        "action_mode": mode,
        "controller": task_cfg["controller"],
        "task": args.task,
        "task_config": task_cfg,
        "scenario_overrides": split_model_overrides(task_cfg["overrides"])[0],
        "observation_size": network["input_size"],
        "num_followers": len(experiment.group_map[GROUP]),
        "network": network,
        # BenchMARL evaluates under ExplorationType.DETERMINISTIC (benchmarl/experiment/
        # experiment.py, _evaluation_loop); tensordict's ProbabilisticTensorDictModule then
        # returns dist.deterministic_sample, which for torchrl 0.11's TanhNormal
        # (torchrl/modules/distributions/continuous.py) is SafeTanhTransform(loc), i.e.
        # _SafeTanhNoEps in torchrl/modules/distributions/utils.py: tanh clamped to
        # +-(1 - finfo.resolution); no affine map for bounds [-1, 1] (actor_network checks
        # them), no tanh_loc. training.evaluation.marl_policy.deterministic_action computes it.
        "action": {
            "rule": ACTION_RULE,
            "low": -1.0,
            "high": 1.0,
            "source": "BenchMARL's deterministic evaluation action: torchrl 0.11 "
            "TanhNormal.deterministic_sample = clamp(tanh(loc), +-(1 - 1e-6))",
        },
        "algorithm": args.algorithm,
        "seed": int(args.seed),
        "frames": int(args.frames),
        "frames_collected": frames,
        "iterations": int(experiment.n_iters_performed),
        "wall_time_s": wall_time,
        "frames_per_s": frames / wall_time if wall_time > 0 else None,
        "torch_threads": 1,
        "git_commit": git_head(),
        "git_dirty": git_dirty(),
        "versions": versions(),
        "benchmarl": {
            "experiment_folder": Path(experiment.folder_name).name,
            "algorithm_config": plain(dataclasses.asdict(experiment.algorithm_config)),
            "model_config": plain(dataclasses.asdict(experiment.model_config)),
            "critic_model_config": plain(dataclasses.asdict(experiment.critic_model_config)),
            "non_default": {
                "experiment": non_default(experiment.config, ExperimentConfig.get_from_yaml()),
                "algorithm": non_default(experiment.algorithm_config, algo),
                "model": non_default(experiment.model_config, model),
                "critic_model": non_default(experiment.critic_model_config, critic),
            },
        },
    }
    path = write_policy_file(args.out, state, data)
    check = export_check(experiment, path, int(args.seed))
    doc = json.loads(path.read_text(encoding="utf-8"))
    write_text_atomic(path, json.dumps({**doc, "export_check": check}, indent=2) + "\n")
    if not check["equal"]:
        print(
            f"warning: the exported policy's action differs from BenchMARL's by up to "
            f"{check['max_abs_difference']:.3g}",
            file=sys.stderr,
        )
    return path


__all__ = [
    "EXPORT_CHECK_STEPS",
    "GROUP",
    "actor_network",
    "configs",
    "export",
    "export_check",
    "non_default",
    "plain",
    "versions",
]
