"""The integral outer loop of reference shaping: a stateless policy whose action integrates
the observed tracking errors in the env's commanded offset.

In ``action.mode = "reference"`` with ``action.reference_command = "increment"`` an
action ``a`` (B, F, 2) in [-1, 1] moves each follower's commanded offset by
``a * rate * env_dt`` per env step (``rate``: ``action.reference_distance_rate`` [m/s],
``action.reference_bearing_rate`` [rad/s]; :mod:`formation_env.reference`), so the env
holds the integral. A policy that answers the errors it observes,

    a_d   = -(k_distance * e_d + k_rate * d_dot)
    a_psi = -k_bearing * e_psi

with e_d = d - d_des [m] (observation feature 0: the error to the *unshaped* desired
distance) and e_psi [rad] (atan2 of features 1-2), is integral action on the reference:
per second the commanded distance offset moves by ``-k_distance * rate * e_d`` (an
integral gain of ``k_distance * reference_distance_rate`` [1/s]) until the follower sits
on its unshaped slot, whatever steady error the inner controller leaves. The ``k_rate``
term adds a proportional part to the offset (``-k_rate * rate * e_d``): it needs the
error's rate, d_dot [m/s], which the observation gives without any memory through the
leader-follower kinematics (eq. (5), :func:`formation_env.geometry.relative_rates`) from
the observed bearing (psi_des + e_psi), heading difference (features 3-4), own and
leader speeds (features 5-8) and the nominal axle offset a [m], the same design-time
constant the PPC uses (recorded in the policy file). The desired distance is constant
in the tasks, so d_dot is the error's rate there.

The side of a slot needs no special handling: e_psi and the bearing offset share the
bearing convention (psi > 0 on the leader's left), so ``a_psi = -k_bearing * e_psi`` pulls
a left and a right follower back toward their own slots alike (a mirrored follower gets
the mirrored action). The band: the action is clipped to [-1, 1] (the increment's
range), and the env keeps the commanded offset inside the offset band (it stops
integrating at the band's edge instead of winding up). A follower that has lost its
leader (feature 9 = 0: the measurements are the last ones held) holds its offset
(a = 0) instead of integrating a stale error.

The call is obs -> action and nothing else: the same observation always gives the same
action, and nothing is read from the simulator. ``formation calibrate --task NAME --kind
pi-loop`` picks the three gains on training seeds (:mod:`training.studies.calibration`) and
writes the policy file (JSON) that ``formation eval --policy FILE`` runs::

    {"kind": "pi-loop", "action_mode": "reference", "controller": "ppc",
     "k_distance": 100.0, "k_bearing": 0.0, "k_rate": 10.0, "axle_offset": 0.3,
     "scenario_overrides": {"action.reference_command": "increment", ...},
     "task": "faults-heavy", "calibration": {...}}
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.geometry import relative_rates
from formation_env.observation import (
    BEARING_ERROR_FEATURES,
    DESIRED_BEARING_FEATURE,
    DISTANCE_ERROR_FEATURE,
)

KIND = "pi-loop"
GAINS = ("k_distance", "k_bearing", "k_rate")
"""The policy file's gains: per metre of distance error [1/m], per radian of bearing error
[1/rad], per metre per second of distance-error rate [s/m] (action units per unit)."""
HEADING_FEATURES = slice(3, 5)
"""sin and cos of the heading difference theta_ij."""
SPEED_FEATURES = slice(5, 9)
"""Own v [m/s], own omega [rad/s], leader v, leader omega (0 when no message)."""
CONNECTED_FEATURE = 9
INCREMENT = {"action.reference_command": "increment"}
"""The interface setting every pi-loop policy runs with (the env integrates the action)."""


def distance_rate(obs: np.ndarray, axle_offset: float) -> np.ndarray:
    """d_dot [m/s] (B, F) of observations (B, F, n), from eq. (5) with the observed bearing
    psi = psi_des + e_psi, heading difference and speeds (module docstring)."""
    o = np.asarray(obs, dtype=np.float64)
    e_psi = np.arctan2(
        o[..., BEARING_ERROR_FEATURES.start], o[..., BEARING_ERROR_FEATURES.start + 1]
    )
    psi = o[..., DESIRED_BEARING_FEATURE] * (np.pi / 2) + e_psi
    theta = np.arctan2(o[..., HEADING_FEATURES.start], o[..., HEADING_FEATURES.start + 1])
    v, w, v_l, w_l = (o[..., SPEED_FEATURES.start + k] for k in range(4))
    d_dot, _ = relative_rates(np.ones_like(psi), psi, theta, v, w, v_l, w_l, axle_offset)
    return d_dot


def pi_actions(
    k_distance: float, k_bearing: float, k_rate: float = 0.0, axle_offset: float = 0.3
) -> Callable[[np.ndarray], np.ndarray]:
    """obs (B, F, n) -> actions (B, F, 2) in [-1, 1]: the loop of the module docstring
    (gains in action units per m, per rad and per m/s; ``axle_offset`` a [m])."""
    kd, kb, kr, a = float(k_distance), float(k_bearing), float(k_rate), float(axle_offset)

    def act(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float64)
        e_psi = np.arctan2(
            o[..., BEARING_ERROR_FEATURES.start], o[..., BEARING_ERROR_FEATURES.start + 1]
        )
        a_d = -kd * o[..., DISTANCE_ERROR_FEATURE]
        if kr != 0.0:
            a_d = a_d - kr * distance_rate(o, a)
        out = np.stack([a_d, -kb * e_psi], axis=-1)
        out *= (o[..., CONNECTED_FEATURE] > 0.5)[..., None]
        return np.clip(out, -1.0, 1.0)

    return act


def is_policy_file(path: str | Path) -> bool:
    """True for a JSON policy file of this module (``kind`` = pi-loop)."""
    from training.evaluation.policies import policy_file_kind

    return policy_file_kind(path) == KIND


def read_policy_file(path: str | Path) -> dict[str, Any]:
    """A policy file's contents, checked (ValueError naming the file and field)."""
    return check_policy_data(json.loads(Path(path).read_text()), str(path))


