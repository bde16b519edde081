"""A MAPPO / IPPO policy trained with BenchMARL (:mod:`training.learning.marl`) as a policy of
``formation eval``: torch only (no BenchMARL, no TorchRL at evaluation).

``python -m training.learning.marl train ... --out DIR`` exports the trained actor as two files:

- ``DIR/policy.pt``: a plain torch state dict of the actor MLP alone (``0.weight``,
  ``0.bias``, ``2.weight``, ... of ``Linear, act, Linear, act, ..., Linear``), read with
  ``torch.load(weights_only=True)``;
- ``DIR/policy.json``: the policy file ``formation eval --policy DIR/policy.json`` runs
  (kind :data:`KIND`, version :data:`VERSION`)::

    {"kind": "marl-mlp", "version": 1, "weights": "policy.pt",
     "action_mode": "residual", "controller": "ppc",   # or "reference" (--set)
     "task": "faults-heavy", "task_config": {...},      # BenchMARL's task.config
     "scenario_overrides": {},        # the task's interface overrides, imposed at eval
     "observation_size": 30,
     "network": {"input_size": 30, "hidden_sizes": [256, 256], "output_size": 4,
                 "activation": "tanh"},
     "action": {"rule": "tanh-of-loc", "low": -1.0, "high": 1.0},
     "algorithm": "mappo", "seed": 0, "frames": ..., ...}   # provenance (training.learning.marl)

The policy acts on every follower with the same parameters (BenchMARL's
``share_policy_params``), deterministically, in the interface it was trained in: the
recorded action mode (the task's default ``residual``: a torque residual in [-1, 1] per
wheel on the recorded inner controller, the PPC; or ``reference`` with ``--set
action.mode=reference``: the commanded reference offsets) and the recorded
``scenario_overrides`` (the interface fields of the run's ``--set``). Observations (B,
F, n) float32 -> network output (B, F, 4) -> ``loc`` = the first half of the last axis
(B, F, 2) -> the action :func:`deterministic_action`. That is BenchMARL's deterministic
action (its evaluation runs the policy under ``ExplorationType.DETERMINISTIC``): MAPPO's
and IPPO's actor is a ``ProbabilisticActor`` over ``TanhNormal(loc, scale, low, high)``
(benchmarl 1.5.2, ``algorithms/mappo.py`` and ``ippo.py``, ``use_tanh_normal: True``),
``loc`` and ``scale`` split from the output by ``NormalParamExtractor`` (tensordict
0.11, ``loc, scale = tensor.chunk(2, -1)``); tensordict's
``ProbabilisticTensorDictModule`` returns ``dist.deterministic_sample`` under
DETERMINISTIC, which for torchrl 0.11's ``TanhNormal``
(``torchrl/modules/distributions/continuous.py``) is its transforms applied to the base
normal's mean ``loc``: ``SafeTanhTransform``, i.e. ``tanh(loc)`` clamped to ``+-(1 -
finfo(float32).resolution)`` (``_SafeTanhNoEps`` in
``torchrl/modules/distributions/utils.py``), with no affine map for bounds [-1, 1] and
no ``tanh_loc`` rescaling (off by default). ``tests/train/test_marl.py`` checks the
equality.

Every field is checked when the file is read (:func:`read_policy_file`): ValueError naming
the file and the field for another kind or version, a missing key, weights whose names or
shapes do not match the network, an unknown task, or a task whose env's observation size
is not the network's; an observation of another size at evaluation is refused too.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

KIND = "marl-mlp"
"""The ``kind`` of the policy file
(:data:`training.evaluation.policies.LEARNED_POLICY_FILE_KINDS`)."""
VERSION = 1
"""The version of the policy file's layout this module reads and writes."""
POLICY_FILE = "policy.json"
WEIGHTS_FILE = "policy.pt"
ACTION_RULE = "tanh-of-loc"
"""``action = clamp(tanh(loc), -(1 - eps), 1 - eps)``, ``loc`` the first half of the output,
``eps = torch.finfo(float32).resolution`` (1e-6): TorchRL 0.11's ``TanhNormal``
deterministic sample for bounds [-1, 1] (module docstring)."""
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
"""Activation names of the file -> ``torch.nn`` classes (default arguments)."""
REQUIRED_KEYS = (
    "kind",
    "version",
    "weights",
    "action_mode",
    "controller",
    "task",
    "task_config",
    "scenario_overrides",
    "observation_size",
    "network",
    "action",
)
"""Keys every policy file has (the others are provenance, not read at evaluation)."""
NETWORK_KEYS = ("input_size", "hidden_sizes", "output_size", "activation")
ACTION_SIZE = 2
"""Wheel torques per follower (the network outputs ``loc`` and ``scale`` of each)."""


