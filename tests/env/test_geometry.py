"""Geometry of the leader-follower pair (definitions before eq. (5)), angle wrapping, the
nominal slots and the desired (time-varying) formation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_env.config import FormationConfig
from formation_env.formation import desired, nominal_slots
from formation_env.geometry import distance_bearing, rear_axle_point, slot_position, wrap_angle

A = 0.3


def test_wrap_angle_range_and_values(rng):
    x = rng.uniform(-50, 50, 10_000)
    w = wrap_angle(x)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)
    assert wrap_angle(np.pi) == np.pi
    assert wrap_angle(-np.pi) == np.pi
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(-0.5) == -0.5


def test_rear_axle_point():
    xb, yb = rear_axle_point(1.0, 2.0, np.pi / 2, A)
    assert xb == pytest.approx(1.0) and yb == pytest.approx(2.0 - A)


@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5, np.pi])
def test_bearing_convention(theta):
    """psi = 0 directly behind the leader's rear-axle point, +pi/2 on its left, -pi/2 on
    its right, pi ahead (measured from the rear-axle point)."""
    leader = np.array([3.0, -1.0, theta])
    xb, yb = rear_axle_point(leader[0], leader[1], theta, A)
    fwd = np.array([np.cos(theta), np.sin(theta)])
    left = np.array([-np.sin(theta), np.cos(theta)])
    for offset, psi in [
        (-2 * fwd, 0.0),
        (2 * left, np.pi / 2),
        (-2 * left, -np.pi / 2),
        (2 * fwd, np.pi),
    ]:
        follower = np.array([xb + offset[0], yb + offset[1], 0.7])
        d, b = distance_bearing(leader, follower, A)
        assert d == pytest.approx(2.0)
        assert np.cos(b - psi) == pytest.approx(1.0), (offset, psi, b)
        assert -np.pi < b <= np.pi


def test_slot_position_inverts_distance_bearing(rng):
    n = 1000
    leader = np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-4, 4, n)])
    d = rng.uniform(0.5, 6, n)
    psi = rng.uniform(-np.pi, np.pi, n)
    x, y = slot_position(leader, d, psi, A)
    follower = np.column_stack([x, y, rng.uniform(-np.pi, np.pi, n)])
    d2, psi2 = distance_bearing(leader, follower, A)
    np.testing.assert_allclose(d2, d, rtol=1e-12)
    np.testing.assert_allclose(wrap_angle(psi2 - psi), 0.0, atol=1e-10)


def test_distance_bearing_invariant_under_rigid_motion(rng):
    n = 200
    leader = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    follower = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    phi, shift = 0.9, np.array([4.0, -7.0])
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])

    def move(p):
        q = p.copy()
        q[:, :2] = p[:, :2] @ rot.T + shift
        q[:, 2] = p[:, 2] + phi
        return q

    d1, b1 = distance_bearing(leader, follower, A)
    d2, b2 = distance_bearing(move(leader), move(follower), A)
    np.testing.assert_allclose(d1, d2, rtol=1e-10)
    np.testing.assert_allclose(wrap_angle(b1 - b2), 0.0, atol=1e-10)
    # and the follower's own heading does not enter
    f2 = follower.copy()
    f2[:, 2] += 1.0
    d3, b3 = distance_bearing(leader, f2, A)
    np.testing.assert_array_equal(d3, d1)
    np.testing.assert_array_equal(b3, b1)


def test_nominal_slots_match_desired_geometry():
    f = FormationConfig()
    pos = nominal_slots(f, A)
    assert pos.shape == (4, 2)
    assert np.all(pos[0] == 0.0)
    for k, parent in enumerate(f.parents):
        leader = np.array([*pos[parent], 0.0])
        follower = np.array([*pos[k + 1], 0.0])
        d, b = distance_bearing(leader, follower, A)
        assert d == pytest.approx(f.distance[k])
        assert b == pytest.approx(f.bearing[k])
    # follower 0 at +pi/4 is on the leader's left (y > 0), follower 1 on its right
    assert pos[1, 1] > 0 > pos[2, 1]
    assert pos[1, 0] < 0 and pos[2, 0] < 0  # behind


def test_desired_constant_and_switching():
    f = FormationConfig()
    d, p, dr, pr = desired(f, np.array([0.0, 7.0]))
    assert d.shape == (2, 3)
    np.testing.assert_array_equal(d, [f.distance] * 2)
    np.testing.assert_array_equal(p, [f.bearing] * 2)
    assert np.all(dr == 0) and np.all(pr == 0)
    s = FormationConfig(
        switch_time=2.0,
        switch_duration=4.0,
        switch_distance=(4.0, 4.0, 3.0),
        switch_bearing=(math.pi / 3, -math.pi / 3, 0.0),
    )
    t = np.linspace(0.0, 8.0, 801)
    d, p, dr, pr = desired(s, t)
    np.testing.assert_allclose(d[t <= 2.0], 3.0)
    np.testing.assert_allclose(d[t >= 6.0][:, :2], 4.0)
    np.testing.assert_allclose(p[t >= 6.0][:, 0], math.pi / 3)
    np.testing.assert_allclose(d[:, 2], 3.0)
    # rates are the time derivatives of the values
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(d, dt, axis=0)[1:-1], dr[1:-1], atol=2e-3)
    np.testing.assert_allclose(np.gradient(p, dt, axis=0)[1:-1], pr[1:-1], atol=2e-3)
    assert np.abs(dr).max() > 0.3  # pi/(2*4) * 1 m


def test_compiled_distance_bearing_matches_the_numpy_one(rng):
    """compiled.geometry.distance_bearing_block (the fast path's infos) against
    geometry.distance_bearing, over a tree of followers (parents 0, 1, 1) and random poses,
    wrap boundaries included."""
    pytest.importorskip("numba")
    from formation_env.compiled.geometry import distance_bearing_block

    b, parents = 4000, np.array([0, 1, 1], dtype=np.int64)
    poses = rng.uniform(-20.0, 20.0, (b, 4, 3))
    poses[..., 2] = rng.uniform(-10.0, 10.0, (b, 4))
    poses[0, 2, :] = poses[0, 1, :]  # a follower on its leader: distance a, atan2 of zeros
    d, p = np.empty((b, 3)), np.empty((b, 3))
    distance_bearing_block(poses, parents, A, d, p)
    d_ref, p_ref = distance_bearing(poses[:, parents], poses[:, 1:], A)
    np.testing.assert_allclose(d, d_ref, rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(wrap_angle(p - p_ref), 0.0, atol=1e-14)
    assert np.all(p > -np.pi) and np.all(p <= np.pi)
