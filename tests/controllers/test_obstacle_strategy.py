"""Bearing modification (6)-(7) and the initiation range (23): geometry in world frame."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.obstacle_strategy import ObstacleStrategyConfig, avoidance_range, modified_bearing
from baselines.testing import follower_at, sensing_from_world

A = 0.3
D_DES = 3.0
R_A = 2.8


def _world(leader, psi_follower, psi_d, obstacles, relay=True, d_follower=D_DES):
    """One env per row: leader poses (B, 3), follower bearing (B,), obstacles (B, K, 3)."""
    leader = np.asarray(leader, dtype=float)[:, None, :]
    psi_follower = np.asarray(psi_follower, dtype=float)[:, None]
    follower = follower_at(leader, d_follower, psi_follower, leader[..., 2] + 0.1, A)
    s = sensing_from_world(
        leader,
        follower,
        axle_offset=A,
        desired_distance=D_DES,
        desired_bearing=np.asarray(psi_d, dtype=float)[:, None],
        obstacles=np.asarray(obstacles, dtype=float),
        relay=relay,
    )
    return s, leader, follower


def _point(leader, bearing):
    """World point at D_DES and ``bearing`` from the leader (B, 1, 3) -> (B, 1, 2)."""
    return follower_at(leader, D_DES, bearing, 0.0, A)[..., :2]


def _rear_axle(leader):
    return leader[..., :2] - A * np.stack([np.cos(leader[..., 2]), np.sin(leader[..., 2])], axis=-1)


def _scene():
    """Three leaders in different poses, each with an obstacle near its left-rear slot."""
    rng = np.random.default_rng(0)
    leader = np.stack(
        [rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), np.array([0.0, 1.0, -2.5])], axis=-1
    )
    obstacle_bearing = np.array([0.9, 1.1, 0.7])  # where the obstacle sits, seen from the leader
    centre = follower_at(leader[:, None], 3.2, obstacle_bearing[:, None], 0.0, A)[:, 0, :2]
    obstacles = np.concatenate([centre, np.full((3, 1), 0.5)], axis=-1)[:, None, :]
    return leader, obstacle_bearing, obstacles


@pytest.mark.parametrize("relay", [True, False])
def test_full_activation_point_is_d_des_from_leader_and_ra_from_obstacle(relay):
    leader, _, obstacles = _scene()
    psi_d = np.full(3, np.pi / 4)
    s, lp, _ = _world(leader, psi_d, psi_d, obstacles, relay=relay)
    geo = modified_bearing(s, R_A, ObstacleStrategyConfig(), A)
    assert geo.active.all()
    assert np.all(geo.from_relay == relay)
    q = _point(lp, geo.full_bearing)
    assert np.allclose(np.linalg.norm(q - _rear_axle(lp), axis=-1), D_DES)
    surface = np.linalg.norm(q[:, 0] - obstacles[:, 0, :2], axis=-1) - obstacles[:, 0, 2]
    assert np.allclose(surface, R_A, atol=1e-9)
    # the paper's side: rotated from the obstacle's bearing toward psi = 0
    varpi = geo.obstacle_bearing_from_leader[:, 0]
    assert np.all(geo.full_bearing[:, 0] < varpi)
    # varpi is the obstacle's bearing seen from the leader in the psi convention
    o_psi = lp[:, 0, 2] - np.arctan2(
        _rear_axle(lp)[:, 0, 1] - obstacles[:, 0, 1], _rear_axle(lp)[:, 0, 0] - obstacles[:, 0, 0]
    )
    assert np.allclose(varpi, np.angle(np.exp(1j * o_psi)))


def test_relay_and_eq7_agree():
    leader, _, obstacles = _scene()
    psi = np.array([0.6, 0.8, 1.0])
    s_relay, _, _ = _world(leader, psi, np.full(3, np.pi / 4), obstacles, relay=True)
    s_own, _, _ = _world(leader, psi, np.full(3, np.pi / 4), obstacles, relay=False)
    cfg = ObstacleStrategyConfig()
    a = modified_bearing(s_relay, R_A, cfg, A)
    b = modified_bearing(s_own, R_A, cfg, A)
    assert a.from_relay.all() and not b.from_relay.any()
    assert np.allclose(a.bearing_ref, b.bearing_ref)
    assert np.allclose(a.leader_obstacle_distance, b.leader_obstacle_distance)


def test_activation_profile_and_inactive_far_away():
    leader, _, obstacles = _scene()
    psi_d = np.full(3, np.pi / 4)
    s, _, _ = _world(leader, psi_d, psi_d, obstacles)
    d_jb = s.obstacle_distance[:, 0, 0]
    cfg = ObstacleStrategyConfig()
    geo = modified_bearing(s, R_A, cfg, A)
    expected = psi_d[:, None] + (geo.full_bearing - psi_d[:, None]) * np.tanh(R_A - d_jb)[:, None]
    assert np.allclose(geo.bearing_ref, expected)
    small = modified_bearing(s, d_jb.min() - 1e-3, cfg, A)  # R_a below every d_jb: inactive
    assert not small.active.any() and np.allclose(small.bearing_ref, s.desired_bearing)
    # continuity at d_jb = R_a
    edge = modified_bearing(s, d_jb[:, None] + 1e-9, cfg, A)
    assert np.allclose(edge.bearing_ref, s.desired_bearing, atol=1e-6)
    off = modified_bearing(s, R_A, ObstacleStrategyConfig(enabled=False), A)
    assert np.array_equal(off.bearing_ref, s.desired_bearing)


def test_outboard_slot_paper_rule_crosses_own_rule_does_not():
    """Slot at +pi/4 OUTBOARD of an obstacle at bearing 0.35 rad (between the slot and psi = 0).

    The paper's sign(varpi) rule puts the avoidance point on the far (inboard) side of the
    obstacle, so the follower would have to cut through it; avoid_side="own" keeps it on
    the follower's side, still R_a from the obstacle and d_des from the leader."""
    leader = np.array([[0.0, 0.0, 0.0]])
    centre = follower_at(leader[:, None], 3.0, np.array([[0.35]]), 0.0, A)[:, 0, :2]
    obstacles = np.concatenate([centre, [[0.5]]], axis=-1)[:, None, :]
    psi = np.array([np.pi / 4])
    s, lp, _ = _world(leader, psi, psi, obstacles)
    sharp = 0.01  # gamma_2 small: tanh(varpi / gamma_2) = 1 to 1e-12 (full side switch)
    paper = modified_bearing(
        s, R_A, ObstacleStrategyConfig(avoid_side="paper", side_smoothing=sharp), A
    )
    own = modified_bearing(
        s, R_A, ObstacleStrategyConfig(avoid_side="own", side_smoothing=sharp), A
    )
    varpi = paper.obstacle_bearing_from_leader[0, 0]
    assert varpi == pytest.approx(0.35, abs=1e-9)
    side_follower = np.sign(psi[0] - varpi)
    assert np.sign(paper.full_bearing[0, 0] - varpi) == -side_follower  # crosses the obstacle
    assert np.sign(own.full_bearing[0, 0] - varpi) == side_follower
    for geo in (paper, own):
        q = _point(lp, geo.full_bearing)[0, 0]
        assert np.linalg.norm(q - centre[0]) - 0.5 == pytest.approx(R_A, abs=1e-9)


