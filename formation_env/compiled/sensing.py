"""Sensing in compiled code: :func:`formation_env.perception.sense` per environment.

:func:`sense_block` computes every field of the :class:`~formation_env.sensing.Sensing`
record of environments ``lo .. hi - 1`` in one numba-compiled loop: the relative pose to
the parent (geometry.distance_bearing), the heading difference, the range check, the
optional noise (noise.py's counter-based splitmix64 streams, re-implemented with the same
uint64 wrap-around arithmetic and index layout, so the draws are the same numbers), the
held-measurement update, message loss, the leader's relayed velocity and obstacle
sensing, the K nearest obstacles, the Kn nearest other robots and the desired
distance/bearing with their rates (formation.desired, cosine switch blend included).

The K nearest are selected by insertion into a K-slot sorted buffer while scanning the
candidates once (linear in the number of candidates, no sort): a candidate is placed
after every buffered one with a key that is not larger, so equal keys keep their index
order, exactly as numpy's stable ``argsort`` that perception.py uses.

Semantics are those of the numpy functions of perception.py, in the same order of
operations, so the two paths agree to rounding (libm vs numpy's SIMD ``sin``/``cos``/
``log1p``/``arctan2`` may differ in the last bit); every mask and every selection is
decided identically (``tests/env/test_perception_kernel.py``). A change to perception.py
must be mirrored here; that test fails otherwise.

:func:`sense_block` writes into preallocated buffers (layout below) so other compiled
code (a fused env step) can call it; :func:`sense_compiled` is the Python entry point
with the signature and return value of perception.sense. Without numba perception.sense
keeps its numpy path.

Buffer layout (all C-contiguous; B environments, F followers, K obstacle slots, Kn
neighbour slots):

- ``out_float`` (:data:`NUM_FLOAT`, B, F) float64, indexed by the ``FLOAT_*`` constants:
  the Sensing (B, F) fields, and the updated held measurement (``FLOAT_HELD_*``);
- ``out_flag`` (:data:`NUM_FLAG`, B, F) bool: ``FLAG_CONNECTED``, ``FLAG_LEADER_MESSAGE``;
- ``out_obstacle`` (:data:`NUM_OBSTACLE`, B, F, K) float64, ``OBSTACLE_*``: own and
  relayed (leader's) obstacle sensing;
- ``out_obstacle_mask`` (:data:`NUM_OBSTACLE_MASK`, B, F, K) bool, ``OBSTACLE_MASK_*``;
- ``out_neighbor`` (:data:`NUM_NEIGHBOR`, B, F, Kn) float64, ``NEIGHBOR_*``;
- ``out_neighbor_mask`` (B, F, Kn) bool.

Inputs: ``params`` (:data:`NUM_PARAMS`,) float64 indexed by the ``PARAM_*`` constants
(:func:`config_arrays`), ``formation`` (4, F) float64 (desired distance and bearing
before and after an optional switch).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from formation_env import noise
from formation_env.compiled.formation import formation_arrays
from formation_env.compiled.jit import (
    AVAILABLE,
    JIT_OPTIONS,
    PARALLEL_MIN_ROBOTS,
    contiguous,
    njit,
    run_split,
    wrap,
)
from formation_env.compiled.sensing_records import HeldArrays, SenseArgs, SensingBuffers
from formation_env.sensing import Sensing

if TYPE_CHECKING:
    from formation_env.config import EnvConfig
    from formation_env.perception import HeldMeasurement

# --------------------------------------------------------------------------- layout
# (B, F) float fields of out_float
FLOAT_DISTANCE = 0
FLOAT_BEARING = 1
FLOAT_HEADING_DIFF = 2
FLOAT_V = 3
FLOAT_OMEGA = 4
FLOAT_LEADER_V = 5
FLOAT_LEADER_OMEGA = 6
FLOAT_DESIRED_DISTANCE = 7
FLOAT_DESIRED_BEARING = 8
FLOAT_DESIRED_DISTANCE_RATE = 9
FLOAT_DESIRED_BEARING_RATE = 10
FLOAT_HELD_DISTANCE = 11
FLOAT_HELD_BEARING = 12
FLOAT_HELD_HEADING_DIFF = 13
FLOAT_DISTANCE_OFFSET = 14  # reference shaping (reference action mode): zero when sensed,
FLOAT_BEARING_OFFSET = 15  # written by the simulator before a controller tick
FLOAT_DISTANCE_OFFSET_RATE = 16
FLOAT_BEARING_OFFSET_RATE = 17
NUM_FLOAT = 18

# (B, F) bool fields of out_flag
FLAG_CONNECTED = 0
FLAG_LEADER_MESSAGE = 1
NUM_FLAG = 2

# (B, F, K) float fields of out_obstacle
OBSTACLE_DISTANCE = 0
OBSTACLE_BEARING = 1
OBSTACLE_RADIUS = 2
OBSTACLE_LEADER_DISTANCE = 3
OBSTACLE_LEADER_BEARING = 4
OBSTACLE_LEADER_RADIUS = 5
NUM_OBSTACLE = 6

# (B, F, K) bool fields of out_obstacle_mask
OBSTACLE_MASK = 0
OBSTACLE_MASK_LEADER = 1
NUM_OBSTACLE_MASK = 2

# (B, F, Kn) float fields of out_neighbor
NEIGHBOR_DISTANCE = 0
NEIGHBOR_BEARING = 1
NUM_NEIGHBOR = 2

# params
PARAM_AXLE_OFFSET = 0
PARAM_COMM_RANGE = 1
PARAM_DISTANCE_NOISE = 2
PARAM_BEARING_NOISE = 3
PARAM_VELOCITY_NOISE = 4
PARAM_MESSAGE_LOSS = 5
PARAM_HAS_SWITCH = 6  # 1.0 when the formation switches shape
PARAM_SWITCH_TIME = 7
PARAM_SWITCH_DURATION = 8
NUM_PARAMS = 9

_PI = float(np.pi)
_TWO_PI = 2.0 * np.pi
_HALF_PI = 0.5 * np.pi

# noise.py's splitmix64 constants, as uint64 so numba keeps the arithmetic in uint64
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_SEED_MUL = np.uint64(0x100000001B3)
_STREAM_MUL = np.uint64(0xD1B54A32D192ED03)
_MESSAGE_LOSS_STREAM = noise.MESSAGE_LOSS_STREAM
_S11 = np.uint64(11)
_S27 = np.uint64(27)
_S30 = np.uint64(30)
_S31 = np.uint64(31)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


# --------------------------------------------------------------------------- pieces
@njit(inline="always", **JIT_OPTIONS)
def _splitmix64(x: Any) -> Any:
    """noise._splitmix64 of one uint64 (wrap-around arithmetic)."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", **JIT_OPTIONS)
