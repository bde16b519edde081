"""Shared helpers for the simulator's tests (formation_env only; no baselines needed).

- :func:`short` / :func:`quiet`: small, fast configs (2 s episodes; ``quiet`` removes every
  random or hidden effect so closed forms hold).
- :func:`state_arrays` / :func:`assert_same_state`: every array of a ``SimState`` (or of one
  environment of the batch), for bit-for-bit comparisons.
- :class:`TestController`: a small stateful, batched inner-loop controller that reads the
  sensing record, so the controller plumbing (reset mask, per-tick sensing) is exercised
  without depending on the PPC of ``baselines``.
- :func:`assert_no_temporary_files`: nothing half written (``*.tmp``) left in a folder.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formation_env import get_preset
from formation_env.config import EnvConfig

SHORT = {"sim.duration": 2.0}

NOISY = {
    "sensing.distance_noise": 0.02,
    "sensing.bearing_noise": 0.01,
    "sensing.velocity_noise": 0.01,
    "sensing.message_loss": 0.2,
    "termination.on_collision": False,
}
"""Sensing noise and message loss on (collisions do not end episodes): settings under which
bit-for-bit comparisons exercise every random stream."""

QUIET = {
    "model.uncertainty": 0.0,
    "disturbance.kind": "none",
    "faults.kind": "none",
    "leader.randomize": 0.0,
    "initial.distance_offset": 0.0,
    "initial.bearing_offset": 0.0,
    "initial.heading_offset": 0.0,
}


def short(preset: str = "default", **overrides: Any) -> EnvConfig:
    """A preset with 2 s episodes (40 env steps) plus dotted overrides."""
    return get_preset(preset, **{**SHORT, **overrides})


def quiet(preset: str = "default", **overrides: Any) -> EnvConfig:
    """Deterministic, exactly-nominal config: no uncertainty, disturbance, faults, jitter or
    initial offsets (followers start exactly in their slots, at rest)."""
    return get_preset(preset, **{**SHORT, **QUIET, **overrides})


def one_follower(distance: float = 3.0, bearing: float = 0.0) -> dict[str, Any]:
    """Dotted overrides for a single follower of the root leader."""
    return {
        "formation.parents": [0],
        "formation.distance": [distance],
        "formation.bearing": [bearing],
        "obstacles.on_paths": [],
    }


def _walk(obj: Any, prefix: str, out: dict[str, np.ndarray]) -> None:
    if isinstance(obj, np.ndarray):
        out[prefix] = obj
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            _walk(getattr(obj, f.name), f"{prefix}.{f.name}" if prefix else f.name, out)
    elif isinstance(obj, dict):
        for key, val in obj.items():
            _walk(val, f"{prefix}[{key}]", out)


def state_arrays(sim: Any, index: int | None = None) -> dict[str, np.ndarray]:
    """Copies of every array of ``sim.state`` (batch axis first), optionally of one env."""
    out: dict[str, np.ndarray] = {}
    _walk(sim.state, "", out)
    assert out, "SimState holds no arrays?"
    if index is None:
        return {k: np.array(v, copy=True) for k, v in out.items()}
    return {k: np.array(v[index], copy=True) for k, v in out.items()}


def assert_same_state(a: dict[str, np.ndarray], b: dict[str, np.ndarray], what: str = "") -> None:
    """Bit-for-bit equality of two :func:`state_arrays` dicts (NaN == NaN, inf == inf)."""
    assert a.keys() == b.keys()
    diff = [
        k
        for k in a
        if a[k].shape != b[k].shape
        or a[k].dtype != b[k].dtype
        or not np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
    ]
    assert not diff, f"{what}: state arrays differ: {diff}"


def snapshot(sim: Any) -> tuple[dict[str, np.ndarray], Any]:
    """State arrays plus a deep copy of the last sensing record and the controller."""
    return state_arrays(sim), (copy.deepcopy(sim.last_sensing), copy.deepcopy(sim.controller))


def assert_unchanged(sim: Any, before: tuple[dict[str, np.ndarray], Any]) -> None:
    arrays, (sensing, controller) = before
    assert_same_state(arrays, state_arrays(sim), "after a rejected call")
    if sensing is not None:
        for f in dataclasses.fields(sensing):
            assert np.array_equal(getattr(sensing, f.name), getattr(sim.last_sensing, f.name)), (
                f.name
            )
    for key, val in vars(controller).items():
        cur = getattr(sim.controller, key)
        if isinstance(val, np.ndarray):
            assert np.array_equal(val, cur, equal_nan=True), f"controller.{key} changed"


class TestController:
    """Stateful batched controller: PI on the distance error plus P on the bearing error,
    with per-env integrators (so a reset of the wrong environments would show). Reads only
    the sensing record. Torques [N m] of the printed plant's scale (~8 N m holds 0.5 m/s)."""

    __test__ = False  # not a pytest test class

    def __init__(self, context: Any = None, kp: float = 10.0, ki: float = 2.0, kb: float = 10.0):
        self.kp, self.ki, self.kb = kp, ki, kb
        self.integral = np.zeros((0, 0))
        self.funnel_violation = np.zeros((0, 0), dtype=bool)
        self.resets: list[np.ndarray] = []

    def reset(self, mask: np.ndarray, sensing: Any) -> None:
        shape = sensing.distance.shape
        if self.integral.shape != shape:
            self.integral = np.zeros(shape)
            self.funnel_violation = np.zeros(shape, dtype=bool)
        self.integral[mask] = 0.0
        self.funnel_violation[mask] = False
        self.resets.append(np.array(mask, copy=True))

    def step(self, sensing: Any, dt: float) -> np.ndarray:
        e_d = sensing.distance - sensing.desired_distance
        e_p = np.angle(np.exp(1j * (sensing.bearing - sensing.desired_bearing)))
        self.integral = self.integral + e_d * dt
        u = self.kp * e_d + self.ki * self.integral + 0.5 * sensing.leader_v
        r = self.kb * e_p
        self.funnel_violation |= np.abs(e_d) > 1.0
        return np.stack([u + r, u - r], axis=-1)


def assert_no_temporary_files(folder: Path) -> None:
    """No ``*.tmp`` file anywhere under ``folder`` (every atomic write finished or cleaned
    up after itself)."""
    stray = [p.name for p in folder.rglob("*.tmp")]
    assert not stray, stray


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


__all__ = [
    "SHORT",
    "QUIET",
    "short",
    "quiet",
    "one_follower",
    "state_arrays",
    "assert_same_state",
    "snapshot",
    "assert_unchanged",
    "TestController",
    "assert_no_temporary_files",
]