def check_policy_data(data: Any, path: str) -> dict[str, Any]:
    """A pi-loop policy file's contents (a mapping), checked (ValueError naming the file and field);
    ``k_rate`` defaults to 0 and ``axle_offset`` to 0.3 m."""
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a policy file must be a JSON object")
    data = dict(data)
    if not isinstance(data, dict) or data.get("kind") != KIND:
        raise ValueError(f"{path}: not a {KIND} policy file (kind must be {KIND!r})")
    data.setdefault("k_rate", 0.0)
    data.setdefault("axle_offset", 0.3)
    data.setdefault("scenario_overrides", dict(INCREMENT))
    for key in GAINS:
        val = data.get(key)
        if (
            isinstance(val, bool)
            or not isinstance(val, (int, float))
            or not (np.isfinite(val) and val >= 0.0)
        ):
            raise ValueError(f"{path}: {key} must be a finite number >= 0; got {val!r}")
    a = data["axle_offset"]
    if isinstance(a, bool) or not isinstance(a, (int, float)) or not (np.isfinite(a) and a > 0):
        raise ValueError(f"{path}: axle_offset must be a number > 0 [m]; got {a!r}")
    if data.get("action_mode") != "reference":
        raise ValueError(
            f"{path}: action_mode must be 'reference'; got {data.get('action_mode')!r}"
        )
    if not isinstance(data.get("controller"), str):
        raise ValueError(f"{path}: controller must be a controller name")
    over = data["scenario_overrides"]
    if not isinstance(over, dict) or any(not str(k).startswith("action.") for k in over):
        raise ValueError(f"{path}: scenario_overrides must be a mapping of action.* fields")
    if over.get("action.reference_command") != "increment":
        raise ValueError(
            f"{path}: scenario_overrides must set action.reference_command to "
            f"'increment' (the env integrates the action); got "
            f"{over.get('action.reference_command')!r}"
        )
    return data


def policy_actions(data: Mapping[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The actions of a read policy file."""
    return pi_actions(
        float(data["k_distance"]),
        float(data["k_bearing"]),
        float(data.get("k_rate", 0.0)),
        float(data.get("axle_offset", 0.3)),
    )


__all__ = [
    "check_policy_data",
    "GAINS",
    "INCREMENT",
    "KIND",
    "distance_rate",
    "is_policy_file",
    "pi_actions",
    "policy_actions",
    "read_policy_file",
]
