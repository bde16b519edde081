"""Replicating a running simulator's environments into another simulator's slots.

A :class:`Replicator` owns a *planning* :class:`~formation_env.core.FormationSim` of batch
M, built once for a *source* simulator (same scenario, same inner controller: a deep copy
of the source's, so the same law, settings and compiled-path choice). A *snapshot* of the
source for ``source_index`` (M,) holds, in slot m, environment ``source_index[m]``'s whole
state: physics (leader pose, follower poses and velocities, time, step and tick counters),
the inner controller's evolving arrays (funnel clocks, filters, fault estimates, ...), the
held measurements and the last sensing record, the reference offsets and commands, the
episode statistics and the episode itself (its seed, and with it every counter-based noise
and message-loss stream of :mod:`formation_env.noise`; its leader path, faults,
disturbances, plant and obstacles). :meth:`Replicator.restore` puts the planning simulator
in a snapshot; stepping the slots of a source environment with the actions the source gets
then reproduces it bit for bit (tests/train/test_planner.py checks observations, errors,
collisions, clearances, rewards and costs).

Two ways to copy (``method``), which give the same state:

- ``"walk"`` (default, fast): the source's ``state``, ``controller`` and ``last_sensing``
  objects are walked (dataclasses, plain objects, dicts, lists, tuples) and rebuilt with
  every batched array indexed along its first axis (``arr[source_index]``) and every other
  array copied; the planning simulator gets the rebuilt objects (its ``resets`` counter
  is advanced so its per-episode caches are rebuilt). About 1 ms at M = 256.
- ``"state_io"`` (the reference path): :func:`formation_env.state_io.sim_state` of the
  source, the same per-array take on its arrays, then
  :func:`formation_env.state_io.restore_sim_state` into the planning simulator. It
  re-samples the M episodes inside the restore (its reset), ~1.4 ms per slot, and its
  checks compare every array with what the (warmed) planning simulator holds.

Which arrays carry the batch axis is found once, from probes of batch 2 and 3 (built like
the planning simulator: reset and stepped once with the zero action, since some controller
arrays exist only once it has stepped): an array whose leading length follows the batch
size is batched; nothing is guessed from a shape that happens to equal B. An array of the
source the probes did not have is refused (raises), never copied blindly.
``reward.relative`` (a twin simulator) is supported by ``"state_io"`` only.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import types
from collections.abc import Callable
from typing import Any

import numpy as np

from formation_env.core import FormationSim
from formation_env.state_io import restore_sim_state, sim_state

METHODS = ("walk", "state_io")
Visit = Callable[[str, np.ndarray], np.ndarray]
_CODE = (
    type,
    types.FunctionType,
    types.BuiltinFunctionType,
    types.MethodType,
    types.ModuleType,
    functools.partial,
)


@dataclasses.dataclass
class Snapshot:
    """A planning simulator's whole evolving state (batch M).

    Attributes:
        method: how it was made (:data:`METHODS`).
        objects: ``"walk"``: the rebuilt ``(state, controller, last_sensing)``.
        saved: ``"state_io"``: ``(meta, arrays)`` for ``restore_sim_state``.
    """

    method: str
    objects: tuple[Any, Any, Any] | None = None
    saved: tuple[dict[str, Any], dict[str, np.ndarray]] | None = None


def walk(obj: Any, name: str, visit: Visit) -> Any:
    """A copy of ``obj`` with every numpy array ``a`` at dotted path ``name`` replaced by
    ``visit(path, a)``: dicts, lists, tuples, dataclasses and plain objects are rebuilt
    (objects by ``copy.copy`` and attribute assignment, so frozen dataclasses too; a
    callable object with data, e.g. a disturbance, is data); immutable leaves and code
    (functions, methods, classes, modules, numba dispatchers) are shared. Raises
    ValueError on a random generator (it cannot be split per slot)."""
    if isinstance(obj, np.ndarray):
        return visit(name, obj)
    if obj is None or isinstance(obj, (bool, int, float, str, np.generic)):
        return obj
    if isinstance(obj, (np.random.Generator, np.random.BitGenerator, np.random.RandomState)):
        raise ValueError(
            f"replica: {name} is a random generator; the controller must draw "
            "its randomness from counter-based streams to be replicated"
        )
    if isinstance(obj, dict):
        return {k: walk(v, f"{name}.{k}", visit) for k, v in obj.items()}
    if isinstance(obj, list):
        return [walk(v, f"{name}[{i}]", visit) for i, v in enumerate(obj)]
    if isinstance(obj, tuple):
        items = [walk(v, f"{name}[{i}]", visit) for i, v in enumerate(obj)]
        return type(obj)(*items) if hasattr(obj, "_fields") else tuple(items)
    if isinstance(obj, _CODE) or hasattr(obj, "py_func") or not hasattr(obj, "__dict__"):
        return obj  # code (functions, compiled kernels, modules, classes) is shared
    new = copy.copy(obj)
    for key, value in vars(obj).items():
        object.__setattr__(new, key, walk(value, f"{name}.{key}", visit))
    return new


def _objects(sim: FormationSim) -> tuple[Any, Any, Any]:
    return sim.require_state(), sim.controller, sim.last_sensing


def _shapes(sim: FormationSim, method: str) -> dict[str, tuple[int, ...]]:
    """Array path -> shape of a simulator's evolving state, as ``method`` names them."""
    if method == "state_io":
        return {k: v.shape for k, v in sim_state(sim)[1].items()}
    shapes: dict[str, tuple[int, ...]] = {}

    def record(path: str, arr: np.ndarray) -> np.ndarray:
        shapes[path] = arr.shape
        return arr

    for part, obj in zip(("state", "controller", "sensing"), _objects(sim), strict=True):
        walk(obj, part, record)
    return shapes


