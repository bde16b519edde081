"""Policies for evaluation: names, saved models and controllers -> how to run them.

A policy is one of

- a reference controller by name (:func:`reference_policies`: every controller of
  :func:`formation_env.registry.controller_names`, this project's ``baselines`` and those
  other installed packages register through the entry-point group
  ``formation_env.controllers``): the env in ``residual`` mode with that inner-loop
  controller and a zero action, so a reference controller and a learned residual policy
  run on exactly the same machinery;
- ``"zero"``: ``torque`` mode with a zero action (the commanded torque is 0; the applied
  torque is then only the faults' bias);
- a saved stable-baselines3 PPO model (``.zip``), loaded lazily, or an RLlib checkpoint
  folder written by ``formation train --backend rllib`` (its shared follower RLModule,
  needs the ``ray`` extra). Its sidecar ``<model>.json`` (:func:`read_model_metadata`)
  decides the action mode and the inner controller; without a sidecar, ``residual`` +
  ``ppc`` is assumed. The policy acts on per-follower observations with parameter
  sharing: observations (B * F, obs) -> actions (B * F, 2), deterministic;
- a policy file (``.json``, written by ``formation calibrate``): a constant reference
  offset (:mod:`training.evaluation.offset_policy`) or the integral outer loop on the reference
  (:mod:`training.evaluation.pi_policy`), both in reference mode (:func:`read_policy_file`); or a
  MAPPO / IPPO actor trained with BenchMARL (``python -m training.learning.marl``), residual mode,
  read with torch only (:mod:`training.evaluation.marl_policy`);
- an :class:`~formation_env.controller.InnerController` instance (residual mode, zero
  action): for tests and user extensions.

:func:`make_policy` turns any of them into a :class:`PolicySpec`; :func:`policy_config`
is the scenario as that policy runs it and :func:`make_sim` its simulator.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

import baselines  # noqa: F401  (registers the reference controllers first, in their order)
from formation_env import registry
from formation_env.config import ACTION_MODES, EnvConfig
from formation_env.core import FormationSim

POLICY_FILE_KINDS = {
    "constant-offset": "training.evaluation.offset_policy",
    "pi-loop": "training.evaluation.pi_policy",
}
"""Kinds of JSON policy file of ``formation calibrate`` -> the module that reads and runs
them (also the kinds a model's ``base_policy`` may be)."""
LEARNED_POLICY_FILE_KINDS = {"marl-mlp": "training.evaluation.marl_policy"}
"""Kinds of JSON policy file of a learned policy (never a ``base_policy``) -> its module;
its file names its ``action_mode``."""
ZERO_POLICY = "zero"
"""The policy name of torque mode with a zero action (not a controller name)."""


def reference_policies() -> tuple[str, ...]:
    """Policy names that mean: residual mode, that inner controller, zero action (every
    registered controller, :func:`formation_env.registry.controller_names`, except
    ``"zero"``, which names the torque-mode policy)."""
    return tuple(n for n in registry.controller_names() if n != ZERO_POLICY)


def policy_names() -> tuple[str, ...]:
    """Every policy given by name: :func:`reference_policies` and ``"zero"``."""
    return (*reference_policies(), ZERO_POLICY)


def check_controller_name(name: Any, where: str) -> str:
    """A registered controller name; ValueError ``"<where>: unknown controller ...;
    registered: ..."`` (one line) otherwise."""
    if not isinstance(name, str) or name not in registry.controller_names():
        raise ValueError(f"{where}: {registry.unknown_message(name)}")
    return name


def __getattr__(name: str) -> tuple[str, ...]:
    """``REFERENCE_POLICIES`` and ``POLICY_NAMES``: the lists of the functions above, read
    when asked (a controller registered later is in them)."""
    if name == "REFERENCE_POLICIES":
        return reference_policies()
    if name == "POLICY_NAMES":
        return policy_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


SIDECAR_KEYS = (
    "action_mode",
    "controller",
    "controller_overrides",
    "scenario",
    "scenario_overrides",
    "vecnormalize",
    "deterministic",
    "base_policy",
)
INTERFACE_PREFIXES = (
    "action.",
    "observation.",
    "sensing.max_obstacles",
    "sensing.max_neighbors",
    "sim.env_dt",
)
"""Sidecar scenario overrides that define a learned policy's interface (action scaling
and saturation, observation layout, policy period) and are therefore imposed on the
evaluated scenario; all other training overrides (episode length, faults, ...) describe
the training task, not the policy, and are ignored (listed in the result)."""


@dataclasses.dataclass
class PolicySpec:
    """How to run one policy.

    Attributes:
        label: name in the results (the policy name or the model path as given).
        action_mode: ``"torque"``, ``"residual"`` or ``"reference"``.
        controller: inner loop for residual mode: None (zero), a baseline name, or an
            InnerController instance.
        controller_overrides: fields of the controller's config (overrides of its factory,
            :func:`formation_env.registry.make_controller`).
        scenario_overrides: dotted config overrides the policy needs (from a sidecar).
        ignored_overrides: sidecar overrides not imposed (training-task settings).
        act: observations (B, F, obs) float32 -> actions (B, F, 2) in [-1, 1]; None means
            the zero action.
        training_config: the scenario a learned model was trained on (from its sidecar's
            ``scenario`` and ``scenario_overrides``), or a policy file's calibration task;
            None when not recorded. An evaluation names every field it differs in
            (:mod:`training.common.config_diff`).
    """

    label: str
    action_mode: str
    controller: Any = None
    controller_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    scenario_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    ignored_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    act: Callable[[np.ndarray], np.ndarray] | None = None
    training_config: EnvConfig | None = None

    @property
    def controller_name(self) -> str | None:
        if self.action_mode == "torque" or self.controller is None:
            return None
        if isinstance(self.controller, str):
            return self.controller
        return type(self.controller).__name__


def sidecar_path(model_path: str | Path) -> Path:
    """``model.zip`` -> ``model.json`` (the metadata written beside a saved model)."""
    p = Path(model_path)
    return p.with_suffix(".json") if p.suffix.lower() == ".zip" else Path(str(p) + ".json")


def read_model_metadata(model_path: str | Path) -> dict[str, Any]:
    """The sidecar of a saved model, with defaults.

    The sidecar ``<model>.json`` (``model.zip`` -> ``model.json``; ``model.zip.json`` is
    accepted too) is a mapping::

        {"action_mode": "residual" | "reference" | "torque",  # default "residual"
         "controller": "ppc" | ... | null,            # inner loop, default "ppc"
         "controller_overrides": {...},               # optional make_controller fields
         "scenario": "default",                       # optional, the training scenario
                                                      #   (informational)
         "scenario_overrides": {"action.residual_scale": 0.2, ...},  # optional, dotted or nested
         "vecnormalize": "vecnormalize.pkl",          # optional: a file in the model's
                                                      #   folder, relative to it
                                                      #   (vecnormalize_path)
         "deterministic": true,                       # optional
         "base_policy": {"kind": "pi-loop", ...}}     # optional: the model's action is
                                                      #   added to this baseline's
                                                      #   (training.evaluation.base_policy)

    Of ``scenario_overrides`` only the keys that define the policy's interface
    (:data:`INTERFACE_PREFIXES`: ``action.*`` except the mode, ``sensing.max_obstacles``,
    ``sim.env_dt``) are imposed on the evaluated scenario (the caller's own overrides
    still win); the rest describe the training task and are ignored. Unknown keys, a
    sidecar that is not JSON and a ``vecnormalize`` outside the model's folder are errors
    naming the sidecar.
    """
    candidates = [sidecar_path(model_path), Path(str(model_path) + ".json")]
    meta: dict[str, Any] = {}
    for c in candidates:
        if c.is_file():
            try:
                meta = json.loads(c.read_text(encoding="utf-8"))
            except json.JSONDecodeError as exc:
                raise ValueError(
                    f"{c}: the model's sidecar is not valid JSON ({exc.msg} at "
                    f"line {exc.lineno}, column {exc.colno})"
                ) from None
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"{c}: the model's sidecar cannot be read ({exc})") from None
            if not isinstance(meta, dict):
                raise ValueError(f"{c}: model metadata must be a JSON object")
            unknown = sorted(set(meta) - set(SIDECAR_KEYS))
            if unknown:
                raise ValueError(f"{c}: unknown key(s) {unknown}; allowed: {list(SIDECAR_KEYS)}")
            meta = {**meta, "_path": str(c)}
            break
    out = {
        "action_mode": "residual",
        "controller": "ppc",
        "controller_overrides": {},
        "scenario_overrides": {},
        "vecnormalize": None,
        "deterministic": True,
        "base_policy": None,
        **meta,
    }
    if out["base_policy"] is not None:
        from training.evaluation import base_policy

        out["base_policy"] = base_policy.check(
            out["base_policy"], f"{meta.get('_path')}: base_policy"
        )
        if out["action_mode"] != "reference":
            raise ValueError(f"{meta.get('_path')}: base_policy needs action_mode 'reference'")
    if out["action_mode"] not in ACTION_MODES:
        raise ValueError(
            f"model metadata action_mode must be one of {ACTION_MODES}; got {out['action_mode']!r}"
        )
    if out["vecnormalize"]:
        vecnormalize_path(out, model_path)  # refused here, before anything runs
    return out


