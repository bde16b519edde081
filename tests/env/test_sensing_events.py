"""Sensing and constraint events: connectivity checked at every sub-step, robot-robot
collisions (any pair), obstacle clearance, what a follower senses (range limits, K nearest
obstacles, leader fields only with a message), lambda_2, cost and termination."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import one_follower, quiet

import formation_env
from formation_env.core import FormationSim
from formation_env.events import algebraic_connectivity, compute_events, pair_distances
from formation_env.formation import nominal_slots
from formation_env.geometry import distance_bearing, wrap_angle

A = 0.3
D = 5.0
R = 1.5
STATIC = {"leader.speed": 0.0, "leader.kind": "straight"}


class ScriptedTorque:
    """Inner loop commanding fixed wheel torques (F, 2) [N m]; ``switch`` = (time, torques)
    replaces them from that time on."""

    def __init__(self, torque, switch=None):
        self.torque = np.asarray(torque, dtype=float)
        self.switch = switch
        self.funnel_violation = np.zeros((1, self.torque.shape[0]), bool)

    def reset(self, mask, sensing):
        self.funnel_violation = np.zeros(sensing.distance.shape, bool)

    def step(self, sensing, dt):
        tau = np.broadcast_to(self.torque, sensing.distance.shape + (2,)).copy()
        if self.switch is not None:
            late = sensing.time >= self.switch[0]
            tau[late] = self.switch[1]
        return tau


def static_sim(batch=1, **overrides) -> FormationSim:
    sim = FormationSim(quiet(**{**STATIC, **overrides}), batch_size=batch, controller=None)
    sim.reset(np.arange(batch))
    return sim


def zeros(sim):
    return np.zeros((sim.batch_size, sim.num_followers, 2))


# ----------------------------------------------------------------------------- connectivity
def test_connectivity_lost_between_env_steps_is_caught():
    """One follower 4.98 m behind a static leader backs off (-20 N m) for 0.1 s, then drives
    forward (+20 N m): it leaves range for ~0.2 s in the middle of one 0.5 s env step and
    is back inside at its end. The step must report connected = False."""
    push = lambda: ScriptedTorque([[-20.0, -20.0]], switch=(0.1, [20.0, 20.0]))  # noqa: E731
    base = {**STATIC, **one_follower(4.98), "sim.controller_dt": 0.005}
    coarse = FormationSim(quiet(**base, **{"sim.env_dt": 0.5}), controller=push())
    fine = FormationSim(quiet(**base, **{"sim.env_dt": 0.005}), controller=push())
    coarse.reset([0])
    fine.reset([0])
    out = coarse.step(np.zeros((1, 1, 2)))
    fine_d, fine_c = [], []
    for _ in range(100):
        o = fine.step(np.zeros((1, 1, 2)))
        fine_d.append(o.distance[0, 0])
        fine_c.append(o.connected[0, 0])
    # the fine run shows the excursion and the same end point
    assert max(fine_d) > D and not all(fine_c) and fine_c[-1]
    assert out.distance[0, 0] == pytest.approx(fine_d[-1], abs=1e-12)
    assert out.distance[0, 0] < D - 0.1
    # the coarse step saw it too
    assert not out.connected[0, 0]
    assert out.cost[0, 0] == 1
    assert not out.terminated[0]  # connectivity loss is a cost, not a termination
    assert coarse.last_sensing.connected[0, 0]  # connected again at the end of the step
    assert out.observation[0, 0, 9] == 1.0
    assert coarse.state.stats.ever_disconnected[0, 0]


def test_edge_distance_is_from_leader_rear_axle_point():
    poses = np.array([[[0.0, 0.0, 0.0], [-(D - 0.1), 0.0, 0.0]]])
    # centre distance 4.9 < D, but the rear-axle point is 0.3 m closer: 4.6
    ev = compute_events(poses, np.zeros((1, 0, 3)), np.array([0]), A, R, D)
    assert ev.edge_distance[0, 0] == pytest.approx(D - 0.1 - A)
    poses = np.array([[[0.0, 0.0, math.pi], [-(D + 0.2), 0.0, 0.0]]])
    # leader faces away: its rear-axle point is 0.3 m further away: 5.5 > D
    ev = compute_events(poses, np.zeros((1, 0, 3)), np.array([0]), A, R, D)
    assert ev.edge_distance[0, 0] == pytest.approx(D + 0.2 + A)
    assert not ev.connected[0, 0]


# ----------------------------------------------------------------------------- collisions
def test_collision_between_non_edge_followers():
    """Followers 1 and 2 are not a leader-follower pair (2 follows 0): they still collide."""
    sim = static_sim()
    sim.state.followers[0, 2, :2] = sim.state.followers[0, 1, :2] + [1.0, 0.4]
    out = sim.step(zeros(sim))
    assert out.collision[0].tolist() == [False, True, True]
    assert out.cost[0].tolist() == [0, 1, 1]
    assert out.terminated[0] and not out.truncated[0]
    assert sim.state.stats.ever_collided[0].tolist() == [False, True, True]


def test_collision_with_root_leader():
    sim = static_sim()
    sim.state.followers[0, 1, :2] = [0.0, -1.2]
    out = sim.step(zeros(sim))
    assert out.collision[0, 1]
    assert out.terminated[0]


@pytest.mark.parametrize("case", ["parent-hits-sibling", "root-leader-hit"])
def test_collision_is_not_inherited_from_the_parent(case):
    sim = static_sim()
    if case == "parent-hits-sibling":
        sim.state.followers[0, 1, :2] = sim.state.followers[0, 0, :2] + [1.0, 0.0]
        innocent, culprits = 2, [0, 1]
    else:
        sim.state.followers[0, 1, :2] = [0.0, -1.2]
        innocent, culprits = 0, [1]
    out = sim.step(zeros(sim))
    poses, _ = sim.robot_arrays()
    gaps = np.hypot(*(poses[0, innocent + 1, :2] - np.delete(poses[0, :, :2], innocent + 1, 0)).T)
    assert gaps.min() > R  # the innocent follower is far from every robot
    assert out.collision[0, culprits].all()
    assert not out.collision[0, innocent]
    assert out.cost[0, innocent] == 0


@pytest.mark.parametrize("target", ["robot", "obstacle"])
def test_passing_contact_inside_one_env_step_is_caught(target):
    """Follower 1 drives at 2.4 m/s past follower 2 (or an obstacle) with 1.4 m lateral gap
    within one 1 s env step: closer than R_m only mid-step."""
    slots = nominal_slots(quiet().formation, A)
    extra = {}
    if target == "robot":
        start = slots[3] + np.array([-1.2, -1.4])  # closest approach 1.4 m < R_m
    else:
        ob = slots[3] + np.array([0.0, -4.5])  # radius 0.2, passed at 1.6 m: clearance -0.1
        extra = {"obstacles.fixed": [{"x": float(ob[0]), "y": float(ob[1]), "radius": 0.2}]}
        start = ob + np.array([-1.2, 1.6])
    tau = np.zeros((3, 2))
    tau[1] = 40.0  # v_ss = 2 b_v tau / d_vv = 2.4 m/s (printed plant)
    cfg = quiet(**{**STATIC, "sim.env_dt": 1.0, "sim.controller_dt": 0.005, **extra})
    sim = FormationSim(cfg, controller=ScriptedTorque(tau))
    sim.reset([0])
    sim.state.followers[0, 1] = [start[0], start[1], 0.0, 2.4, 0.0]
    out = sim.step(np.zeros((1, 3, 2)))
    end = sim.state.followers[0, 1, :2]
    assert end[0] - start[0] == pytest.approx(2.4, abs=1e-6)
    if target == "robot":
        gap_start = np.hypot(*(start - slots[3]))
        gap_end = np.hypot(*(end - sim.state.followers[0, 2, :2]))
        assert gap_start > R and gap_end > R
        assert out.collision[0, 1] and out.collision[0, 2]
    else:
        start_clear = np.hypot(*(start - ob)) - 0.2 - R
        end_clear = np.hypot(*(end - ob)) - 0.2 - R
        assert start_clear > 0.25 and end_clear > 0.25
        assert out.obstacle_collision[0, 1] and not out.collision[0, 1]
        assert out.obstacle_clearance[0, 1] == pytest.approx(1.6 - 0.2 - R, abs=1e-3)
    assert out.terminated[0]


# ----------------------------------------------------------------------------- obstacles
def test_obstacle_clearance_formula():
    slots = nominal_slots(quiet().formation, A)
    # (no episode may start in collision: the obstacles sit 0.3-1.7 m clear; a hit is
    # tested with moving robots above)
    obs = [
        (slots[1][0] + 2.5, slots[1][1] + 1.0, 0.4),
        (slots[2][0] - 1.6, slots[2][1] - 1.2, 0.2),
        (30.0, 30.0, 1.0),
    ]
    sim = static_sim(**{"obstacles.fixed": [{"x": x, "y": y, "radius": r} for x, y, r in obs]})
    out = sim.step(zeros(sim))
    pos = sim.state.followers[0, :, :2]
    for k in range(3):
        expected = min(np.hypot(pos[k, 0] - x, pos[k, 1] - y) - r - R for x, y, r in obs)
        assert out.obstacle_clearance[0, k] == pytest.approx(expected, abs=1e-12)
    assert 0 < out.obstacle_clearance[0, 1] < out.obstacle_clearance[0, 0]
    assert not out.obstacle_collision[0].any() and out.cost[0].tolist() == [0, 0, 0]
    assert not out.terminated[0]


def test_no_obstacles_clearance_is_infinite():
    sim = static_sim()
    out = sim.step(zeros(sim))
    assert np.all(np.isposinf(out.obstacle_clearance))
    assert not sim.last_sensing.obstacle_mask.any()


def brute_force_obstacles(pose, obstacles, k):
    rows = []
    for x, y, r in obstacles:
        surface = math.hypot(x - pose[0], y - pose[1]) - r
        if surface < D:
            rows.append(
                (surface, float(wrap_angle(math.atan2(y - pose[1], x - pose[0]) - pose[2])), r)
            )
    rows.sort()
    return rows[:k]


def check_sensed_obstacles(sensing, poses, obstacles, parents, k):
    b_count, f_count = sensing.distance.shape
    for b in range(b_count):
        for f in range(f_count):
            for who, pose, dist, bear, rad, mask in [
                (
                    "own",
                    poses[b, f + 1],
                    sensing.obstacle_distance,
                    sensing.obstacle_bearing,
                    sensing.obstacle_radius,
                    sensing.obstacle_mask,
                ),
                (
                    "leader",
                    poses[b, parents[f]],
                    sensing.leader_obstacle_distance,
                    sensing.leader_obstacle_bearing,
                    sensing.leader_obstacle_radius,
                    sensing.leader_obstacle_mask,
                ),
            ]:
                if who == "leader" and not sensing.leader_message[b, f]:
                    assert not mask[b, f].any() and not dist[b, f].any()
                    continue
                rows = brute_force_obstacles(pose, obstacles[b], k)
                n = len(rows)
                assert mask[b, f].tolist() == [True] * n + [False] * (k - n), (who, b, f)
                for j, (s, be, r) in enumerate(rows):
                    assert dist[b, f, j] == pytest.approx(s, abs=1e-12)
                    assert wrap_angle(bear[b, f, j] - be) == pytest.approx(0.0, abs=1e-12)
                    assert rad[b, f, j] == r
                assert np.all(np.diff(dist[b, f, :n]) >= 0)  # nearest first
                assert not dist[b, f, n:].any() and not rad[b, f, n:].any()
                assert not bear[b, f, n:].any()


def test_k_nearest_obstacles_sorted_and_range_limited():
    slots = nominal_slots(quiet().formation, A)
    p = slots[1]
    # surface distances from follower 0 (heading 0): 1.2, 3.5, 1.6, D + 0.05 (out of
    # range), 4.9, 3.84
    specs = [
        ((2.0, 0.0), 0.8),
        ((0.0, 4.0), 0.5),
        ((-1.5, -1.0), 0.2),
        ((D + 0.35, 0.0), 0.3),
        ((0.0, -5.2), 0.3),
        ((3.0, 3.0), 0.4),
    ]
    obstacles = [(float(p[0] + dx), float(p[1] + dy), r) for (dx, dy), r in specs]
    cfg_obs = [{"x": x, "y": y, "radius": r} for x, y, r in obstacles]
    for k in (3, 6):
        # a small collision radius: the sensed obstacles sit closer than 1.5 m, and no
        # episode may start in collision
        sim = FormationSim(
            quiet(
                **{
                    **STATIC,
                    "obstacles.fixed": cfg_obs,
                    "sensing.max_obstacles": k,
                    "sensing.collision_radius": 0.3,
                }
            ),
            controller=None,
        )
        sim.reset([0])
        s = sim.last_sensing
        poses, _ = sim.robot_arrays()
        check_sensed_obstacles(s, poses, np.array([obstacles]), sim.parents, k)
        # the obstacle just beyond range is not sensed by follower 0
        assert s.obstacle_mask[0, 0].sum() == min(k, 5)
        sensed = s.obstacle_distance[0, 0][s.obstacle_mask[0, 0]]
        assert not np.isclose(sensed, D + 0.05).any()
        np.testing.assert_allclose(
            sensed, [1.2, np.hypot(1.5, 1.0) - 0.2, 3.5, np.hypot(3, 3) - 0.4, 4.9][:k], atol=1e-12
        )


@pytest.mark.parametrize("gap,sensed", [(-0.01, True), (0.01, False)])
def test_obstacle_at_range_boundary(gap, sensed):
    slots = nominal_slots(quiet().formation, A)
    x, y, r = slots[1][0], slots[1][1] + D + gap + 0.4, 0.4
    sim = FormationSim(
        quiet(**{**STATIC, "obstacles.fixed": [{"x": float(x), "y": float(y), "radius": r}]}),
        controller=None,
    )
    sim.reset([0])
    assert sim.last_sensing.obstacle_mask[0, 0, 0] == sensed


def test_sensed_obstacles_in_body_frame_while_moving(rng):
    """Random obstacles, robots turning and moving: every follower's own and relayed
    obstacle sensing equals a brute-force K-nearest in its (leader's) body frame."""
    obstacles = [
        (float(x), float(y), float(r))
        for x, y, r in zip(
            rng.uniform(-12, 8, 12), rng.uniform(-8, 8, 12), rng.uniform(0.2, 0.6, 12), strict=True
        )
    ]
    cfg = quiet(
        **{
            "obstacles.fixed": [{"x": x, "y": y, "radius": r} for x, y, r in obstacles],
            "termination.on_collision": False,
            "action.mode": "torque",
            "leader.turn_rate": 0.5,
            "leader.kind": "circle",
            "leader.ramp_time": 0.1,
        }
    )
    sim = FormationSim(cfg, batch_size=2, controller=None)
    sim.reset([0, 1])
    for _ in range(12):
        sim.step(np.broadcast_to([[0.6, 0.2], [0.1, 0.5], [0.4, 0.4]], (2, 3, 2)))
    poses, _ = sim.robot_arrays()
    assert np.abs(poses[..., 2]).max() > 0.1
    check_sensed_obstacles(sim.last_sensing, poses, np.array([obstacles] * 2), sim.parents, 3)
    assert sim.last_sensing.obstacle_mask.any() and sim.last_sensing.leader_obstacle_mask.any()


def test_obstacle_observation_features():
    slots = nominal_slots(quiet().formation, A)
    x, y = slots[1] + np.array([0.0, 2.0])
    sim = FormationSim(
        quiet(
            **{
                **STATIC,
                "sensing.collision_radius": 0.3,
                "obstacles.fixed": [{"x": float(x), "y": float(y), "radius": 0.5}],
            }
        ),
        controller=None,
    )
    obs = sim.reset([0])
    o = obs[0, 0, 15:20]
    np.testing.assert_allclose(o, [1.0, 1.5 / D, 1.0, 0.0, 0.5 / D], atol=1e-7)
    np.testing.assert_array_equal(obs[0, 0, 20:], 0.0)  # empty slots are zero


# ----------------------------------------------------------------------------- leader fields
def test_leader_fields_zero_and_pose_held_when_disconnected():
    cfg = quiet(
        **{
            "obstacles.fixed": [
                {"x": 1.5, "y": 3.0, "radius": 0.3},
                {"x": -3.0, "y": -4.5, "radius": 0.3},
            ]
        }
    )
    sim = FormationSim(cfg, controller=None)
    sim.reset([0])
    for _ in range(10):
        sim.step(np.zeros((1, 3, 2)))
    prev = sim.last_sensing
    held_d, held_b, held_h = prev.distance[0, 1], prev.bearing[0, 1], prev.heading_diff[0, 1]
    sim.state.followers[0, 1, :2] = [-8.0, -9.0]  # follower 1 far out of its leader's range
    out = sim.step(np.zeros((1, 3, 2)))
    s = sim.last_sensing
    leader_v = sim.robot_arrays()[1][0, 0, 0]
    assert leader_v > 0.05
    # follower 0: connected, gets the leader's message
    assert s.connected[0, 0] and s.leader_message[0, 0]
    assert s.leader_v[0, 0] == leader_v and s.leader_obstacle_mask[0, 0].any()
    # follower 1: disconnected
    assert not s.connected[0, 1] and not s.leader_message[0, 1]
    assert s.leader_v[0, 1] == 0.0 and s.leader_omega[0, 1] == 0.0
    assert not s.leader_obstacle_mask[0, 1].any()
    assert not s.leader_obstacle_distance[0, 1].any()
    assert not s.leader_obstacle_bearing[0, 1].any() and not s.leader_obstacle_radius[0, 1].any()
    # last in-range measurement is held
    assert (s.distance[0, 1], s.bearing[0, 1], s.heading_diff[0, 1]) == (held_d, held_b, held_h)
    true_d, _ = distance_bearing(sim.robot_arrays()[0][0, 0], sim.robot_arrays()[0][0, 2], A)
    assert true_d > D and out.distance[0, 1] == pytest.approx(true_d)
    o = out.observation[0, 1]
    assert o[7] == 0.0 and o[8] == 0.0 and o[9] == 0.0
    assert o[10] == pytest.approx(held_d / D, rel=1e-6)
    assert out.observation[0, 0, 9] == 1.0 and out.observation[0, 0, 7] == pytest.approx(
        leader_v, rel=1e-6
    )
    # a disconnection is a cost, not a termination (default)
    assert out.cost[0].tolist() == [0, 1, 0] and not out.terminated[0]
    assert out.connected[0].tolist() == [True, False, True]


def test_message_loss_zeroes_leader_fields_while_connected():
    sim = FormationSim(
        quiet(**{"sensing.message_loss": 0.5, "sim.controller_dt": 0.005}),
        batch_size=2,
        controller=None,
    )
    sim.reset([0, 1])
    lost = received = 0
    for _ in range(20):
        sim.step(np.zeros((2, 3, 2)))
        s = sim.last_sensing
        _, vel = sim.robot_arrays()
        lv = vel[:, sim.parents, 0]
        assert s.connected.all()
        gone = ~s.leader_message
        assert np.all(s.leader_v[gone] == 0.0) and np.all(s.leader_omega[gone] == 0.0)
        np.testing.assert_array_equal(s.leader_v[~gone], lv[~gone])
        lost += gone.sum()
        received += (~gone).sum()
    assert lost > 10 and received > 10


# ----------------------------------------------------------------------------- graph, cost
def bfs_connected(pos, d_max):
    n = len(pos)
    dist = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j in range(n):
            if j not in seen and dist[i, j] < d_max:
                seen.add(j)
                todo.append(j)
    return len(seen) == n


def test_algebraic_connectivity_positive_iff_connected(rng):
    pos = rng.uniform(0, 12, (400, 5, 2))
    lam = algebraic_connectivity(pos, D)
    truth = np.array([bfs_connected(p, D) for p in pos])
    assert truth.any() and (~truth).any()
    np.testing.assert_array_equal(lam > 1e-9, truth)
    assert np.all(lam >= 0)
    # complete graph of n nodes: lambda_2 = n
    assert algebraic_connectivity(np.zeros((1, 4, 2)) + np.arange(4)[None, :, None] * 0.1, D)[
        0
    ] == pytest.approx(4.0)


def test_step_reports_algebraic_connectivity_of_the_range_graph():
    sim = static_sim()
    out = sim.step(zeros(sim))
    poses, _ = sim.robot_arrays()
    assert out.algebraic_connectivity[0] == pytest.approx(
        algebraic_connectivity(poses[..., :2], D)[0]
    )
    assert out.algebraic_connectivity[0] > 0
    sim.state.followers[0, 1, :2] = [30.0, 30.0]
    out = sim.step(zeros(sim))
    assert out.algebraic_connectivity[0] < 1e-9


def test_algebraic_connectivity_exactly_zero_when_disconnected(rng):
    pos = rng.uniform(0, 12, (400, 5, 2))
    lam = algebraic_connectivity(pos, D)
    truth = np.array([bfs_connected(p, D) for p in pos])
    np.testing.assert_array_equal(lam > 0, truth)


def test_pair_distances_diagonal_infinite():
    d = pair_distances(np.array([[[0.0, 0.0], [3.0, 4.0]]]))
    assert np.isposinf(d[0, 0, 0]) and d[0, 0, 1] == 5.0 and d[0, 1, 0] == 5.0


def test_cost_counts_violated_constraints():
    P = np.array([-10.0, 10.0])
    cfg = quiet(
        **{**STATIC, "obstacles.fixed": [{"x": float(P[0]), "y": float(P[1] + 0.5), "radius": 0.3}]}
    )
    sim = FormationSim(cfg, controller=None)
    sim.reset([0])
    sim.state.followers[0, 1, :2] = P  # far from its leader, on the obstacle
    sim.state.followers[0, 2, :2] = P + [1.0, 0.0]  # far from its leader (follower 0), too
    out = sim.step(zeros(sim))
    assert not out.connected[0, 1] and out.collision[0, 1] and out.obstacle_collision[0, 1]
    assert out.cost[0].tolist() == [0, 3, 3]
    np.testing.assert_array_equal(
        out.cost, out.collision.astype(int) + out.obstacle_collision + ~out.connected
    )
    assert out.terminated[0] and not out.truncated[0]


# ----------------------------------------------------------------------------- termination
def test_default_termination_on_collision_only():
    sim = static_sim()
    sim.state.followers[0, 1, :2] = [-4.0, -12.0]  # disconnected only
    out = sim.step(zeros(sim))
    assert out.cost[0, 1] == 1 and not out.terminated[0]
    sim = static_sim(**{"termination.on_disconnect": True})
    sim.state.followers[0, 1, :2] = [-4.0, -12.0]
    assert sim.step(zeros(sim)).terminated[0]
    sim = static_sim(**{"termination.on_collision": False})
    sim.state.followers[0, 2, :2] = sim.state.followers[0, 1, :2] + [1.0, 0.0]
    out = sim.step(zeros(sim))
    assert out.collision[0, 2] and not out.terminated[0]


def test_funnel_violation_termination_needs_the_flag():
    class Violating(ScriptedTorque):
        def step(self, sensing, dt):
            self.funnel_violation = np.ones(sensing.distance.shape, bool)
            return super().step(sensing, dt)

    sim = FormationSim(quiet(), controller=Violating(np.zeros((3, 2))))
    sim.reset([0])
    out = sim.step(np.zeros((1, 3, 2)))
    assert out.funnel_violation.all() and not out.terminated[0]
    sim = FormationSim(
        quiet(**{"termination.on_funnel_violation": True}), controller=Violating(np.zeros((3, 2)))
    )
    sim.reset([0])
    assert sim.step(np.zeros((1, 3, 2))).terminated[0]


def test_all_agents_end_together_and_truncate_at_limit():
    env = formation_env.parallel_env(quiet(), controller=None)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        steps += 1
        assert len(set(term.values())) == 1 and len(set(trunc.values())) == 1
    assert steps == 40 and all(trunc.values()) and not any(term.values())
    env.reset(seed=0)
    env.sim.state.followers[0, 2, :2] = env.sim.state.followers[0, 1, :2] + [0.5, 0.0]
    _, _, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    assert infos["follower_2"]["collision"] and not infos["follower_0"]["collision"]


def test_noise_streams_are_disjoint():
    """Every sensing draw has uniform streams of its own (a normal of stream s uses 2 s and
    2 s + 1): the message-loss draw once shared the heading noise's stream 6."""
    from formation_env import noise

    used = [u for s in noise.NORMAL_STREAMS.values() for u in (2 * s, 2 * s + 1)]
    assert len(set(used)) == len(used)
    assert noise.MESSAGE_LOSS_STREAM not in used


def test_sensing_from_fields_equals_the_constructor_and_checks_the_field_set():
    """Sensing.from_fields (the fast path's record) builds what Sensing(**values) builds,
    frozen like it, and refuses a missing or an unknown field naming it."""
    import dataclasses

    from formation_env.sensing import Sensing

    names = [f.name for f in dataclasses.fields(Sensing)]
    values = {name: np.full((1, 2), float(k)) for k, name in enumerate(names)}
    fast, ref = Sensing.from_fields(dict(values)), Sensing(**values)
    assert all(getattr(fast, n) is getattr(ref, n) for n in names)
    assert fast.batch_size == 1 and fast.num_followers == 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.distance = np.zeros((1, 2))  # type: ignore[misc]
    missing = {k: v for k, v in values.items() if k != "bearing"}
    with pytest.raises(TypeError, match="missing \\['bearing'\\]"):
        Sensing.from_fields(missing)
    with pytest.raises(TypeError, match="unknown \\['colour'\\]"):
        Sensing.from_fields({**values, "colour": np.zeros((1, 2))})