def _stream_key(seed: int, tick: int, stream: int) -> Any:
    """The per-(episode, tick, stream) key of noise.uniform (before the element index)."""
    base = _splitmix64(np.uint64(seed) * _SEED_MUL + np.uint64(stream) * _STREAM_MUL)
    return _splitmix64(base + np.uint64(tick))


@njit(inline="always", **JIT_OPTIONS)
def _uniform(key: Any, index: int) -> float:
    """noise.uniform's element ``index`` for a :func:`_stream_key`: [0, 1)."""
    bits = _splitmix64(key + np.uint64(index))
    return np.float64(bits >> _S11) * _TO_UNIT


@njit(inline="always", **JIT_OPTIONS)
def _normal(key1: Any, key2: Any, index: int) -> float:
    """noise.normal (Box-Muller) from the keys of streams 2 s and 2 s + 1."""
    u1 = _uniform(key1, index)
    u2 = _uniform(key2, index)
    return math.sqrt(-2.0 * math.log1p(-u1)) * math.cos(_TWO_PI * u2)


@njit(inline="always", **JIT_OPTIONS)
def _insert(keys: np.ndarray, index: np.ndarray, count: int, key: float, item: int) -> int:
    """Insert ``(key, item)`` into the ascending buffer ``keys[:count]`` / ``index[:count]``
    of capacity ``len(keys)`` after every entry with a key <= ``key`` (stable: equal keys
    keep their arrival order); returns the new count. A key that would land beyond the
    capacity is dropped."""
    cap = keys.shape[0]
    j = count if count < cap else cap
    while j > 0 and keys[j - 1] > key:
        j -= 1
    if j >= cap:
        return count
    last = count if count < cap else cap - 1
    for q in range(last, j, -1):
        keys[q] = keys[q - 1]
        index[q] = index[q - 1]
    keys[j] = key
    index[j] = item
    return count + 1 if count < cap else cap