def vecnormalize_path(meta: Mapping[str, Any], model_path: str | Path) -> Path:
    """The VecNormalize statistics a sidecar names (``"vecnormalize"``): a file inside the
    model's folder, given relative to it. An absolute path, a ``..`` that leaves the
    folder or a link that points out of it is refused (ValueError naming the sidecar):
    a model folder from elsewhere must not make evaluation unpickle an arbitrary file."""
    side = meta.get("_path", sidecar_path(model_path))
    name = meta.get("vecnormalize")
    folder = Path(model_path).parent
    rel = Path(name) if isinstance(name, str) and name.strip() else None
    inside = (
        rel is not None
        and not rel.is_absolute()
        and not rel.drive
        and ".." not in rel.parts
        and (folder / rel).resolve().is_relative_to(folder.resolve())
    )
    if not inside:
        raise ValueError(
            f"{side}: vecnormalize must name a file inside the model's folder "
            f"{folder}, relative to it (no absolute path, no '..'); got {name!r}"
        )
    assert rel is not None
    return folder / rel


def _load_sb3(path: Path, meta: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    try:
        from stable_baselines3 import PPO
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "evaluating a saved model needs stable-baselines3: pip install 'formation-env[train]'"
        ) from exc
    model = PPO.load(str(path), device="cpu")
    normalizer = None
    if meta.get("vecnormalize"):
        import pickle

        vn_path = vecnormalize_path(meta, path)  # inside the model's folder
        with open(vn_path, "rb") as fh:
            normalizer = pickle.load(fh)  # a VecNormalize without its venv
    deterministic = bool(meta.get("deterministic", True))
    policy = model.policy
    policy.set_training_mode(False)  # once, not per call as SB3's predict() does

    def act(obs: np.ndarray) -> np.ndarray:
        import torch

        b, f, n = obs.shape
        flat = np.asarray(obs, dtype=np.float32).reshape(b * f, n)
        if normalizer is not None:
            flat = normalizer.normalize_obs(flat).astype(np.float32)
        # One thread: at these batch sizes (B x F rows of a 64-unit MLP) a second thread
        # only waits, and under load it made inference 10x slower in CPU time (measured);
        # the rows are split between threads, so the actions do not depend on it.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.no_grad():
                actions = (
                    policy.get_distribution(torch.as_tensor(flat))
                    .get_actions(deterministic=deterministic)
                    .numpy()
                )
        finally:
            torch.set_num_threads(threads)
        return np.clip(np.asarray(actions, dtype=np.float64).reshape(b, f, 2), -1.0, 1.0)

    if meta.get("base_policy") is not None:
        from training.evaluation import base_policy

        return base_policy.composed(act, meta["base_policy"])
    return act