def deterministic_action(output: Any) -> Any:
    """The action of the network's output: ``loc`` = the first half of the last axis,
    then ``tanh`` clamped to ``+-(1 - finfo(dtype).resolution)`` (:data:`ACTION_RULE`).

    Args:
        output: torch tensor (..., 2 * A), the MLP's output (``loc`` then ``scale``).

    Returns:
        torch tensor (..., A), in [-1, 1] (torque residuals, action units).
    """
    import torch

    loc = output[..., : output.shape[-1] // 2]
    lim = 1.0 - torch.finfo(loc.dtype).resolution
    return loc.tanh().clamp(-lim, lim)


def build_network(network: Mapping[str, Any]) -> Any:
    """The actor MLP of a file's ``network``: ``Linear(input, h1), act, ..., Linear(hk,
    output)`` as a ``torch.nn.Sequential`` (BenchMARL's ``MlpConfig`` with ``num_cells`` =
    ``hidden_sizes``, no normalisation layers), float32, on the CPU."""
    import torch

    sizes = [network["input_size"], *network["hidden_sizes"], network["output_size"]]
    activation = getattr(torch.nn, ACTIVATIONS[network["activation"]])
    layers: list[Any] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(torch.nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(activation())
    return torch.nn.Sequential(*layers)


def expected_shapes(network: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """The state dict's names -> shapes of :func:`build_network`'s MLP (module index 2 k
    for the k-th Linear layer)."""
    sizes = [network["input_size"], *network["hidden_sizes"], network["output_size"]]
    out: dict[str, tuple[int, ...]] = {}
    for k, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        out[f"{2 * k}.weight"] = (n_out, n_in)
        out[f"{2 * k}.bias"] = (n_out,)
    return out


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _check_network(network: Any, where: str) -> dict[str, Any]:
    if not isinstance(network, Mapping):
        raise ValueError(f"{where}: network must be a mapping of {list(NETWORK_KEYS)}")
    missing = [k for k in NETWORK_KEYS if k not in network]
    if missing:
        raise ValueError(f"{where}: network lacks the key(s) {missing}")
    for key in ("input_size", "output_size"):
        if not _positive_int(network[key]):
            raise ValueError(
                f"{where}: network.{key} must be an integer >= 1; got {network[key]!r}"
            )
    hidden = network["hidden_sizes"]
    if not isinstance(hidden, list) or not all(_positive_int(h) for h in hidden):
        raise ValueError(
            f"{where}: network.hidden_sizes must be a list of integers >= 1; got {hidden!r}"
        )
    if network["activation"] not in ACTIVATIONS:
        raise ValueError(
            f"{where}: network.activation must be one of {sorted(ACTIVATIONS)}; "
            f"got {network['activation']!r}"
        )
    if network["output_size"] != 2 * ACTION_SIZE:
        raise ValueError(
            f"{where}: network.output_size must be {2 * ACTION_SIZE} (loc and scale of "
            f"{ACTION_SIZE} wheel torques); got {network['output_size']!r}"
        )
    return dict(network)


def _check_action(action: Any, where: str) -> dict[str, Any]:
    if not isinstance(action, Mapping) or action.get("rule") != ACTION_RULE:
        got = action.get("rule") if isinstance(action, Mapping) else action
        raise ValueError(f"{where}: action.rule must be {ACTION_RULE!r}; got {got!r}")
    if action.get("low", -1.0) != -1.0 or action.get("high", 1.0) != 1.0:
        raise ValueError(
            f"{where}: action bounds must be [-1, 1] (the env's torque residuals); got "
            f"[{action.get('low')!r}, {action.get('high')!r}]"
        )
    return dict(action)


def weights_path(data: Mapping[str, Any], path: str | Path) -> Path:
    """The weights file a policy file names: a file name inside the policy file's folder
    (no folder part, no ``..``); ValueError naming the file otherwise."""
    name = data.get("weights")
    rel = Path(name) if isinstance(name, str) and name.strip() else None
    if rel is None or rel.is_absolute() or rel.drive or len(rel.parts) != 1 or rel.name == "..":
        raise ValueError(
            f"{path}: weights must name a file in the policy file's folder (a file name "
            f"such as {WEIGHTS_FILE!r}); got {name!r}"
        )
    return Path(path).parent / rel


def task_observation_size(data: Mapping[str, Any], where: str) -> int:
    """Features of a follower's observation in the env the policy was trained in (its task
    config's preset and overrides, the recorded action mode and inner controller)."""
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset
    from formation_env.tasks import TASKS

    if data["task"] not in TASKS:
        raise ValueError(f"{where}: task must be one of {sorted(TASKS)}; got {data['task']!r}")
    tc = data["task_config"]
    if not isinstance(tc, Mapping) or not isinstance(tc.get("preset"), str):
        raise ValueError(f"{where}: task_config must be a mapping with a preset name")
    overrides = tc.get("overrides") or {}
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{where}: task_config.overrides must be a mapping")
    try:
        cfg = get_preset(tc["preset"], **dict(overrides))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: task_config does not build a scenario ({exc})") from None
    if cfg.action.mode != data["action_mode"]:
        raise ValueError(
            f"{where}: action_mode {data['action_mode']!r} is not the task's ({cfg.action.mode!r})"
        )
    if tc.get("controller", data["controller"]) != data["controller"]:
        raise ValueError(
            f"{where}: controller {data['controller']!r} is not the task config's "
            f"({tc.get('controller')!r})"
        )
    return int(FormationSim(cfg, batch_size=1, controller=data["controller"]).obs_size)


def check_policy_data(data: Any, where: str) -> dict[str, Any]:
    """A policy file's content, checked (ValueError naming ``where`` and the field): kind,
    version, required keys, network, action rule, an action mode, an inner controller that
    exists, and a task whose observation size is the recorded one and the network's
    input. The weights are checked by :func:`load_network`."""
    from formation_env.config import ACTION_MODES
    from training.evaluation.policies import check_controller_name, split_model_overrides

    if not isinstance(data, dict):
        raise ValueError(f"{where}: a policy file must be a JSON object")
    if data.get("kind") != KIND:
        raise ValueError(f"{where}: not a {KIND} policy file (kind must be {KIND!r})")
    if data.get("version") != VERSION:
        raise ValueError(
            f"{where}: {KIND} policy file version {data.get('version')!r}; this reader "
            f"reads version {VERSION}"
        )
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"{where}: the policy file lacks the key(s) {missing}")
    data = dict(data)
    data["network"] = _check_network(data["network"], where)
    data["action"] = _check_action(data["action"], where)
    if data["action_mode"] not in ACTION_MODES:
        raise ValueError(
            f"{where}: action_mode must be one of {ACTION_MODES}; got {data['action_mode']!r}"
        )
    if data["controller"] is not None:
        check_controller_name(data["controller"], f"{where}: controller")
    over = data["scenario_overrides"]
    if not isinstance(over, dict):
        raise ValueError(f"{where}: scenario_overrides must be a mapping of dotted overrides")
    other = sorted(split_model_overrides(over)[1])
    if other:  # imposed on the evaluated scenario: the policy's interface only
        raise ValueError(
            f"{where}: scenario_overrides may set interface fields only "
            f"(training.evaluation.policies.INTERFACE_PREFIXES); got {other}"
        )
    n = data["observation_size"]
    if not _positive_int(n) or n != data["network"]["input_size"]:
        raise ValueError(
            f"{where}: observation_size {n!r} is not the network's input_size "
            f"{data['network']['input_size']!r}"
        )
    env_n = task_observation_size(data, where)
    if env_n != n:
        raise ValueError(
            f"{where}: the network takes observations of {n} features, but task "
            f"{data['task']!r} with its task_config gives {env_n}"
        )
    return data


def read_policy_file(path: str | Path) -> dict[str, Any]:
    """A policy file's checked content (:func:`check_policy_data`), with ``_path`` (the
    file, for the weights beside it); ValueError naming the file otherwise."""
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot be read ({exc})") from None
    data = check_policy_data(data, str(p))
    weights_path(data, p)  # refused here, before anything runs
    return {**data, "_path": str(p)}


def load_network(data: Mapping[str, Any]) -> Any:
    """The actor MLP of a read policy file (:func:`read_policy_file`), its weights loaded
    with ``torch.load(weights_only=True)`` and checked name by name and shape by shape
    (ValueError naming the weights file otherwise); in eval mode, no gradients."""
    import torch

    where = data.get("_path", POLICY_FILE)
    wpath = weights_path(data, where)
    if not wpath.is_file():
        raise ValueError(f"{where}: weights file {wpath} not found")
    try:
        state = torch.load(wpath, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated file, a pickle with more than tensors, ...
        raise ValueError(f"{wpath}: not a torch state dict ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, Mapping) or not all(
        isinstance(v, torch.Tensor) for v in state.values()
    ):
        raise ValueError(f"{wpath}: must hold a state dict (parameter name -> tensor)")
    shapes = expected_shapes(data["network"])
    missing = sorted(set(shapes) - set(state))
    unexpected = sorted(set(state) - set(shapes))
    if missing or unexpected:
        raise ValueError(
            f"{wpath}: the weights do not match the network of {where}: missing "
            f"{missing}, unexpected {unexpected}"
        )
    wrong = [
        f"{k} {tuple(state[k].shape)} (expected {s})"
        for k, s in shapes.items()
        if tuple(state[k].shape) != s
    ]
    if wrong:
        raise ValueError(f"{wpath}: shapes do not match the network of {where}: {'; '.join(wrong)}")
    bad = [k for k, v in state.items() if not bool(torch.isfinite(v).all())]
    if bad:
        raise ValueError(f"{wpath}: non-finite weights in {bad}")
    net = build_network(data["network"])
    net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    net.eval()
    for param in net.parameters():
        param.requires_grad_(False)
    return net


def policy_actions(data: Mapping[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The actions of a read policy file: observations (B, F, n) float32 -> actions (B, F, 2)
    float64 in [-1, 1] (in the recorded action mode), every follower through the same
    network, deterministic. An observation of another size than the network's input is a
    ValueError naming the policy file."""
    import torch

    net = load_network(data)
    n = int(data["network"]["input_size"])
    where = data.get("_path", POLICY_FILE)

    def act(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 3 or x.shape[-1] != n:
            raise ValueError(
                f"{where}: the policy takes observations (B, F, {n}) (task "
                f"{data['task']!r}); the evaluated scenario gives {tuple(x.shape)}: "
                "evaluate it on a scenario with the training task's observation layout"
            )
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # rows of a small MLP: a second thread only waits
        try:
            with torch.no_grad():
                action = deterministic_action(net(torch.from_numpy(np.ascontiguousarray(x))))
        finally:
            torch.set_num_threads(threads)
        return action.numpy().astype(np.float64)

    return act


def write_policy_file(
    folder: str | Path, state_dict: Mapping[str, Any], data: Mapping[str, Any]
) -> Path:
    """``folder/policy.pt`` (``state_dict``, tensors) and ``folder/policy.json`` (``data``
    with ``kind``, ``version`` and ``weights`` set), each written atomically; the JSON is
    checked as :func:`read_policy_file` will read it and the weights loaded back. Returns
    the JSON's path."""
    import torch

    from training.common.atomic import write_atomic
    from training.common.jsonio import jsonable, write_text_atomic

    folder = Path(folder)
    doc = {"kind": KIND, "version": VERSION, "weights": WEIGHTS_FILE, **dict(data)}
    doc.update(kind=KIND, version=VERSION, weights=WEIGHTS_FILE)
    state = {k: v.detach().cpu().clone().contiguous() for k, v in state_dict.items()}
    write_atomic(folder / WEIGHTS_FILE, lambda fh: torch.save(state, fh))
    text = json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n"
    path = write_text_atomic(folder / POLICY_FILE, text)
    load_network(read_policy_file(path))
    return path


__all__ = [
    "ACTION_RULE",
    "ACTIVATIONS",
    "KIND",
    "POLICY_FILE",
    "REQUIRED_KEYS",
    "VERSION",
    "WEIGHTS_FILE",
    "build_network",
    "check_policy_data",
    "deterministic_action",
    "expected_shapes",
    "load_network",
    "policy_actions",
    "read_policy_file",
    "task_observation_size",
    "weights_path",
]
