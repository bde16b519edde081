"""Stepping over an active mask: ``FormationSim.step(action, active=mask)`` advances only
the environments where ``mask`` (B,) is True (:meth:`formation_env.core.FormationSim.step`
states what an inactive environment's rows of the step output hold).

An inactive environment takes no step at all: its whole state (robots, time, step and
sub-step counters, so its noise streams, held measurements, fault clock, torques, episode
statistics, done flag, reference offsets and residual) and the inner controller's state
for it stay exactly as they were. The environments of a batch are independent (their own
seeds and noise streams), so an active environment's results do not depend on which
others are active: bit for bit those of the same step with every environment active.

How the engines skip:

- compiled: the kernels (a controller's fused env step, the physics blocks) compute only
  the runs of consecutive active environments (``jit.active_ranges``), so an inactive
  environment costs nothing and none of its rows is written; one compiled call (per
  thread) loops over the runs (``physics.advance_runs``, and the engine's env-step loop,
  ``env_step.env_step_loop``);
- numpy (and, on the per-tick compiled path, the Python inner controller): the batched
  arrays compute every row; :class:`Frozen` copies the inactive environments' rows of
  the state (on the per-tick compiled path only the inner torque and the held
  measurement: nothing else is computed there) and of the controller before the step's
  ticks and writes them back after (masked copies, ~0.1-0.3 ms at B = 32; the numpy
  engine saves no arithmetic).

The controller's per-environment state is, for :class:`Frozen`, every array with the
batch axis first that its attributes hold, at any depth (objects, dataclasses, dicts,
lists, tuples; not frozen dataclasses, which hold configuration), as
``formation_env/state_io.py`` finds it to save a state; arrays of another first dimension
are shared by the batch and left alone.
"""

from __future__ import annotations

import dataclasses
from types import ModuleType
from typing import Any

import numpy as np

from formation_env.metrics import StepEvents
from formation_env.sensing import Sensing

_DEPTH = 8  # attribute levels walked into a controller


def check_active(active: Any, batch: int) -> np.ndarray | None:
    """The mask of the environments to step, a bool copy (B,); None when every one is
    (``active`` None or all True: the plain step). ValueError naming ``active`` when it is
    not a bool array of shape (B,) (all False is allowed: nothing is stepped)."""
    if active is None:
        return None
    arr = np.asarray(active)
    if arr.dtype != np.bool_:
        raise ValueError(
            f"active must be a bool array of shape ({batch},) (True: step that environment); "
            f"got dtype {arr.dtype}"
        )
    if arr.shape != (batch,):
        raise ValueError(f"active must have shape ({batch},); got {arr.shape}")
    if arr.all():
        return None
    return arr.copy()


def idle_events(events: StepEvents, inactive: np.ndarray) -> None:
    """Give the ``inactive`` (B,) environments the events of a step of no sub-steps: no
    collision or obstacle hit, connected, clearance +inf, no torque terms, not diverged
    (so folding them into the episode statistics changes nothing)."""
    events.collided[inactive] = False
    events.obstacle_hit[inactive] = False
    events.connected_all[inactive] = True
    events.min_clear[inactive] = np.inf
    events.cmd_sq[inactive] = 0.0
    events.cmd_var[inactive] = 0.0
    events.diverged[inactive] = False