def test_nearest_obstacle_is_used():
    leader = np.array([[0.0, 0.0, 0.0]])
    near = follower_at(leader[:, None], 3.2, np.array([[1.0]]), 0.0, A)[:, 0, :2]
    far = follower_at(leader[:, None], 4.5, np.array([[0.2]]), 0.0, A)[:, 0, :2]
    both = np.array([[[*far[0], 0.5], [*near[0], 0.5]]])
    only_near = np.array([[[*near[0], 0.5]]])
    psi = np.array([np.pi / 4])
    a = modified_bearing(_world(leader, psi, psi, both)[0], R_A, ObstacleStrategyConfig(), A)
    b = modified_bearing(_world(leader, psi, psi, only_near)[0], R_A, ObstacleStrategyConfig(), A)
    assert np.allclose(a.bearing_ref, b.bearing_ref)
    assert np.allclose(a.follower_obstacle_distance, b.follower_obstacle_distance)


def test_degenerate_triangles_stay_finite():
    """Leader on top of the obstacle, or far beyond d_des + R_a: arccos clipped, no NaN."""
    leader = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    obstacles = np.array([[[-0.6, 0.0, 0.5]], [[-9.0, 0.0, 0.5]]])
    psi = np.array([0.1, 0.1])
    s, _, _ = _world(leader, psi, np.zeros(2), obstacles, d_follower=np.array([[3.0], [3.0]]))
    big = modified_bearing(s, 6.0, ObstacleStrategyConfig(), A)
    assert np.all(np.isfinite(big.bearing_ref)) and np.all(np.isfinite(big.full_bearing))


def test_avoidance_range_eq23():
    ra = avoidance_range(3.0, 0.1, 0.1, 0.1, collision_radius=1.5, margin=0.2)
    expected = np.sqrt(9.0 + 3.1**2 - 2 * 3.0 * 2.9 * np.cos(0.1)) + 0.2 + 1.5
    assert ra == pytest.approx(expected)
    assert ra == pytest.approx(2.84, abs=0.01)
    # with the start widths (rho^L = 1.5, rho^U = 2, rho_2 = pi) R_a exceeds D = 5 m
    assert avoidance_range(3.0, 1.5, 2.0, np.pi, 1.5, 0.0) == pytest.approx(np.sqrt(43.0) + 1.5)


@pytest.mark.parametrize(
    "field,value",
    [
        ("avoid_side", "left"),
        ("side_smoothing", 0.0),
        ("avoid_range", -1.0),
        ("match_tolerance", 0.0),
    ],
)
def test_config_validation(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleStrategyConfig(**{field: value})