# --------------------------------------------------------------------------- the block
@njit(**JIT_OPTIONS)
def sense_block(
    lo: int,
    hi: int,
    s: SenseArgs,
    time: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray,
    held: HeldArrays,
    buffers: SensingBuffers,
    neighbors: bool,
) -> None:
    """perception.sense for environments ``lo .. hi - 1`` into ``buffers`` (module
    docstring). ``s``: the scenario's inputs (:class:`SenseArgs`), ``time`` (B,) [s],
    ``poses`` (B, N, 3), ``velocities`` (B, N, 2) with robot 0 the root leader, ``held``
    the held measurement before the update (read only; the updated one goes to
    ``buffers.floats[FLOAT_HELD_*]``). ``neighbors`` False skips the neighbour fields
    (their buffers are left as they are): for a fused step whose controller tick never
    reads them (formation_env.compiled.env_step)."""
    params, formation, parents = s.params, s.formation, s.parents
    obstacles, seeds, ticks = s.obstacles, s.seeds, s.ticks
    held_distance, held_bearing, held_heading_diff = held.distance, held.bearing, held.heading_diff
    out_float, out_flag = buffers.floats, buffers.flags
    out_obstacle, out_obstacle_mask = buffers.obstacles, buffers.obstacle_masks
    out_neighbor, out_neighbor_mask = buffers.neighbors, buffers.neighbor_mask
    a = params[PARAM_AXLE_OFFSET]
    comm_range = params[PARAM_COMM_RANGE]
    distance_noise = params[PARAM_DISTANCE_NOISE]
    bearing_noise = params[PARAM_BEARING_NOISE]
    velocity_noise = params[PARAM_VELOCITY_NOISE]
    message_loss = params[PARAM_MESSAGE_LOSS]
    has_switch = params[PARAM_HAS_SWITCH] != 0.0
    switch_time = params[PARAM_SWITCH_TIME]
    switch_duration = params[PARAM_SWITCH_DURATION]
    n = poses.shape[1]
    nf = n - 1
    n_obs = obstacles.shape[1]
    k_obs = out_obstacle.shape[3]
    k_nb = out_neighbor.shape[3]
    # squared range above which a centre distance is surely >= D (sqrt only below it)
    range2_hi = comm_range * comm_range * (1.0 + 1e-12)
    # K nearest obstacles of every robot (the relay needs the parents'): keys, indices
    obs_key = np.empty((n, k_obs))
    obs_idx = np.empty((n, k_obs), dtype=np.int64)
    obs_count = np.empty(n, dtype=np.int64)
    nb_key = np.empty(k_nb)
    nb_idx = np.empty(k_nb, dtype=np.int64)
    zero = np.uint64(0)
    for b in range(lo, hi):
        t = time[b]
        seed = seeds[b]
        tick = ticks[b]
        # ---- formation.desired: the switch blend of this environment
        s_blend = 0.0
        s_rate = 0.0
        if has_switch:
            u = min(max((t - switch_time) / switch_duration, 0.0), 1.0)
            s_blend = 0.5 - 0.5 * math.cos(_PI * u)
            if u > 0.0 and u < 1.0:
                s_rate = _HALF_PI / switch_duration * math.sin(_PI * u)
        # ---- noise keys (noise.normal(stream s) draws uniform streams 2 s and 2 s + 1)
        k_d1 = k_d2 = k_b1 = k_b2 = k_h1 = k_h2 = k_v1 = k_v2 = k_w1 = k_w2 = k_msg = zero
        if distance_noise > 0:
            k_d1, k_d2 = _stream_key(seed, tick, 2), _stream_key(seed, tick, 3)
        if bearing_noise > 0:
            k_b1, k_b2 = _stream_key(seed, tick, 4), _stream_key(seed, tick, 5)
            k_h1, k_h2 = _stream_key(seed, tick, 6), _stream_key(seed, tick, 7)
        if velocity_noise > 0:
            k_v1, k_v2 = _stream_key(seed, tick, 8), _stream_key(seed, tick, 9)
            k_w1, k_w2 = _stream_key(seed, tick, 10), _stream_key(seed, tick, 11)
        if message_loss > 0:
            k_msg = _stream_key(seed, tick, _MESSAGE_LOSS_STREAM)
        # ---- perception.sense_obstacles for every robot: selection by surface distance
        for r in range(n):
            x, y = poses[b, r, 0], poses[b, r, 1]
            count = 0
            for m in range(n_obs):
                dx = obstacles[b, m, 0] - x
                dy = obstacles[b, m, 1] - y
                surface = math.sqrt(dx * dx + dy * dy) - obstacles[b, m, 2]
                if surface < comm_range:  # else its key is +inf: never reported
                    count = _insert(obs_key[r], obs_idx[r], count, surface, m)
            obs_count[r] = count
        for f in range(nf):
            r = f + 1
            p = parents[f]
            xf, yf, thf = poses[b, r, 0], poses[b, r, 1], poses[b, r, 2]
            # ---- relative pose to the parent (geometry.distance_bearing)
            xl, yl, thl = poses[b, p, 0], poses[b, p, 1], poses[b, p, 2]
            dx = (xl - a * math.cos(thl)) - xf
            dy = (yl - a * math.sin(thl)) - yf
            distance = math.hypot(dx, dy)
            bearing = wrap(thl - math.atan2(dy, dx))
            heading_diff = wrap(thl - thf)
            connected = distance < comm_range
            v = velocities[b, r, 0]
            w = velocities[b, r, 1]
            if distance_noise > 0:
                distance = distance + distance_noise * _normal(k_d1, k_d2, f)
                if distance < 1e-3:  # np.maximum(distance, 1e-3), NaN stays NaN
                    distance = 1e-3
            if bearing_noise > 0:
                bearing = wrap(bearing + bearing_noise * _normal(k_b1, k_b2, f))
                heading_diff = wrap(heading_diff + bearing_noise * _normal(k_h1, k_h2, f))
            if velocity_noise > 0:
                v = v + velocity_noise * _normal(k_v1, k_v2, f)
                w = w + velocity_noise * _normal(k_w1, k_w2, f)
            if not connected:  # the sensor keeps its last in-range measurement
                distance = held_distance[b, f]
                bearing = held_bearing[b, f]
                heading_diff = held_heading_diff[b, f]
            message = connected
            if message_loss > 0 and connected:
                message = _uniform(k_msg, f) >= message_loss
            out_float[FLOAT_DISTANCE, b, f] = distance
            out_float[FLOAT_BEARING, b, f] = bearing
            out_float[FLOAT_HEADING_DIFF, b, f] = heading_diff
            out_float[FLOAT_HELD_DISTANCE, b, f] = distance
            out_float[FLOAT_HELD_BEARING, b, f] = bearing
            out_float[FLOAT_HELD_HEADING_DIFF, b, f] = heading_diff
            out_float[FLOAT_V, b, f] = v
            out_float[FLOAT_OMEGA, b, f] = w
            for row in range(FLOAT_DISTANCE_OFFSET, FLOAT_BEARING_OFFSET_RATE + 1):
                out_float[row, b, f] = 0.0
            out_float[FLOAT_LEADER_V, b, f] = velocities[b, p, 0] if message else 0.0
            out_float[FLOAT_LEADER_OMEGA, b, f] = velocities[b, p, 1] if message else 0.0
            out_flag[FLAG_CONNECTED, b, f] = connected
            out_flag[FLAG_LEADER_MESSAGE, b, f] = message
            # ---- formation.desired
            d0, p0 = formation[0, f], formation[1, f]
            if has_switch:
                dd = formation[2, f] - d0
                dp = formation[3, f] - p0
                out_float[FLOAT_DESIRED_DISTANCE, b, f] = d0 + dd * s_blend
                out_float[FLOAT_DESIRED_BEARING, b, f] = p0 + dp * s_blend
                out_float[FLOAT_DESIRED_DISTANCE_RATE, b, f] = dd * s_rate
                out_float[FLOAT_DESIRED_BEARING_RATE, b, f] = dp * s_rate
            else:
                out_float[FLOAT_DESIRED_DISTANCE, b, f] = d0
                out_float[FLOAT_DESIRED_BEARING, b, f] = p0
                out_float[FLOAT_DESIRED_DISTANCE_RATE, b, f] = 0.0
                out_float[FLOAT_DESIRED_BEARING_RATE, b, f] = 0.0
            # ---- own obstacles, and the parent's relayed when its message arrived
            for side in range(2):
                src = r if side == 0 else p
                relay = side == 1
                count = obs_count[src] if (message or not relay) else 0
                for j in range(k_obs):
                    key = obs_key[src, j] if j < count else np.inf
                    if j < count and key > -np.inf:  # a finite key (all keys are < D)
                        m = obs_idx[src, j]
                        ox = obstacles[b, m, 0] - poses[b, src, 0]
                        oy = obstacles[b, m, 1] - poses[b, src, 1]
                        out_obstacle[3 * side + OBSTACLE_DISTANCE, b, f, j] = key
                        out_obstacle[3 * side + OBSTACLE_BEARING, b, f, j] = wrap(
                            math.atan2(oy, ox) - poses[b, src, 2]
                        )
                        out_obstacle[3 * side + OBSTACLE_RADIUS, b, f, j] = obstacles[b, m, 2]
                        out_obstacle_mask[side, b, f, j] = True
                    else:
                        out_obstacle[3 * side + OBSTACLE_DISTANCE, b, f, j] = 0.0
                        out_obstacle[3 * side + OBSTACLE_BEARING, b, f, j] = 0.0
                        out_obstacle[3 * side + OBSTACLE_RADIUS, b, f, j] = 0.0
                        out_obstacle_mask[side, b, f, j] = False
            # ---- perception._neighbors: the Kn nearest other robots by centre distance
            if not neighbors:
                continue
            count = 0
            for q in range(n):
                if q == r:
                    continue
                ex = poses[b, q, 0] - xf
                ey = poses[b, q, 1] - yf
                s2 = ex * ex + ey * ey
                if s2 < range2_hi:
                    dq = math.sqrt(s2)
                    if dq < comm_range:
                        count = _insert(nb_key, nb_idx, count, dq, q)
            for j in range(k_nb):
                if j < count:
                    q = nb_idx[j]
                    ex = poses[b, q, 0] - xf
                    ey = poses[b, q, 1] - yf
                    out_neighbor[NEIGHBOR_DISTANCE, b, f, j] = nb_key[j]
                    out_neighbor[NEIGHBOR_BEARING, b, f, j] = wrap(math.atan2(ey, ex) - thf)
                    out_neighbor_mask[b, f, j] = True
                else:
                    out_neighbor[NEIGHBOR_DISTANCE, b, f, j] = 0.0
                    out_neighbor[NEIGHBOR_BEARING, b, f, j] = 0.0
                    out_neighbor_mask[b, f, j] = False


