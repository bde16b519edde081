"""Per-agent ``info`` dictionaries: the same keys, types and shapes at reset and at every
step (the table is in docs/infos.md).

Every value is a number: a Python ``float``, ``bool`` or ``int``, or a float64 numpy
array of a fixed shape. The leader of a follower is a robot index (0 = root leader,
k + 1 = follower k); the names are in the adapters' ``metadata["robot_names"]``.

The info level, chosen when an adapter is built, says which keys are filled: ``"full"``
(every key of :data:`INFO_KEYS`) or ``"minimal"`` (:data:`MINIMAL_KEYS`, for tensor
wrappers that copy every key of every agent at every step).

Values are first built as arrays over (batch, follower) (:func:`step_arrays`,
:func:`reset_arrays`), then cut into one dict per agent of one environment
(:func:`agent_infos`) or, for the batched Gymnasium vector env, into the layout
Gymnasium's vector envs give (:func:`vector_infos`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np

from formation_env.core import FormationSim, StepOutput
from formation_env.events import compute_events
from formation_env.formation import desired
from formation_env.geometry import wrap_angle

INFO_LEVELS = ("full", "minimal")
SCALAR_KEYS: dict[str, type] = {
    "leader": int,
    "distance": float,
    "bearing": float,
    "distance_error": float,
    "bearing_error": float,
    "connected": bool,
    "collision": bool,
    "obstacle_collision": bool,
    "obstacle_clearance": float,
    "fault_active": bool,
    "cost": float,
    "algebraic_connectivity": float,
    "funnel_violation": bool,
    "diverged": bool,
    "time": float,
}
"""Keys holding one number per agent, with its Python type."""
VECTOR_KEYS: dict[str, int] = {
    "pose": 3,
    "velocity": 2,
    "leader_pose": 3,
    "fault_effectiveness": 2,
    "fault_bias": 2,
    "inner_torque": 2,
    "commanded_torque": 2,
    "applied_torque": 2,
}
"""Keys holding a float64 array per agent, with its length."""
INFO_KEYS = (
    "pose",
    "velocity",
    "leader",
    "leader_pose",
    "distance",
    "bearing",
    "distance_error",
    "bearing_error",
    "connected",
    "collision",
    "obstacle_collision",
    "obstacle_clearance",
    "fault_active",
    "fault_effectiveness",
    "fault_bias",
    "cost",
    "algebraic_connectivity",
    "funnel_violation",
    "diverged",
    "inner_torque",
    "commanded_torque",
    "applied_torque",
    "time",
)
"""Every key of the ``"full"`` level, in the order of the dicts."""
MINIMAL_KEYS = ("distance_error", "bearing_error", "connected", "collision", "cost", "diverged")
"""The keys of the ``"minimal"`` level."""
ENV_LEVEL_KEYS = ("cost", "algebraic_connectivity", "diverged")
"""The per-agent keys the environment-level infos are made of (the total cost, lambda_2,
diverged; the vector env with ``agent_infos=False`` computes only these)."""
_DTYPES = {float: np.float64, bool: np.bool_, int: np.int64}
_SCALAR_DTYPES = {key: _DTYPES[kind] for key, kind in SCALAR_KEYS.items()}


def agent_names(num_followers: int) -> list[str]:
    return [f"follower_{k}" for k in range(num_followers)]


def robot_name(index: int) -> str:
    """Robot index (0 = root leader, k + 1 = follower k) -> name."""
    return "leader" if index == 0 else f"follower_{index - 1}"


def robot_names(num_followers: int) -> list[str]:
    """Names of all robots by index: ``["leader", "follower_0", ...]``."""
    return [robot_name(i) for i in range(num_followers + 1)]


def info_keys(level: str) -> tuple[str, ...]:
    """The keys of an info level; ValueError naming the allowed levels otherwise."""
    if level == "full":
        return INFO_KEYS
    if level == "minimal":
        return MINIMAL_KEYS
    raise ValueError(f"info_level must be one of {INFO_LEVELS}; got {level!r}")


def _per_env(values: np.ndarray, f: int) -> np.ndarray:
    """(B,) -> (B, F): one value per environment repeated for its followers."""
    return np.asarray(values)[:, None].repeat(f, axis=1)


def _geometry(
    sim: FormationSim,
    keys: Sequence[str],
    out: dict[str, np.ndarray],
    step: StepOutput | None = None,
) -> None:
    """leader, pose, velocity and leader_pose of every follower, if asked for (from the
    poses ``step`` carries, when given)."""
    if "leader" in keys:
        out["leader"] = _leaders(tuple(sim.parents.tolist()), sim.batch_size)
    if "pose" not in keys and "velocity" not in keys and "leader_pose" not in keys:
        return
    if step is not None and step.poses is not None and step.velocities is not None:
        poses, vel = step.poses, step.velocities
    else:
        poses, vel = sim.robot_arrays()
    out["velocity"] = vel[:, 1:]
    out["pose"], out["leader_pose"] = sim.engine.follower_poses(sim, poses)


@functools.lru_cache(maxsize=32)
def _leaders(parents: tuple[int, ...], batch: int) -> np.ndarray:
    """(B, F) int64 leader index of every follower, read-only (shared by the steps)."""
    out = np.array([parents] * batch, dtype=np.int64).reshape(batch, len(parents))
    out.flags.writeable = False
    return out


def step_arrays(
    sim: FormationSim, out: StepOutput, keys: Sequence[str] = INFO_KEYS
) -> dict[str, np.ndarray]:
    """The info values of ``keys`` after a step, as arrays (B, F) or (B, F, n)."""
    st = sim.require_state()
    f = sim.num_followers
    res: dict[str, np.ndarray] = {}
    _geometry(sim, keys, res, out)
    for key in (
        "distance",
        "bearing",
        "distance_error",
        "bearing_error",
        "obstacle_clearance",
        "connected",
        "collision",
        "obstacle_collision",
        "fault_effectiveness",
        "fault_bias",
        "funnel_violation",
    ):
        res[key] = getattr(out, key)
    eff, bias = out.fault_effectiveness, out.fault_bias
    res["fault_active"] = ((eff < 1.0) | (bias != 0.0)).any(axis=-1)  # any wheel
    res["cost"] = out.cost
    res["diverged"] = _per_env(out.diverged, f)
    res["inner_torque"] = st.inner_torque
    res["commanded_torque"] = st.commanded_torque
    res["applied_torque"] = st.applied_torque
    res["time"] = _per_env(st.time, f)
    if "algebraic_connectivity" in keys:  # an eigenvalue problem per environment
        res["algebraic_connectivity"] = _per_env(out.algebraic_connectivity, f)
    return {key: res[key] for key in keys}


def reset_arrays(sim: FormationSim, keys: Sequence[str] = INFO_KEYS) -> dict[str, np.ndarray]:
    """The info values of ``keys`` right after a reset (true geometry and fault truth; no
    events, cost or flags yet), as arrays (B, F) or (B, F, n), by the engine's functions
    (those of a step's end)."""
    st = sim.require_state()
    cfg = sim.config
    b, f = sim.batch_size, sim.num_followers
    res: dict[str, np.ndarray] = {}
    _geometry(sim, keys, res)
    poses, _ = sim.robot_arrays()
    eff, bias = sim.engine.fault_state(sim)
    d, psi = sim.engine.distance_bearing(sim, poses)
    d_des, p_des, _, _ = desired(cfg.formation, st.time)
    ev = compute_events(
        poses,
        st.episode.obstacles,
        sim.parents,
        sim.axle_offset,
        cfg.sensing.collision_radius,
        cfg.sensing.comm_range,
    )
    res.update(
        distance=d,
        bearing=psi,
        distance_error=d - d_des,
        bearing_error=wrap_angle(psi - p_des),
        connected=ev.connected,
        collision=ev.robot_collision[:, 1:],
        obstacle_clearance=ev.clearance[:, 1:],
        obstacle_collision=ev.clearance[:, 1:] < 0.0,
        fault_active=((eff < 1.0) | (bias != 0.0)).any(axis=-1),
        fault_effectiveness=eff,
        fault_bias=bias,
        cost=np.zeros((b, f)),
        funnel_violation=np.zeros((b, f), bool),
        diverged=np.zeros((b, f), bool),
        inner_torque=st.inner_torque,
        commanded_torque=st.commanded_torque,
        applied_torque=st.applied_torque,
        time=_per_env(st.time, f),
    )
    if "algebraic_connectivity" in keys:
        lam2 = sim.engine.connectivity(poses[..., :2], cfg.sensing.comm_range)
        res["algebraic_connectivity"] = _per_env(lam2, f)
    return {key: res[key] for key in keys}


def agent_infos(arrays: dict[str, np.ndarray], b: int = 0) -> dict[str, dict[str, Any]]:
    """One dict per agent of environment ``b``: Python numbers for the scalar keys (one
    ``tolist()`` per key), float64 arrays for the array keys that share memory with
    nothing else (each agent's row of one fresh copy per key: rows do not overlap)."""
    keys = tuple(arrays)
    columns: list[Any] = []
    for key in keys:
        dtype = _SCALAR_DTYPES.get(key)
        if dtype is not None:
            row = np.asarray(arrays[key][b])
            columns.append((row if row.dtype == dtype else row.astype(dtype)).tolist())
        else:  # one copy, then views of its rows (a copy per row costs 3x as much)
            columns.append(list(np.array(arrays[key][b], dtype=np.float64)))
    names = _agent_names(len(columns[0]) if columns else 0)
    return {
        name: dict(zip(keys, values, strict=True))
        for name, values in zip(names, zip(*columns, strict=True), strict=True)
    }


def _masked(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Gymnasium's vector layout: each key beside a ``_key`` mask (every env has it)."""
    out: dict[str, Any] = {}
    for key, val in values.items():
        out[key] = val
        out[f"_{key}"] = mask
    return out


def vector_infos(
    arrays: dict[str, np.ndarray], top: dict[str, np.ndarray], agents_too: bool = True
) -> dict[str, Any]:
    """The info of the batched vector env, laid out as Gymnasium's sync and async vector
    envs lay out the infos of their sub-environments (``{key: (B, ...), "_key": mask}``,
    nested for the per-agent dicts): ``top`` holds the environment-level keys. Every mask
    is all True (each environment reports every key), one read-only array shared by all.
    ``agents_too=False``: ``top`` alone, no ``"agents"`` dict."""
    n = next(iter(top.values())).shape[0]
    mask = np.ones(n, dtype=np.bool_)
    mask.flags.writeable = False
    if not agents_too:
        return _masked(dict(top), mask)
    f = next(iter(arrays.values())).shape[1] if arrays else 0
    agents: dict[str, Any] = {}
    for k, name in enumerate(_agent_names(f)):
        per: dict[str, np.ndarray] = {}
        for key, val in arrays.items():
            dtype = _SCALAR_DTYPES.get(key, np.float64)
            per[key] = np.array(val[:, k], dtype=dtype)
        agents[name] = _masked(per, mask)
    return _masked({"agents": _masked(agents, mask), **top}, mask)


def only_where(mask: np.ndarray, info: dict[str, Any]) -> dict[str, Any]:
    """A vector info (:func:`vector_infos`' layout) of the environments in ``mask`` (B,)
    only, as Gymnasium's ``SyncVectorEnv`` gathers the infos of some of its environments
    (its same-step ``final_info``): every value keeps its dtype and shape, with zeros (False)
    in the other rows; every ``_key`` mask is a copy of ``mask``."""
    mask = np.asarray(mask, dtype=np.bool_)
    out: dict[str, Any] = {}
    for key, val in info.items():
        if isinstance(val, dict):
            out[key] = only_where(mask, val)
        elif key.startswith("_") and key[1:] in info:
            out[key] = mask.copy()
        else:
            v = np.asarray(val)
            m = mask.reshape((-1,) + (1,) * (v.ndim - 1))
            out[key] = np.where(m, v, np.zeros_like(v))
    return out


def select(
    mask: np.ndarray, a: dict[str, np.ndarray], b: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Per key, ``a`` where ``mask`` (B,) is True, else ``b``."""
    out = {}
    for key, va in a.items():
        m = mask.reshape((-1,) + (1,) * (np.ndim(va) - 1))
        out[key] = np.where(m, va, b[key])
    return out


def float_list(a: np.ndarray) -> list[float]:
    """``[float(x) for x in a]`` in one conversion."""
    return np.asarray(a, dtype=np.float64).tolist()


@functools.lru_cache(maxsize=32)
def _agent_names(num_followers: int) -> tuple[str, ...]:
    return tuple(agent_names(num_followers))


def reset_infos(sim: FormationSim, b: int = 0, level: str = "full") -> dict[str, dict[str, Any]]:
    """Per-agent infos of environment ``b`` right after a reset."""
    return agent_infos(reset_arrays(sim, info_keys(level)), b)


def step_infos(
    sim: FormationSim, out: StepOutput, b: int = 0, level: str = "full"
) -> dict[str, dict[str, Any]]:
    """Per-agent infos of environment ``b`` after a step, keyed by agent name."""
    return agent_infos(step_arrays(sim, out, info_keys(level)), b)