def planning_sim(source: FormationSim, size: int, controller: Any = None) -> FormationSim:
    """A simulator of batch ``size`` for ``source``'s scenario on the source's paths, with
    ``controller`` (default: a deep copy of the source's inner controller), *warmed*: reset
    (seeds 0) and stepped once with the zero action, so that every array the controller
    builds lazily (e.g. the PPC's diagnostics buffer, made at its first step) has the
    planning batch, as a restore into it expects."""
    ctrl = copy.deepcopy(source.controller) if controller is None else controller
    sim = FormationSim(source.config, batch_size=size, controller=ctrl, fast=source.fast)
    sim.reset(np.zeros(size, dtype=np.int64))
    sim.step(np.zeros((size, sim.num_followers, 2)))
    return sim


def batched_keys(
    source: FormationSim, controller: Any = None, method: str = "walk"
) -> tuple[frozenset[str], frozenset[str]]:
    """(batched, unbatched) array paths of the evolving state (as ``method`` names them),
    from warmed probes (:func:`planning_sim`) of batch 2 and 3, taken after their warm-up
    step and again after one more zero step."""
    shapes: list[dict[str, tuple[int, ...]]] = [{}, {}]
    for i, size in enumerate((2, 3)):
        probe = planning_sim(source, size, controller)
        shapes[i].update(_shapes(probe, method))
        probe.step(np.zeros((size, probe.num_followers, 2)))
        shapes[i].update(_shapes(probe, method))
    two, three = shapes
    if set(two) != set(three):
        raise ValueError(
            "replica: the state's arrays depend on the batch size "
            f"({sorted(set(two) ^ set(three))})"
        )
    batched = frozenset(
        k for k in two if len(two[k]) >= 1 and two[k][0] == 2 and three[k] == (3,) + two[k][1:]
    )
    return batched, frozenset(two) - batched


