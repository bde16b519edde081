"""The compiled sensing (formation_env.compiled.sensing) against perception.sense's numpy path.

Stated tolerance: every float field agrees to 1e-12 relative to 1 + |value| (angles
compared on the circle, so a value at -pi on one path and pi on the other counts as
equal), every bool field is identical, and the held measurement is updated to the same
values. Both paths use the same formulas in the same order; only libm vs numpy's SIMD
``sin``/``cos``/``log1p``/``arctan2`` may differ in the last bit, so most fields agree bit
for bit. Which obstacles and neighbours are reported, and in which slot, must be the same
exactly, including ties (numpy's stable argsort: the lower index first).

States come from the numpy simulator (``fast=False``) with the PPC on every preset, plus
hand-made scenes on an integer grid (many exactly equal distances), with noise and
message loss on and off. Needs numba (a dependency); skipped without it.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import pytest

pytest.importorskip("numba")

from formation_env import perception  # noqa: E402
from formation_env.compiled import jit  # noqa: E402
from formation_env.compiled import sensing as perception_kernel  # noqa: E402
from formation_env.config import EnvConfig  # noqa: E402
from formation_env.core import FormationSim  # noqa: E402
from formation_env.geometry import wrap_angle  # noqa: E402
from formation_env.perception import HeldMeasurement  # noqa: E402
from formation_env.presets import get_preset, list_presets  # noqa: E402
from formation_env.sensing import Sensing  # noqa: E402

if not jit.AVAILABLE:  # pragma: no cover
    pytest.skip("numba disabled (FORMATION_ENV_DISABLE_NUMBA)", allow_module_level=True)

TOL = 1e-12
ANGLES = {
    "bearing",
    "heading_diff",
    "obstacle_bearing",
    "leader_obstacle_bearing",
    "neighbor_bearing",
}
NOISE = {
    "sensing.distance_noise": 0.05,
    "sensing.bearing_noise": 0.05,
    "sensing.velocity_noise": 0.1,
    "sensing.message_loss": 0.3,
}
WORST: dict[str, float] = {"difference": 0.0}  # largest difference seen in this module


# --------------------------------------------------------------------------- helpers
Inputs = tuple[
    EnvConfig,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    HeldMeasurement,
    np.ndarray,
    Any,
]


def sim_inputs(sim: FormationSim, config: EnvConfig | None = None) -> Inputs:
    st = sim.state
    assert st is not None
    poses, vel = sim.robot_arrays()
    return (
        config or sim.config,
        st.time.copy(),
        poses,
        vel,
        st.episode.obstacles.copy(),
        sim.parents,
        st.held,
        st.episode.seeds.copy(),
        st.ticks.copy(),
    )


def both(inputs: Inputs) -> tuple[Sensing, Sensing, HeldMeasurement, HeldMeasurement]:
    """Both paths on the same inputs, each with its own copy of ``held``."""
    config, time, poses, vel, obstacles, parents, held, seeds, tick = inputs
    held_np, held_fast = copy.deepcopy(held), copy.deepcopy(held)
    ref = perception.sense(config, time, poses, vel, obstacles, parents, held_np, seeds, tick)
    got = perception.sense(
        config, time, poses, vel, obstacles, parents, held_fast, seeds, tick, fast=True
    )
    return ref, got, held_np, held_fast


def assert_close(name: str, x: np.ndarray, y: np.ndarray, angle: bool = False) -> None:
    assert x.shape == y.shape and x.dtype == y.dtype, (name, x.shape, y.shape, x.dtype, y.dtype)
    if x.dtype == np.bool_:
        assert np.array_equal(x, y), f"{name}: {np.argwhere(x != y)[:5]}"
        return
    if not x.size:
        return
    diff = np.abs(wrap_angle(x - y)) if angle else np.abs(x - y)
    rel = diff / (1.0 + np.abs(x))
    assert not np.any(np.isnan(x) != np.isnan(y)), name
    worst = float(np.nanmax(rel, initial=0.0))
    WORST["difference"] = max(WORST["difference"], worst)
    assert worst <= TOL, f"{name}: {worst:.3g} at {np.unravel_index(np.nanargmax(rel), rel.shape)}"


def assert_same_sensing(ref: Sensing, got: Sensing, what: str = "") -> None:
    for field in dataclasses.fields(Sensing):
        assert_close(
            f"{what} {field.name}",
            getattr(ref, field.name),
            getattr(got, field.name),
            field.name in ANGLES,
        )


def assert_same_held(a: HeldMeasurement, b: HeldMeasurement) -> None:
    for name in ("distance", "bearing", "heading_diff"):
        assert_close(f"held.{name}", getattr(a, name), getattr(b, name), name != "distance")


def check(inputs: Inputs, what: str = "") -> tuple[Sensing, Sensing]:
    ref, got, held_np, held_fast = both(inputs)
    assert_same_sensing(ref, got, what)
    assert_same_held(held_np, held_fast)
    return ref, got


def near_obstacles(poses: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """(B, count, 3) obstacles within a few metres of random robots (many in range)."""
    b, n = poses.shape[:2]
    who = rng.integers(0, n, (b, count))
    centre = np.take_along_axis(poses[..., :2], who[..., None], axis=1)
    offset = rng.uniform(-6.0, 6.0, (b, count, 2))
    radius = rng.uniform(0.2, 1.0, (b, count, 1))
    return np.concatenate([centre + offset, radius], axis=-1)


def grid_scene(
    config: EnvConfig, batch: int, num_obstacles: int, rng: np.random.Generator, spread: int = 4
) -> Inputs:
    """Robots and obstacles on an integer grid (many exactly equal distances: ties in
    every selection), integer radii halves, random headings, held values, seeds, ticks."""
    n = config.num_followers + 1
    poses = np.concatenate(
        [
            rng.integers(-spread, spread + 1, (batch, n, 2)).astype(float),
            rng.uniform(-np.pi, np.pi, (batch, n, 1)),
        ],
        axis=-1,
    )
    poses[:, :, 2][rng.random((batch, n)) < 0.2] = np.pi  # headings on the wrap boundary
    vel = rng.normal(0.0, 1.0, (batch, n, 2))
    obstacles = np.concatenate(
        [
            rng.integers(-spread, spread + 1, (batch, num_obstacles, 2)).astype(float),
            rng.integers(1, 3, (batch, num_obstacles, 1)) * 0.5,
        ],
        axis=-1,
    )
    f = config.num_followers
    held = HeldMeasurement(
        rng.uniform(0, 5, (batch, f)),
        rng.uniform(-3, 3, (batch, f)),
        rng.uniform(-3, 3, (batch, f)),
    )
    seeds = rng.integers(0, 2**62, batch)
    ticks = rng.integers(0, 2**40, batch)
    time = rng.uniform(0.0, 30.0, batch)
    return (
        config,
        time,
        poses,
        vel,
        obstacles,
        np.asarray(config.formation.parents),
        held,
        seeds,
        ticks,
    )


# --------------------------------------------------------------------------- presets
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noisy"])
@pytest.mark.parametrize("preset", list(list_presets()))
def test_every_preset_agrees_with_numpy(preset: str, noisy: bool) -> None:
    """States of the PPC closed loop (random residual actions), and the same states with
    obstacles moved next to the robots."""
    config = get_preset(preset, **(NOISE if noisy else {}))
    rng = np.random.default_rng(sum(map(ord, preset)) + noisy)
    b = 3
    sim = FormationSim(config, batch_size=b, controller="ppc", fast=False)
    sim.reset(rng.integers(0, 10_000, b))
    f = config.num_followers
    for step in range(1, 7):
        sim.step(rng.uniform(-0.3, 0.3, (b, f, 2)))
        if step in (1, 3, 6):
            inputs = sim_inputs(sim)
            check(inputs, f"{preset} step {step}")
            moved = inputs[:4] + (near_obstacles(inputs[2], 5, rng),) + inputs[5:]
            ref, _ = check(moved, f"{preset} step {step}, near obstacles")
            assert ref.obstacle_mask.any()  # the moved obstacles are in sensing range


def test_simulator_record_reproduced() -> None:
    """The compiled record equals the one the simulator itself made (noise and loss on)."""
    config = get_preset("obstacles", **NOISE)
    sim = FormationSim(config, batch_size=4, controller="ppc", fast=False)
    sim.reset([1, 2, 3, 4])
    for _ in range(3):
        sim.step(np.zeros((4, 3, 2)))
    st = sim.state
    assert st is not None and sim.last_sensing is not None
    # st.held is already updated by that record; sensing again from it gives the same
    # record (where connected it is measured anew, elsewhere the held value is that record's)
    ref, got = check(sim_inputs(sim))
    assert_same_sensing(sim.last_sensing, got, "simulator record")


# --------------------------------------------------------------------------- hand-made scenes
@pytest.mark.parametrize("num_obstacles", [0, 1, 2, 3, 12])
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noisy"])
def test_ties_and_obstacle_counts(num_obstacles: int, noisy: bool) -> None:
    """Integer grids: exactly equal distances everywhere (order must be the stable
    argsort's), zero, fewer, equal and more obstacles than K slots, robots in and out of
    range of their parents (held values), headings at pi."""
    rng = np.random.default_rng(100 + num_obstacles + 7 * noisy)
    over = {"sensing.max_obstacles": 3, "sensing.max_neighbors": 4, **(NOISE if noisy else {})}
    for preset, spread in (("default", 3), ("large", 5), ("large", 9)):
        config = get_preset(preset, **over)
        inputs = grid_scene(config, 8, num_obstacles, rng, spread)
        ref, got = check(inputs, f"{preset} spread {spread}")
        if num_obstacles == 0:
            assert not got.obstacle_mask.any() and not got.leader_obstacle_mask.any()
    assert ref.connected.any() and not ref.connected.all()


def test_tie_order_is_the_stable_argsort() -> None:
    """Two obstacles at exactly the same surface distance: the lower index in the first
    slot; the same for two robots at the same centre distance."""
    config = get_preset("default", **{"sensing.max_obstacles": 2, "sensing.max_neighbors": 2})
    poses = np.array([[[0.0, 0.0, 0.0], [-3.0, 0.0, 0.5], [0.0, -3.0, 0.0], [-3.0, -3.0, 0.0]]])
    # follower 0 at (-3, 0): obstacles 0 and 2 at 2 m on either side (surface 1.5 m),
    # obstacle 1 at 4 m (in range, but beyond the K = 2 slots)
    obstacles = np.array([[[-1.0, 0.0, 0.5], [-3.0, 4.0, 0.5], [-5.0, 0.0, 0.5]]])
    inputs = (
        config,
        np.zeros(1),
        poses,
        np.zeros((1, 4, 2)),
        obstacles,
        np.asarray(config.formation.parents),
        HeldMeasurement(*np.zeros((3, 1, 3))),
        np.zeros(1, dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )
    ref, got = check(inputs)
    np.testing.assert_array_equal(got.obstacle_distance[0, 0], [1.5, 1.5])
    # slot 0 holds obstacle 0 (bearing of (+2, 0) minus heading 0.5), slot 1 obstacle 2
    np.testing.assert_allclose(got.obstacle_bearing[0, 0], [-0.5, np.pi - 0.5])
    # follower 0's neighbours: the leader and follower 2, both at 3 m: leader first
    np.testing.assert_array_equal(got.neighbor_distance[0, 0], [3.0, 3.0])
    np.testing.assert_allclose(got.neighbor_bearing[0, 0], [-0.5, -np.pi / 2 - 0.5])


def test_noisy_distance_floor() -> None:
    """Followers exactly at their parent's rear-axle point: the noisy distance is floored
    at 1 mm (np.maximum) on both paths."""
    config = get_preset("default", **NOISE)
    a = config.model.robot.axle_offset
    rng = np.random.default_rng(8)
    inputs = grid_scene(config, 16, 1, rng)
    poses = inputs[2]
    for f, p in enumerate(config.formation.parents):
        th = poses[:, p, 2]
        poses[:, f + 1, 0] = poses[:, p, 0] - a * np.cos(th)
        poses[:, f + 1, 1] = poses[:, p, 1] - a * np.sin(th)
    ref, _ = check(inputs)
    assert np.any(ref.distance == 1e-3)


def test_formation_switch_blend_and_rates() -> None:
    """Desired values and rates before, during and after the switch window."""
    config = get_preset("formation-switch")
    rng = np.random.default_rng(5)
    inputs = grid_scene(config, 9, 2, rng)
    fs = config.formation
    assert fs.switch_time is not None
    t0, dt = fs.switch_time, fs.switch_duration
    time = np.array(
        [
            0.0,
            t0 - 1e-9,
            t0,
            t0 + 0.1,
            t0 + dt / 3,
            t0 + dt / 2,
            t0 + dt - 1e-9,
            t0 + dt,
            t0 + 2 * dt,
        ]
    )
    ref, got = check((inputs[0], time) + inputs[2:])
    assert np.all(got.desired_distance_rate[[0, 1, 2, 7, 8]] == 0.0)
    assert np.all(np.any(got.desired_bearing_rate[3:7] != 0.0, axis=1))  # inside the window


def test_scalar_tick_and_non_contiguous_inputs() -> None:
    """A scalar tick (noise.uniform accepts one) and strided or integer inputs."""
    config = get_preset("large", **NOISE)
    rng = np.random.default_rng(9)
    config_, time, poses, vel, obstacles, parents, held, seeds, _ = grid_scene(config, 6, 4, rng)
    wide = np.concatenate([poses, poses], axis=-1)[..., :3]  # not C-contiguous
    _, got = check(
        (config_, time, wide, vel, obstacles, parents.astype(np.int32), held, seeds, 12345)
    )
    assert got.distance.shape == (6, config.num_followers)


# --------------------------------------------------------------------------- record semantics
def test_results_independent_of_batch_and_threads() -> None:
    """Batch of 7 vs each environment alone, and the threaded split: bit-identical."""
    config = get_preset("large", **NOISE)
    rng = np.random.default_rng(3)
    config_, time, poses, vel, obstacles, parents, held, seeds, ticks = grid_scene(
        config, 7, 6, rng, 6
    )
    whole = perception_kernel.sense_compiled(
        config_,
        time,
        poses,
        vel,
        obstacles,
        parents,
        copy.deepcopy(held),
        seeds,
        ticks,
        parallel=False,
    )
    split = perception_kernel.sense_compiled(
        config_,
        time,
        poses,
        vel,
        obstacles,
        parents,
        copy.deepcopy(held),
        seeds,
        ticks,
        parallel=True,
    )
    for i in range(7):
        one_held = HeldMeasurement(
            held.distance[i : i + 1].copy(),
            held.bearing[i : i + 1].copy(),
            held.heading_diff[i : i + 1].copy(),
        )
        one = perception_kernel.sense_compiled(
            config_,
            time[i : i + 1],
            poses[i : i + 1],
            vel[i : i + 1],
            obstacles[i : i + 1],
            parents,
            one_held,
            seeds[i : i + 1],
            ticks[i : i + 1],
        )
        for field in dataclasses.fields(Sensing):
            name = field.name
            np.testing.assert_array_equal(getattr(one, name)[0], getattr(whole, name)[i], name)
    for field in dataclasses.fields(Sensing):
        np.testing.assert_array_equal(getattr(split, field.name), getattr(whole, field.name))


def test_held_rebound_and_records_never_overwritten() -> None:
    """Like the numpy path: ``held`` gets new arrays (the old ones are left alone), a record
    kept from an earlier call is not changed by later calls, and arrays are writable."""
    config = get_preset("default", **NOISE)
    rng = np.random.default_rng(11)
    inputs = grid_scene(config, 4, 3, rng, 6)
    config_, time, poses, vel, obstacles, parents, held, seeds, ticks = inputs
    old = (held.distance, held.bearing, held.heading_diff)
    old_values = [x.copy() for x in old]
    first = perception.sense(*inputs[:6], held, seeds, ticks, fast=True)
    kept = copy.deepcopy(first)
    assert held.distance is not old[0] and held.bearing is not old[1]
    for arr, val in zip(old, old_values, strict=True):
        np.testing.assert_array_equal(arr, val)
    np.testing.assert_array_equal(held.distance, first.distance)
    assert not np.shares_memory(held.distance, first.distance)
    held.distance[:] = -1.0  # as a partial reset does (state.assign)
    poses2 = poses + 0.25
    perception.sense(
        config_, time + 1, poses2, vel, obstacles, parents, held, seeds, ticks + 1, fast=True
    )
    assert_same_sensing(kept, first, "kept record")


def test_fast_flag_falls_back_without_numba(monkeypatch: pytest.MonkeyPatch) -> None:
    config = get_preset("default")
    rng = np.random.default_rng(2)
    inputs = grid_scene(config, 2, 2, rng)
    called: list[bool] = []
    monkeypatch.setattr(perception, "sense_compiled", lambda *a, **k: called.append(True))
    monkeypatch.setattr(jit, "AVAILABLE", False)
    assert isinstance(perception.sense(*inputs, fast=True), Sensing) and not called


def test_report_largest_difference() -> None:
    """Not a check: prints the largest difference seen by this module (run last)."""
    print(f"\nlargest compiled-vs-numpy difference: {WORST['difference']:.3g}")
    assert WORST["difference"] <= TOL