def _load_rllib(path: Path, meta: dict[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """An RLlib checkpoint folder (``formation train --backend rllib``): its shared
    follower RLModule, (B, F, obs) -> (B, F, 2) (see :mod:`training.learning.rllib_backend`)."""
    from training.learning.rllib_backend import load_policy

    return load_policy(path, deterministic=bool(meta.get("deterministic", True)))


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, val in data.items():
        name = f"{prefix}{key}"
        if isinstance(val, Mapping):
            out.update(_flatten(val, name + "."))
        else:
            out[name] = val
    return out


def split_model_overrides(overrides: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(interface overrides imposed at evaluation, training-task overrides ignored), both
    dotted; ``action.mode`` is never taken from here (``action_mode`` decides)."""
    flat = _flatten(overrides)
    keep = {
        k: v
        for k, v in flat.items()
        if k != "action.mode"
        and any(k == p or (p.endswith(".") and k.startswith(p)) for p in INTERFACE_PREFIXES)
    }
    return keep, {k: v for k, v in flat.items() if k not in keep}


def make_policy(policy: Any, controller_overrides: Mapping[str, Any] | None = None) -> PolicySpec:
    """A policy name, a saved-model path or an InnerController -> :class:`PolicySpec`."""
    ov = dict(controller_overrides or {})
    if isinstance(policy, PolicySpec):
        return policy
    if isinstance(policy, str) and policy in reference_policies():
        return PolicySpec(
            label=policy, action_mode="residual", controller=policy, controller_overrides=ov
        )
    if isinstance(policy, str) and policy == ZERO_POLICY:
        return PolicySpec(label="zero", action_mode="torque")
    if isinstance(policy, (str, Path)) and str(policy).lower().endswith(".json"):
        data, act = read_policy_file(policy)
        return PolicySpec(
            label=str(policy),
            action_mode=data.get("action_mode", "reference"),
            controller=data["controller"],
            controller_overrides=ov,
            scenario_overrides=dict(data["scenario_overrides"]),
            act=act,
            training_config=_task_config(data),
        )
    if isinstance(policy, (str, Path)):
        path = Path(policy)
        rllib = path.is_dir() and (path / "rllib_checkpoint.json").is_file()
        if not rllib and (path.suffix.lower() != ".zip" or not path.is_file()):
            raise ValueError(
                f"policy must be one of {policy_names()}, the path of a saved "
                f"model (.zip) or an RLlib checkpoint folder; got {str(policy)!r}"
                + ("" if path.suffix.lower() != ".zip" else " (file not found)")
            )
        meta = read_model_metadata(path)
        interface, ignored = split_model_overrides(meta["scenario_overrides"])
        return PolicySpec(
            label=str(policy),
            action_mode=meta["action_mode"],
            controller=meta["controller"] if meta["action_mode"] != "torque" else None,
            controller_overrides={**meta["controller_overrides"], **ov},
            scenario_overrides=interface,
            ignored_overrides=ignored,
            act=_load_rllib(path, meta) if rllib else _load_sb3(path, meta),
            training_config=_training_scenario(meta),
        )
    if all(hasattr(policy, a) for a in ("reset", "step", "funnel_violation")):
        return PolicySpec(label=type(policy).__name__, action_mode="residual", controller=policy)
    raise ValueError(
        f"policy must be one of {policy_names()}, a saved model path (.zip) or an "
        f"InnerController; got {policy!r}"
    )


def _training_scenario(meta: Mapping[str, Any]) -> EnvConfig | None:
    """The scenario a model was trained on, from its sidecar (None when it names none or
    it cannot be built any more)."""
    if not isinstance(meta.get("scenario"), str):
        return None
    from formation_env.presets import resolve

    try:
        cfg = resolve(meta["scenario"])
        return cfg.replace(
            **{**_flatten(meta.get("scenario_overrides") or {}), "action.mode": meta["action_mode"]}
        )
    except (ValueError, TypeError, OSError):
        return None


def _task_config(data: Mapping[str, Any]) -> EnvConfig | None:
    """The task a policy file was calibrated on, with its interface overrides (None when
    the file names no known task)."""
    from formation_env.tasks import TASKS

    task = TASKS.get(str(data.get("task")))
    if task is None:
        return None
    try:
        return task.config(
            **{
                **dict(data.get("scenario_overrides") or {}),
                "action.mode": data.get("action_mode", "reference"),
            }
        )
    except (ValueError, TypeError):
        return None


def policy_file_kind(path: str | Path) -> str | None:
    """The ``kind`` of a JSON policy file of :data:`POLICY_FILE_KINDS`, or None (not a
    readable JSON object of a known kind, or no such file)."""
    p = Path(path)
    if p.suffix.lower() != ".json" or not p.is_file():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    kind = data.get("kind") if isinstance(data, dict) else None
    return kind if kind in POLICY_FILE_KINDS or kind in LEARNED_POLICY_FILE_KINDS else None


def read_policy_file(path: str | Path) -> tuple[dict[str, Any], Callable[[np.ndarray], np.ndarray]]:
    """A policy file's checked contents and its actions, obs (B, F, n) -> (B, F, 2);
    ValueError naming the file (and the field) otherwise."""
    import importlib

    kind = policy_file_kind(path)
    if kind is None:
        raise ValueError(
            f"policy file {str(path)!r} not found or not a "
            f"{' or '.join([*POLICY_FILE_KINDS, *LEARNED_POLICY_FILE_KINDS])} policy file "
            "(formation calibrate and python -m training.learning.marl write them)"
        )
    module = importlib.import_module({**POLICY_FILE_KINDS, **LEARNED_POLICY_FILE_KINDS}[kind])
    data = module.read_policy_file(path)
    return data, module.policy_actions(data)


def policy_config(
    spec: PolicySpec, config: EnvConfig, overrides: Mapping[str, Any] | None = None
) -> EnvConfig:
    """The scenario as this policy runs it: sidecar overrides, the action mode, then the
    caller's overrides."""
    cfg = config
    if spec.scenario_overrides:
        cfg = cfg.replace(**spec.scenario_overrides)
    if cfg.action.mode != spec.action_mode:
        cfg = cfg.replace(**{"action.mode": spec.action_mode})
    if overrides:
        cfg = cfg.replace(**dict(overrides))
        if cfg.action.mode != spec.action_mode:
            raise ValueError(
                f"overrides set action.mode = {cfg.action.mode!r} but policy "
                f"{spec.label!r} runs in {spec.action_mode!r} mode"
            )
    return cfg


def make_sim(spec: PolicySpec, cfg: EnvConfig, batch: int) -> FormationSim:
    """The simulator of ``batch`` environments for ``spec`` on ``cfg`` (its inner loop built
    with the spec's controller overrides)."""
    if spec.action_mode == "torque" or spec.controller is None:
        return FormationSim(cfg, batch_size=batch, controller=None)
    if isinstance(spec.controller, str) and spec.controller_overrides:
        from formation_env.core import controller_context

        context = controller_context(cfg)
        built = registry.make_controller(spec.controller, context, **spec.controller_overrides)
        return FormationSim(cfg, batch_size=batch, controller=built)
    return FormationSim(cfg, batch_size=batch, controller=spec.controller)


__all__ = [
    "INTERFACE_PREFIXES",
    "LEARNED_POLICY_FILE_KINDS",
    "POLICY_FILE_KINDS",
    "SIDECAR_KEYS",
    "ZERO_POLICY",
    "PolicySpec",
    "check_controller_name",
    "make_policy",
    "make_sim",
    "policy_config",
    "policy_file_kind",
    "policy_names",
    "read_model_metadata",
    "read_policy_file",
    "reference_policies",
    "sidecar_path",
    "split_model_overrides",
    "vecnormalize_path",
]
# POLICY_NAMES and REFERENCE_POLICIES: module __getattr__ above (read when asked)