class Replicator:
    """Copies environments of ``source`` into the ``size`` slots of a planning simulator.

    Args:
        source: the simulator to replicate (reset; any batch B).
        size: M, the planning simulator's batch.
        controller: the planning simulator's inner controller (default: a deep copy of the
            source's); it must be the same law with the same settings to replicate.
        method: ``"walk"`` or ``"state_io"`` (module docstring).

    Attributes:
        sim: the planning simulator (batch M).
        keys: paths of the batched state arrays; ``unbatched``: the others (copied).
    """

    def __init__(
        self, source: FormationSim, size: int, controller: Any = None, method: str = "walk"
    ) -> None:
        if not isinstance(size, (int, np.integer)) or size < 1:
            raise ValueError(f"replica: size must be an integer >= 1; got {size!r}")
        if method not in METHODS:
            raise ValueError(f"replica: method must be one of {METHODS}; got {method!r}")
        if method == "walk" and source.twin is not None:
            raise ValueError("replica: reward.relative (a twin simulator) needs method='state_io'")
        self.source = source
        self.size = int(size)
        self.method = method
        self.sim = planning_sim(source, self.size, controller)
        self.keys, self.unbatched = batched_keys(source, controller, method)

    def _index(self, source_index: Any) -> np.ndarray:
        b = self.source.batch_size
        index = np.broadcast_to(np.asarray(source_index, dtype=np.int64), (self.size,))
        if index.min() < 0 or index.max() >= b:
            raise ValueError(
                f"replica: source indices must be in [0, {b}); got {index.min()}..{index.max()}"
            )
        return np.ascontiguousarray(index)

    def _take(self, index: np.ndarray) -> Visit:
        b = self.source.batch_size

        def take(path: str, arr: np.ndarray) -> np.ndarray:
            if path in self.keys:
                if arr.ndim == 0 or arr.shape[0] != b:
                    raise ValueError(f"replica: {path} has shape {arr.shape}, not batch {b} first")
                return np.ascontiguousarray(arr[index])
            if path in self.unbatched:
                return arr.copy()
            raise ValueError(
                f"replica: the source's state has an array {path!r} the probes "
                "did not (another controller?)"
            )

        return take

    def snapshot(self, source_index: Any) -> Snapshot:
        """The planning state in which slot m holds environment ``source_index[m]`` of the
        source (``source_index`` (M,) ints in [0, B), or one int for every slot); the
        source is not changed."""
        index = self._index(source_index)
        take = self._take(index)
        if self.method == "walk":
            objects = tuple(
                walk(obj, part, take)
                for part, obj in zip(
                    ("state", "controller", "sensing"), _objects(self.source), strict=True
                )
            )
            return Snapshot("walk", objects=(objects[0], objects[1], objects[2]))
        meta, arrays = sim_state(self.source)
        out = {key: take(key, arr) for key, arr in arrays.items()}
        meta = {**meta, "batch_size": self.size}
        if "twin" in meta:  # reward.relative: the twin's state is batched the same way
            meta["twin"] = {**meta["twin"], "batch_size": self.size}
        return Snapshot("state_io", saved=(meta, out))

    def restore(self, snapshot: Snapshot) -> None:
        """Put the planning simulator in ``snapshot`` (:meth:`snapshot`); the snapshot is
        not changed, so it can be restored again."""
        sim = self.sim
        if snapshot.method == "state_io":
            assert snapshot.saved is not None
            restore_sim_state(sim, *snapshot.saved)
            return
        assert snapshot.objects is not None

        def fresh(path: str, arr: np.ndarray) -> np.ndarray:
            return arr.copy()

        state, controller, sensing = (
            walk(obj, part, fresh)
            for part, obj in zip(("state", "controller", "sensing"), snapshot.objects, strict=True)
        )
        if state.followers.shape[0] != self.size:
            raise ValueError(
                f"replica: snapshot of batch {state.followers.shape[0]}, simulator {self.size}"
            )
        sim.state, sim.controller, sim.last_sensing = state, controller, sensing
        sim.resets += 1  # its per-episode caches are rebuilt for the new episode arrays

    def copy(self, source_index: Any) -> Snapshot:
        """:meth:`snapshot` and :meth:`restore` it; returns the snapshot (to restore again)."""
        snap = self.snapshot(source_index)
        self.restore(snap)
        return snap


__all__ = ["METHODS", "Replicator", "Snapshot", "batched_keys", "planning_sim", "walk"]