# --------------------------------------------------------------------------- Python side
_CONFIG_CACHE: dict[int, tuple[Any, ...]] = {}


def config_arrays(config: EnvConfig) -> tuple[np.ndarray, np.ndarray, int, int]:
    """``(params, formation, K, Kn)`` of a scenario for :func:`sense_block` (cached per
    config object: configs are frozen)."""
    hit = _CONFIG_CACHE.get(id(config))
    if hit is not None and hit[0] is config:
        return hit[1]
    sc = config.sensing
    d0, p0, d1, p1, has_switch, switch_time, switch_duration = formation_arrays(config.formation)
    params = np.zeros(NUM_PARAMS)
    params[PARAM_AXLE_OFFSET] = config.model.robot.axle_offset
    params[PARAM_COMM_RANGE] = sc.comm_range
    params[PARAM_DISTANCE_NOISE] = sc.distance_noise
    params[PARAM_BEARING_NOISE] = sc.bearing_noise
    params[PARAM_VELOCITY_NOISE] = sc.velocity_noise
    params[PARAM_MESSAGE_LOSS] = sc.message_loss
    params[PARAM_HAS_SWITCH] = 1.0 if has_switch else 0.0
    params[PARAM_SWITCH_TIME] = switch_time
    params[PARAM_SWITCH_DURATION] = switch_duration
    formation = np.ascontiguousarray(np.stack([d0, p0, d1, p1]), dtype=np.float64)
    value = (params, formation, int(sc.max_obstacles), int(sc.max_neighbors))
    if len(_CONFIG_CACHE) >= 64:
        _CONFIG_CACHE.clear()
    _CONFIG_CACHE[id(config)] = (config, value)  # the config itself keeps its id unique
    return value


