"""Episode sampling: the obstacles placed on the followers' nominal paths.

``scenario.sample_episode`` computes the noise-free leader track without a loop over the
RK4 steps; these tests hold it to the straightforward step-by-step loop over
``dynamics.rk4_leader`` bit for bit (exact equality of the float64 bytes), on many seeds,
on every preset with obstacles, and on every leader kind.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from formation_env import get_preset
from formation_env.config import LEADER_KINDS, EnvConfig, Obstacle, ObstacleConfig
from formation_env.dynamics import rk4_leader
from formation_env.geometry import slot_position
from formation_env.leader import LeaderParams, leader_velocity, sample_leader
from formation_env.scenario import place_obstacles, sample_batch, sample_episode, start_clearance

OBSTACLE_PRESETS = (
    "obstacles",
    "faults-heavy",
    "obstacles-simultaneous",
    "obstacle-behind",
    "obstacle-inboard",
)


def reference_obstacles(config: EnvConfig, seed: int) -> np.ndarray:
    """The obstacles of episode ``seed`` computed step by step (one ``rk4_leader`` call per
    0.05 s of the leader's track), from the same random streams as ``sample_episode``."""
    rng = np.random.default_rng(int(seed))
    _, _, _, r_lead, r_obs, _ = rng.spawn(6)
    leader = sample_leader(config.leader, r_lead)
    oc = config.obstacles
    out = [(o.x, o.y, o.radius) for o in oc.fixed]
    if not oc.on_paths:
        return np.array(out, dtype=float).reshape(-1, 3)
    a = config.model.robot.axle_offset
    times = r_obs.uniform(
        oc.encounter_time[0], oc.encounter_time[1], len(oc.on_paths)
    ) + oc.stagger * np.arange(len(oc.on_paths))
    h = 0.05
    steps = int(np.ceil(float(times.max()) / h))
    lp = LeaderParams(
        **{fl.name: np.asarray(getattr(leader, fl.name))[None] for fl in fields(LeaderParams)}
    )
    pose = np.zeros((1, 3))
    track = [pose[0].copy()]
    for s in range(steps):
        pose = rk4_leader(pose, lambda tt: leader_velocity(lp, tt), np.array([s * h]), h, a)
        track.append(pose[0].copy())
    fm = config.formation
    for k, t_enc in zip(oc.on_paths, times, strict=True):
        lpose = track[min(int(round(t_enc / h)), steps)]
        poses = {0: lpose}
        for j in range(k + 1):
            parent = poses[fm.parents[j]]
            x, y = slot_position(parent, np.float64(fm.distance[j]), np.float64(fm.bearing[j]), a)
            poses[j + 1] = np.array([x, y, lpose[2]])
        x, y, th = poses[k + 1]
        off = (-1.0 if fm.bearing[k] < 0 else 1.0) * oc.lateral_offset
        out.append((x - off * np.sin(th), y + off * np.cos(th), oc.radius))
    return np.array(out, dtype=float).reshape(-1, 3)


def first_draw(config: EnvConfig, seed: int) -> np.ndarray:
    """``scenario.place_obstacles`` on episode ``seed``'s streams: the obstacles before any
    redraw (sampling redraws them when one would start in collision with a follower)."""
    rng = np.random.default_rng(int(seed))
    _, _, _, r_lead, r_obs, _ = rng.spawn(6)
    return place_obstacles(config, sample_leader(config.leader, r_lead), r_obs)


def sampled(config: EnvConfig, seed: int) -> np.ndarray:
    """``first_draw``, checked to be what ``sample_episode`` uses when it starts clear."""
    first = first_draw(config, seed)
    try:
        ep = sample_episode(config, seed)
    except ValueError:  # no draw is clear (obstacles met at t = 0 on the slots)
        return first
    if start_clearance(config, first, ep["followers"]).min() >= 0.0:
        assert ep["obstacles"].tobytes() == first.tobytes()
    else:
        assert start_clearance(config, ep["obstacles"], ep["followers"]).min() >= 0.0
    return first


def assert_bits_equal(got: np.ndarray, want: np.ndarray, what: str) -> None:
    assert got.dtype == want.dtype and got.shape == want.shape, what
    assert got.tobytes() == want.tobytes(), (
        f"{what}: not bit for bit equal; max |diff| {np.max(np.abs(got - want)):.3g}"
    )


def short_track(kind: str) -> EnvConfig:
    """Every follower gets an obstacle met within 0.3-3.5 s (a short reference loop), with
    a stagger, an inboard offset and a fixed obstacle; leader of the given kind."""
    cfg = get_preset(
        "default",
        **{
            "leader.kind": kind,
            "leader.turn_rate": 0.4,
            "leader.period": 4.0,
            "leader.turn_time": 1.0,
        },
    )
    return cfg.replace(
        obstacles=ObstacleConfig(
            fixed=(Obstacle(x=4.0, y=-2.0, radius=0.3),),
            on_paths=(0, 1, 2),
            radius=0.4,
            encounter_time=(0.3, 2.5),
            stagger=0.5,
            lateral_offset=-0.4,
        )
    )


@pytest.mark.parametrize("preset", OBSTACLE_PRESETS)
def test_path_obstacles_match_step_by_step_loop_on_presets(preset):
    cfg = get_preset(preset)
    for seed in (0, 7, 123, 2**31 + 5):
        want = reference_obstacles(cfg, seed)
        assert want.shape == (len(cfg.obstacles.on_paths), 3)
        assert_bits_equal(sampled(cfg, seed), want, f"{preset} seed {seed}")


@pytest.mark.parametrize("kind", LEADER_KINDS)
def test_path_obstacles_match_step_by_step_loop_for_every_leader_kind(kind):
    cfg = short_track(kind)
    for seed in range(20):
        want = reference_obstacles(cfg, seed)
        assert want.shape == (4, 3)
        assert_bits_equal(sampled(cfg, seed), want, f"{kind} seed {seed}")


def test_batch_obstacles_match_per_seed_reference_and_no_obstacle_edge_cases():
    cfg = get_preset("obstacles")
    seeds = np.array([3, 99, 4242, 10**9])
    batch = sample_batch(cfg, seeds)
    assert_bits_equal(
        batch.obstacles, np.stack([sample_episode(cfg, s)["obstacles"] for s in seeds]), "batch"
    )
    for s in seeds:
        assert_bits_equal(sampled(cfg, s), reference_obstacles(cfg, s), f"seed {s}")
    # an encounter at t = 0 (no RK4 step at all) and presets without path obstacles
    at_start = cfg.replace(obstacles=ObstacleConfig(on_paths=(1,), encounter_time=(0.0, 0.0)))
    assert_bits_equal(
        first_draw(at_start, 5), reference_obstacles(at_start, 5), "encounter at t = 0"
    )
    assert sample_episode(get_preset("default"), 5)["obstacles"].shape == (0, 3)


@pytest.mark.slow
@pytest.mark.parametrize("preset", OBSTACLE_PRESETS)
def test_path_obstacles_match_step_by_step_loop_many_seeds(preset):
    cfg = get_preset(preset)
    for seed in range(200):
        assert_bits_equal(
            sampled(cfg, seed), reference_obstacles(cfg, seed), f"{preset} seed {seed}"
        )