class Frozen:
    """The rows of the ``inactive`` (B,) environments of a simulator's state (the fields
    named in ``fields``, default all but the episode data, which a step only reads) and of
    its inner controller, copied now; :meth:`restore` writes them back (engines that
    compute every row: module docstring)."""

    def __init__(
        self, sim: Any, inactive: np.ndarray, fields: tuple[str, ...] | None = None
    ) -> None:
        self.rows = np.flatnonzero(inactive)
        self.batch = inactive.shape[0]
        st = sim.require_state()
        names = [f.name for f in dataclasses.fields(st) if f.name != "episode"]
        self.state = {
            name: _capture(getattr(st, name), self.rows, self.batch, 0)
            for name in (names if fields is None else fields)
        }
        self.controller = _capture(sim.controller, self.rows, self.batch, 0)

    def restore(self, sim: Any, events: StepEvents) -> None:
        """Write the copied rows back into ``sim``'s state and controller (each restored
        array is rebound to a merged copy: nothing is written into an array a caller may
        hold) and give those environments the events of no sub-step
        (:func:`idle_events`)."""
        st = sim.require_state()
        for name, saved in self.state.items():
            if saved is not None:
                setattr(st, name, _restore(getattr(st, name), saved, self.rows))
        if self.controller is not None:
            sim.controller = _restore(sim.controller, self.controller, self.rows)
        mask = np.zeros(self.batch, dtype=bool)
        mask[self.rows] = True
        idle_events(events, mask)


@dataclasses.dataclass
class _Rows:
    """The saved rows of one batched array (its shape and dtype, to restore only into the
    same kind of array)."""

    shape: tuple[int, ...]
    dtype: np.dtype
    values: np.ndarray


_LEAVES = (type(None), bool, int, float, complex, str, bytes, np.generic)
"""Values that hold no array (skipped first: most attributes are such)."""


def _capture(obj: Any, rows: np.ndarray, batch: int, depth: int) -> Any:
    """A tree of the saved ``rows`` of every batched array under ``obj`` (None: none)."""
    if isinstance(obj, np.ndarray):
        if obj.ndim >= 1 and obj.shape[0] == batch:
            return _Rows(obj.shape, obj.dtype, obj[rows])  # fancy indexing: a copy
        return None
    if isinstance(obj, _LEAVES):
        return None
    if depth >= _DEPTH or isinstance(obj, (Sensing, ModuleType, type)):
        return None  # a Sensing record is an input, never a controller's state
    if depth > 0 and (callable(obj) or _frozen(obj)):
        return None  # functions, methods, compiled kernels; configurations
    if isinstance(obj, dict):
        items: Any = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    elif dataclasses.is_dataclass(obj):
        items = ((f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj))
    elif hasattr(obj, "__dict__"):
        items = vars(obj).items()
    else:
        return None
    saved = {}
    for key, value in items:
        sub = _capture(value, rows, batch, depth + 1)
        if sub is not None:
            saved[key] = sub
    return saved or None


def _frozen(obj: Any) -> bool:
    """A frozen dataclass instance (a configuration or context: no evolving state)."""
    params = getattr(obj, "__dataclass_params__", None)
    return params is not None and not isinstance(obj, type) and bool(params.frozen)


def _restore(obj: Any, saved: Any, rows: np.ndarray) -> Any:
    """``obj`` with the saved rows written back; returns it (a new array or tuple where
    one is rebuilt). An array that changed shape or dtype since is left alone."""
    if isinstance(saved, _Rows):
        if isinstance(obj, np.ndarray) and obj.shape == saved.shape and obj.dtype == saved.dtype:
            out = obj.copy()
            out[rows] = saved.values
            return out
        return obj
    if isinstance(obj, tuple):
        items = list(obj)
        for key, sub in saved.items():
            if key < len(items):
                items[key] = _restore(items[key], sub, rows)
        return type(obj)(*items) if hasattr(obj, "_fields") else type(obj)(items)
    if isinstance(obj, list):
        for key, sub in saved.items():
            if key < len(obj):
                obj[key] = _restore(obj[key], sub, rows)
        return obj
    if isinstance(obj, dict):
        for key, sub in saved.items():
            if key in obj:
                obj[key] = _restore(obj[key], sub, rows)
        return obj
    for key, sub in saved.items():
        if hasattr(obj, key):
            object.__setattr__(obj, key, _restore(getattr(obj, key), sub, rows))
    return obj


__all__ = ["Frozen", "check_active", "idle_events"]