def new_buffers(batch: int, followers: int, k_obs: int, k_nb: int) -> SensingBuffers:
    """Fresh :class:`SensingBuffers` for B environments, F followers, K obstacle and Kn
    neighbour slots."""
    b, nf = batch, followers
    return SensingBuffers(
        np.empty((NUM_FLOAT, b, nf)),
        np.empty((NUM_FLAG, b, nf), dtype=np.bool_),
        np.empty((NUM_OBSTACLE, b, nf, k_obs)),
        np.empty((NUM_OBSTACLE_MASK, b, nf, k_obs), dtype=np.bool_),
        np.empty((NUM_NEIGHBOR, b, nf, k_nb)),
        np.empty((b, nf, k_nb), dtype=np.bool_),
    )


def record(time: np.ndarray, buffers: SensingBuffers) -> Sensing:
    """The :class:`Sensing` record whose fields are views into ``buffers``."""
    out_float, out_flag, out_obstacle, out_obstacle_mask, out_neighbor, out_neighbor_mask = buffers
    (
        distance,
        bearing,
        heading_diff,
        v,
        omega,
        leader_v,
        leader_omega,
        desired_distance,
        desired_bearing,
        desired_distance_rate,
        desired_bearing_rate,
        _,
        _,
        _,
        distance_offset,
        bearing_offset,
        distance_offset_rate,
        bearing_offset_rate,
    ) = out_float
    connected, message = out_flag
    o_dist, o_bear, o_rad, lo_dist, lo_bear, lo_rad = out_obstacle
    o_mask, lo_mask = out_obstacle_mask
    nb_dist, nb_bear = out_neighbor
    return Sensing.from_fields(
        dict(
            time=np.array(time, dtype=np.float64),
            distance=distance,
            bearing=bearing,
            heading_diff=heading_diff,
            v=v,
            omega=omega,
            leader_v=leader_v,
            leader_omega=leader_omega,
            connected=connected,
            leader_message=message,
            obstacle_distance=o_dist,
            obstacle_bearing=o_bear,
            obstacle_radius=o_rad,
            obstacle_mask=o_mask,
            leader_obstacle_distance=lo_dist,
            leader_obstacle_bearing=lo_bear,
            leader_obstacle_radius=lo_rad,
            leader_obstacle_mask=lo_mask,
            neighbor_distance=nb_dist,
            neighbor_bearing=nb_bear,
            neighbor_mask=out_neighbor_mask,
            desired_distance=desired_distance,
            desired_bearing=desired_bearing,
            desired_distance_rate=desired_distance_rate,
            desired_bearing_rate=desired_bearing_rate,
            distance_offset=distance_offset,
            bearing_offset=bearing_offset,
            distance_offset_rate=distance_offset_rate,
            bearing_offset_rate=bearing_offset_rate,
        )
    )


