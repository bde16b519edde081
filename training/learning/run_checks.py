"""Type and range of every field of an SB3 run config (training/learning/ppo.py).

:func:`check_run_fields` checks the fields present in a run config, raw (as read from a
file, before the defaults are filled in) or resolved, and raises one ``ValueError`` line
naming the dotted field and what it allows: ``ppo.gamma must be a number in (0, 1];
got 5``. Whole floats in integer fields (``1e6``) become ints, in place.
:func:`check_device` refuses a device this machine does not have (a run asking for CUDA
does not silently train on the CPU).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from formation_env.config import ACTION_MODES

MAX_SEED = 2**32 - 1
"""PPO's seed seeds numpy's global generator, which takes 32-bit seeds."""
MAX_EPISODE_SEED = 2**62
"""Episode seeds are 64-bit integers; this leaves room for ``env.seed + k``."""
DEVICES = ("cpu", "auto", "cuda", "cuda:N", "mps")


class Spec(NamedTuple):
    """What a field allows (for the message) and the test of a value."""

    allowed: str
    ok: Callable[[Any], bool]
    integer: bool = False  # whole floats become ints


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def integer(low: int, high: int | None = None) -> Spec:
    text = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
    return Spec(text, lambda v: _is_int(v) and v >= low and (high is None or v <= high), True)


def number(
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    optional: bool = False,
) -> Spec:
    if low is not None and high is not None:
        text = f"a number in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        text = f"a finite number {'>' if low_open else '>='} {low:g}"
    else:
        text = "a finite number"

    def ok(v: Any) -> bool:
        if v is None:
            return optional
        if not _is_number(v):
            return False
        if low is not None and (v <= low if low_open else v < low):
            return False
        return high is None or (v < high if high_open else v <= high)

    return Spec(f"null or {text}" if optional else text, ok)


BOOL = Spec("true or false", lambda v: isinstance(v, bool))


def one_of(*options: str) -> Spec:
    return Spec(f"one of {options}", lambda v: isinstance(v, str) and v in options)


def _folder_name(v: Any) -> bool:
    return (
        isinstance(v, str)
        and v.strip() != ""
        and v not in (".", "..")
        and not any(c in v for c in ("/", "\\", "\0"))
    )


def _layers(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and all(_is_int(n) and n >= 1 for n in v)


def _net_arch(v: Any) -> bool:
    if isinstance(v, Mapping):
        return bool(v) and set(v) <= {"pi", "vf"} and all(_layers(x) for x in v.values())
    return _layers(v)


def _overrides(v: Any) -> bool:
    return isinstance(v, Mapping) and all(isinstance(k, str) and k for k in v)


FIELDS: dict[str, Spec] = {
    "name": Spec("a plain folder name (no path separators; not empty, '.' or '..')", _folder_name),
    "seed": integer(0, MAX_SEED),
    "env.scenario": Spec(
        "a preset name or a scenario file (a non-empty string)",
        lambda v: isinstance(v, str) and v.strip() != "",
    ),
    "env.scenario_overrides": Spec(
        "a mapping of dotted keys to values (e.g. {sim.duration: 2})", _overrides
    ),
    "env.action_mode": one_of(*ACTION_MODES),
    "env.controller": Spec(
        "a controller name (`formation controllers`) or null",
        lambda v: v is None or (isinstance(v, str) and v != ""),
    ),
    "env.num_envs": integer(1),
    "env.seed": integer(0, MAX_EPISODE_SEED),
    "normalize.reward": BOOL,
    "constraint.lagrangian": BOOL,
    "constraint.cost_limit": number(0.0),
    "constraint.multiplier_init": number(0.0),
    "constraint.multiplier_lr": number(0.0, low_open=True),
    "constraint.multiplier_max": number(0.0, low_open=True),
    "constraint.cost_critic": BOOL,
    "constraint.cost_critic_lr": number(0.0, low_open=True),
    "constraint.cost_critic_epochs": integer(1),
    "ppo.n_steps": integer(1),
    "ppo.batch_size": integer(1),
    "ppo.n_epochs": integer(1),
    "ppo.learning_rate": number(0.0, low_open=True),
    "ppo.gamma": number(0.0, 1.0, low_open=True),
    "ppo.gae_lambda": number(0.0, 1.0),
    "ppo.clip_range": number(0.0, low_open=True),
    "ppo.ent_coef": number(0.0),
    "ppo.vf_coef": number(0.0),
    "ppo.max_grad_norm": number(0.0, low_open=True),
    "ppo.target_kl": number(0.0, low_open=True, optional=True),
    "ppo.use_sde": BOOL,
    "ppo.sde_sample_freq": integer(-1),
    "policy.net_arch": Spec(
        "a list of positive integers (layer widths) or a mapping "
        "{pi: [...], vf: [...]} of such lists",
        _net_arch,
    ),
    "policy.activation_fn": one_of("tanh", "relu"),
    "policy.log_std_init": number(),
    "policy.ortho_init": BOOL,
    "policy.zero_init_action_mean": BOOL,
    "train.total_timesteps": integer(1),
    "train.checkpoint_every": integer(1),
    "train.keep_checkpoints": Spec(
        "null (keep every checkpoint) or an integer >= 1",
        lambda v: v is None or (_is_int(v) and v >= 1),
        True,
    ),
    "train.progress_bar": BOOL,
    "train.device": Spec(
        f"one of {DEVICES}",
        lambda v: isinstance(v, str) and re.fullmatch(r"cpu|auto|mps|cuda(:\d+)?", v) is not None,
    ),
    "train.torch_threads": integer(1),
    "train.log_interval": integer(1),
}
"""Dotted field -> what it allows."""


def _lookup(data: Any, path: list[str]) -> tuple[bool, Any]:
    for key in path:
        if not isinstance(data, Mapping) or key not in data:
            return False, None
        data = data[key]
    return True, data


def check_device(device: str) -> None:
    """ValueError when ``device`` names an accelerator this machine does not have."""
    if device.startswith("cuda") or device == "mps":
        import torch

        if device == "mps":
            mps = getattr(torch.backends, "mps", None)
            if mps is None or not mps.is_available():
                raise ValueError("train.device 'mps' is not available on this machine; use 'cpu'")
            return
        if not torch.cuda.is_available():
            raise ValueError(
                f"train.device {device!r}: CUDA is not available on this "
                "machine (torch.cuda.is_available() is false); use 'cpu'"
            )
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise ValueError(
                f"train.device {device!r}: this machine has "
                f"{torch.cuda.device_count()} CUDA device(s)"
            )


def check_run_fields(data: Any) -> None:
    """Every field of :data:`FIELDS` present in ``data`` (a run config, raw or resolved)
    has the right type and range; ValueError naming the field otherwise. Whole floats in
    integer fields become ints in ``data``."""
    for field, spec in FIELDS.items():
        *parents, key = field.split(".")
        found, section = _lookup(data, parents)
        if not found or not isinstance(section, dict) or key not in section:
            continue
        value = section[key]
        if spec.integer and isinstance(value, float) and value.is_integer():
            value = section[key] = int(value)
        if not spec.ok(value):
            raise ValueError(f"{field} must be {spec.allowed}; got {value!r}")
    found, device = _lookup(data, ["train", "device"])
    if found:
        check_device(device)


__all__ = [
    "DEVICES",
    "FIELDS",
    "MAX_EPISODE_SEED",
    "MAX_SEED",
    "Spec",
    "check_device",
    "check_run_fields",
]