def sense_buffers(
    config: EnvConfig,
    time: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray,
    obstacles: np.ndarray,
    parents: np.ndarray,
    held: HeldMeasurement,
    seeds: np.ndarray,
    tick: np.ndarray | int,
    parallel: bool | None = None,
) -> SensingBuffers:
    """:func:`sense_compiled` up to the output buffers (fresh ones, see
    :func:`new_buffers`); rebinds ``held`` to the updated held measurement."""
    if not AVAILABLE:
        raise RuntimeError(
            "formation_env.compiled.sensing needs numba (a dependency of "
            "formation-env: pip install numba; or unset "
            "FORMATION_ENV_DISABLE_NUMBA)"
        )
    params, formation, k_obs, k_nb = config_arrays(config)
    poses = contiguous(poses)
    b, n = poses.shape[0], poses.shape[1]
    ticks = np.asarray(tick)
    if ticks.ndim == 0:
        ticks = np.full(b, ticks, dtype=np.int64)
    buffers = new_buffers(b, n - 1, k_obs, k_nb)
    c = contiguous
    args = (
        SenseArgs(
            params,
            formation,
            c(parents, np.int64),
            c(obstacles),
            c(seeds, np.int64),
            c(ticks, np.int64),
        ),
        c(time),
        poses,
        c(velocities),
        HeldArrays(c(held.distance), c(held.bearing), c(held.heading_diff)),
        buffers,
        True,
    )
    if parallel is None:
        parallel = b * (n - 1) >= PARALLEL_MIN_ROBOTS
    run_split(sense_block, b, args, parallel)
    out_float = buffers[0]
    held.distance = out_float[FLOAT_HELD_DISTANCE]
    held.bearing = out_float[FLOAT_HELD_BEARING]
    held.heading_diff = out_float[FLOAT_HELD_HEADING_DIFF]
    return buffers


def sense_compiled(
    config: EnvConfig,
    time: np.ndarray,
    poses: np.ndarray,
    velocities: np.ndarray,
    obstacles: np.ndarray,
    parents: np.ndarray,
    held: HeldMeasurement,
    seeds: np.ndarray,
    tick: np.ndarray | int,
    parallel: bool | None = None,
) -> Sensing:
    """perception.sense on the compiled path: same arguments, same record (to rounding),
    same update of ``held`` (its arrays are rebound to new ones, never written in place).

    Every call returns fresh arrays (views into a few new buffers), so a record kept from
    an earlier call is never overwritten. ``parallel``: split the environments over
    :data:`formation_env.compiled.jit.THREADS` threads (None: when B * F >=
    :data:`PARALLEL_MIN_ROBOTS`); results are identical either way."""
    return record(
        time,
        sense_buffers(
            config, time, poses, velocities, obstacles, parents, held, seeds, tick, parallel
        ),
    )
