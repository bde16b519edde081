"""The reference-shaping action mode, the linear residual hold, the relative reward and the
optional observation features."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import assert_same_state, quiet, short, state_arrays

from baselines import make_controller
from baselines.obstacle_strategy import modified_bearing
from baselines.testing import sensing_from_world
from formation_env import get_preset
from formation_env.compiled import jit
from formation_env.core import FormationSim, controller_context
from formation_env.observation import base_size, observation_size
from formation_env.reference import offset_bounds, offset_path, target_offsets

INNER = (
    "ppc",
    "ppc-nonadaptive",
    "ppc-own",
    "classical",
    "potential-field",
    "ppc-safe",
    "ppc-own-safe",
    "classical-safe",
)
PATHS = [False] + ([True] if jit.AVAILABLE else [])


def _run(cfg, controller, actions, seeds=(3, 4), fast=True):
    sim = FormationSim(cfg, len(seeds), controller, fast=fast)
    obs = [sim.reset(list(seeds))]
    outs = []
    for a in actions:
        out = sim.step(a)
        obs.append(out.observation)
        outs.append(out)
    return sim, obs, outs


# ----------------------------------------------------------------- zero action = inner loop
@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("controller", INNER)
def test_zero_action_reproduces_the_inner_controller_bit_for_bit(controller, fast):
    base = short("faults-heavy", **{"sim.duration": 1.5})
    zeros = [np.zeros((2, 3, 2))] * base.sim.max_steps
    ref_sim, ref_obs, ref_out = _run(base, controller, zeros, fast=fast)
    cfg = base.replace(**{"action.mode": "reference"})
    sim, obs, out = _run(cfg, controller, zeros, fast=fast)
    n = base_size(cfg)
    for o_ref, o in zip(ref_obs, obs, strict=True):
        np.testing.assert_array_equal(o[..., :n], o_ref)
        np.testing.assert_array_equal(o[..., n:], 0.0)  # the offsets stay zero
    for a, b in zip(ref_out, out, strict=True):
        for name in ("reward", "distance_error", "bearing_error", "cost", "funnel_violation"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    ref, got = state_arrays(ref_sim), state_arrays(sim)
    assert_same_state(ref, got, f"{controller} reference mode")


def test_linear_residual_hold_with_zero_action_is_the_held_residual():
    base = short("default", **{"sim.duration": 1.0})
    zeros = [np.zeros((2, 3, 2))] * base.sim.max_steps
    ref_sim, _, ref_out = _run(base, "ppc", zeros)
    sim, _, out = _run(base.replace(**{"action.residual_hold": "linear"}), "ppc", zeros)
    assert_same_state(state_arrays(ref_sim), state_arrays(sim), "linear hold")


# ------------------------------------------------------------------ bounds and the rate limit
def test_offset_band_keeps_the_shaped_reference_inside_the_ranges():
    cfg = get_preset(
        "formation-switch", **{"action.mode": "reference", "action.reference_distance": 5.0}
    )
    lower, upper = offset_bounds(cfg)
    f = cfg.formation
    r_m, d_max = cfg.sensing.collision_radius, cfg.sensing.comm_range
    margin = cfg.action.reference_margin
    for dist in (f.distance, f.switch_distance):
        d = np.asarray(dist)
        assert np.all(d + lower[:, 0] >= r_m + margin - 1e-12)
        assert np.all(d + upper[:, 0] <= d_max - margin + 1e-12)
    for bear in (f.bearing, f.switch_bearing):
        p = np.asarray(bear)
        assert np.all(np.abs(p + lower[:, 1]) <= math.pi / 2 + 1e-12)
        assert np.all(np.abs(p + upper[:, 1]) <= math.pi / 2 + 1e-12)
    assert np.all(lower <= 0) and np.all(upper >= 0)
    a = np.array([[[1.0, -1.0]] * 3, [[-1.0, 1.0]] * 3, [[0.5, 0.0]] * 3])
    t = target_offsets(a, lower[None], upper[None])
    np.testing.assert_array_equal(t[0, :, 0], upper[:, 0])
    np.testing.assert_array_equal(t[0, :, 1], lower[:, 1])
    np.testing.assert_array_equal(t[1, :, 0], lower[:, 0])
    np.testing.assert_array_equal(t[2, :, 0], 0.5 * upper[:, 0])
    np.testing.assert_array_equal(t[2, :, 1], 0.0)


def test_a_margin_that_leaves_no_band_is_rejected_naming_the_field():
    with pytest.raises(ValueError, match="action.reference_margin"):
        get_preset("default", **{"action.mode": "reference", "action.reference_margin": 1.6})
    with pytest.raises(ValueError, match="action.reference_distance_rate"):
        get_preset("default", **{"action.reference_distance_rate": 0.0})


def test_offsets_lag_the_command_at_most_at_the_rate_limit_and_reach_it():
    rng = np.random.default_rng(0)
    rates = np.array([0.05, 0.1])
    start = rng.uniform(-1, 1, (4, 3, 2))
    target = rng.uniform(-1, 1, (4, 3, 2))
    dt, gain = 0.01, 1.0 - np.exp(-0.01 / 0.5)
    offsets, speed = offset_path(start, target, rates, gain, dt, 6000)  # 60 s
    np.testing.assert_array_equal(offsets[0], start)
    steps = np.diff(offsets, axis=0)
    assert np.all(np.abs(steps) <= rates * dt + 1e-15)  # the rate limit
    np.testing.assert_allclose(steps, speed[:-1] * dt, atol=1e-15)  # the reported rate
    assert np.all(speed[-1] == 0.0)
    # the distance from the command never grows, and it is reached
    gap = np.abs(target - offsets)
    assert np.all(np.diff(gap, axis=0) <= 1e-15)
    np.testing.assert_allclose(offsets[-1], target, atol=1e-9)
    # near the command the lag, not the cap, sets the pace (a jittering command is smoothed)
    near, _ = offset_path(target + 1e-3, target, rates, gain, dt, 1)
    np.testing.assert_allclose(near[1] - near[0], -1e-3 * gain, rtol=1e-9)


class OffsetRecorder:
    """Zero torque; records the offsets of every sensing record it is given."""

    def __init__(self):
        self.funnel_violation = np.zeros((1, 3), bool)
        self.seen: list[np.ndarray] = []

    def reset(self, mask, sensing):
        self.seen.clear()

    def step(self, sensing, dt):
        self.seen.append(
            np.stack(
                [
                    sensing.distance_offset,
                    sensing.bearing_offset,
                    sensing.distance_offset_rate,
                    sensing.bearing_offset_rate,
                ],
                axis=-1,
            ).copy()
        )
        return np.zeros(sensing.distance.shape + (2,))


def test_controller_sees_the_rate_limited_offsets_at_every_tick():
    cfg = quiet(**{"action.mode": "reference"})
    ctl = OffsetRecorder()
    sim = FormationSim(cfg, controller=ctl)
    sim.reset([0])
    a = np.zeros((1, 3, 2))
    a[0, :, 0], a[0, :, 1] = 1.0, -1.0
    for _ in range(4):
        out = sim.step(a)
    seen = np.array(ctl.seen)[:, 0]  # (ticks, F, 4)
    dt = cfg.sim.controller_dt
    act = cfg.action
    k = np.arange(seen.shape[0])
    np.testing.assert_allclose(seen[:, 0, 0], act.reference_distance_rate * k * dt, atol=1e-12)
    np.testing.assert_allclose(seen[:, 0, 1], -act.reference_bearing_rate * k * dt, atol=1e-12)
    np.testing.assert_array_equal(seen[:, 0, 2], act.reference_distance_rate)
    np.testing.assert_array_equal(seen[:, 0, 3], -act.reference_bearing_rate)
    end = act.reference_distance_rate * 4 * cfg.sim.env_dt
    np.testing.assert_allclose(sim.state.reference_offset[0, :, 0], end, atol=1e-12)
    # the observation carries the offsets, normalised by their maxima
    n = base_size(cfg)
    np.testing.assert_allclose(out.observation[0, :, n], end / act.reference_distance, rtol=1e-6)
    # a reset zeroes them
    sim.reset([1])
    assert np.all(sim.state.reference_offset == 0.0)


@pytest.mark.skipif(not jit.AVAILABLE, reason="needs numba")
def test_fused_and_tick_by_tick_paths_agree_with_random_offsets():
    cfg = short("faults-heavy", **{"action.mode": "reference", "sim.duration": 2.0})
    rng = np.random.default_rng(7)
    actions = [rng.uniform(-1, 1, (2, 3, 2)) for _ in range(cfg.sim.max_steps)]
    fused_sim, fused_obs, _ = _run(cfg, "ppc", actions, fast=True)
    numpy_sim, numpy_obs, _ = _run(cfg, "ppc", actions, fast=False)
    for a, b in zip(fused_obs, numpy_obs, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-5)
    np.testing.assert_array_equal(
        fused_sim.state.reference_offset, numpy_sim.state.reference_offset
    )
    np.testing.assert_allclose(fused_sim.state.followers, numpy_sim.state.followers, atol=1e-9)


# -------------------------------------------------------------- the lever and the funnels
@pytest.mark.parametrize("controller", ("ppc", "classical"))
def test_a_distance_offset_moves_the_formation(controller):
    cfg = get_preset("no-faults", **{"action.mode": "reference", "sim.duration": 20.0})
    a = np.zeros((2, 3, 2))
    a[..., 0] = -0.3  # -0.3 m: the band's lower edge is -1 m
    sim, _, outs = _run(cfg, controller, [a] * cfg.sim.max_steps)
    late = np.array([o.distance_error for o in outs[-100:]])
    np.testing.assert_allclose(sim.state.reference_offset[..., 0], -0.3)
    assert abs(late.mean() - (-0.3)) < 0.05, late.mean()


def test_ppc_adds_the_bearing_offset_after_its_obstacle_rule():
    ctx = controller_context(get_preset("obstacle-behind"))
    s = sensing_from_world(
        [[[0.0, 0.0, 0.0]]],
        [[[-3.3, 0.0, 0.0]]],
        axle_offset=ctx.axle_offset,
        desired_distance=3.0,
        desired_bearing=0.0,
        obstacles=[[[-4.3, 1.2, 0.5]]],
    )
    off = 0.3
    shaped = dataclasses.replace(s, bearing_offset=np.full((1, 1), off))
    ctx = dataclasses.replace(ctx, num_followers=1, parents=(0,))
    for fast in PATHS:
        ppc = make_controller("ppc", ctx)
        ppc.fast = fast
        ppc.reset(np.ones(1, bool), shaped)
        ppc.step(shaped, 0.01)
        got = ppc.diagnostics()["bearing_ref"]
        geo = modified_bearing(s, ppc.avoid_range, ppc.config.obstacle, ctx.axle_offset)
        assert geo.active.all()  # the obstacle rule acts here
        np.testing.assert_allclose(got, geo.bearing_ref + off, atol=1e-12)


def test_funnels_stay_valid_on_a_full_step_of_the_offsets():
    """Full steps (a = +-1 on both channels, up then down) at the default rate limits: no
    funnel is left, every edge stays connected (measured on more seeds in the docs)."""
    cfg = get_preset("default", **{"action.mode": "reference"})
    b = 4
    for pattern in ([1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]):
        sim = FormationSim(cfg, b, "ppc")
        sim.reset(np.arange(b) + 500)
        a = np.zeros((b, 3, 2))
        largest = np.zeros(2)
        for t in range(cfg.sim.max_steps):
            a[:] = 0.0 if t < 160 else (pattern if t < 400 else -np.asarray(pattern))
            sim.step(a)
            largest = np.maximum(largest, np.abs(sim.state.reference_offset).max(axis=(0, 1)))
        assert not sim.controller.funnel_violation.any(), (pattern, sim.controller.max_abs_z.max())
        assert not sim.state.stats.ever_disconnected.any()
        assert np.all(largest > 0.5), largest  # the steps were taken on both channels


# --------------------------------------------------------------------- relative reward
@pytest.mark.parametrize("mode", ("residual", "reference"))
def test_relative_reward_is_zero_for_the_zero_action_and_the_difference_otherwise(mode):
    cfg = short("faults-heavy", **{"action.mode": mode, "sim.duration": 1.0})
    rel = cfg.replace(**{"reward.relative": True})
    zeros = [np.zeros((2, 3, 2))] * cfg.sim.max_steps
    _, _, outs = _run(rel, "ppc", zeros)
    for o in outs:
        np.testing.assert_array_equal(o.reward, 0.0)
    rng = np.random.default_rng(3)
    actions = [rng.uniform(-1, 1, (2, 3, 2)) for _ in range(cfg.sim.max_steps)]
    _, _, plain = _run(cfg, "ppc", actions)
    _, _, twin = _run(cfg, "ppc", zeros)
    _, _, got = _run(rel, "ppc", actions)
    for p, t, g in zip(plain, twin, got, strict=True):
        np.testing.assert_array_equal(g.reward, p.reward - t.reward)
        np.testing.assert_array_equal(g.cost, p.cost)  # costs stay the policy's own
    assert any(np.abs(g.reward).max() > 0 for g in got)


def test_relative_reward_needs_an_inner_loop():
    with pytest.raises(ValueError, match="reward.relative"):
        get_preset("default", **{"action.mode": "torque", "reward.relative": True})


def test_cost_weight_subtracts_the_cost():
    cfg = short("default", **{"termination.on_collision": False})
    pen = cfg.replace(**{"reward.w_cost": 2.0})
    rng = np.random.default_rng(5)
    actions = [rng.uniform(-1, 1, (2, 3, 2)) for _ in range(10)]
    _, _, plain = _run(cfg, "ppc", actions)
    _, _, got = _run(pen, "ppc", actions)
    for p, g in zip(plain, got, strict=True):
        np.testing.assert_array_equal(g.reward, p.reward - 2.0 * p.cost)


# ------------------------------------------------------------------ observation features
def test_optional_observation_features():
    cfg = short(
        "obstacles-simultaneous",
        **{
            "observation.neighbors": True,
            "observation.controller_state": True,
            "action.mode": "reference",
        },
    )
    sim = FormationSim(cfg, 2, "ppc")
    assert sim.obs_size == observation_size(cfg, 14) == base_size(cfg) + 4 * 3 + 2 + 14
    obs = sim.reset([0, 1])
    s = sim.last_sensing
    n = base_size(cfg)
    nb = obs[..., n : n + 12].reshape(2, 3, 3, 4)
    np.testing.assert_array_equal(nb[..., 0], s.neighbor_mask)
    np.testing.assert_allclose(nb[..., 1], s.neighbor_distance / cfg.sensing.comm_range, rtol=1e-6)
    feats = obs[..., n + 14 :]
    np.testing.assert_array_equal(feats[..., :10], 0.0)  # before the first tick
    np.testing.assert_array_equal(feats[..., 10:12], 1.0)  # rho_hat starts at 1
    out = sim.step(np.zeros((2, 3, 2)))
    feats = out.observation[..., n + 14 :]
    diag = sim.controller.diagnostics()
    np.testing.assert_allclose(feats[..., :5], diag["z"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(feats[..., 5:10], diag["width"], rtol=1e-5)
    np.testing.assert_allclose(feats[..., 10:12], diag["effectiveness_estimate"], rtol=1e-6)
    assert np.abs(feats[..., :5]).max() > 0  # live values


def test_controller_state_needs_a_controller_with_features():
    cfg = short("default", **{"observation.controller_state": True})
    with pytest.raises(ValueError, match="observation.controller_state"):
        FormationSim(cfg, 1, "classical")
    FormationSim(cfg, 1, "ppc-safe")  # the safety filter forwards its PPC's features


# ------------------------------------------------------------------ increment commands
def test_increment_command_integrates_the_action_within_the_band():
    cfg = quiet(
        **{
            "action.mode": "reference",
            "action.reference_command": "increment",
            "action.reference_distance": 0.02,
        }
    )
    sim = FormationSim(cfg, controller=OffsetRecorder())
    n = base_size(cfg)
    assert sim.obs_size == n + 4  # offsets and commanded offsets
    sim.reset([0])
    steps = (
        np.array([cfg.action.reference_distance_rate, cfg.action.reference_bearing_rate])
        * cfg.sim.env_dt
    )
    a = np.zeros((1, 3, 2))
    a[0, :, 0], a[0, :, 1] = 1.0, -0.5
    for k in range(1, 11):  # the distance command reaches the band's edge at k = 8
        out = sim.step(a)
        target = sim.require_state().reference_target[0]
        np.testing.assert_allclose(target[:, 0], min(k * steps[0], 0.02), atol=1e-15)
        np.testing.assert_allclose(target[:, 1], -0.5 * k * steps[1], atol=1e-15)
    np.testing.assert_allclose(out.observation[0, :, n + 2], 1.0, rtol=1e-6)  # at the edge
    held = sim.require_state().reference_target.copy()
    sim.step(np.zeros((1, 3, 2)))  # a zero action holds the command
    np.testing.assert_array_equal(sim.require_state().reference_target, held)


@pytest.mark.parametrize("fast", PATHS)
def test_increment_command_zero_action_is_the_inner_controller(fast):
    base = short("faults-heavy", **{"sim.duration": 1.0})
    zeros = [np.zeros((2, 3, 2))] * base.sim.max_steps
    ref_sim, _, ref_out = _run(base, "ppc", zeros, fast=fast)
    cfg = base.replace(**{"action.mode": "reference", "action.reference_command": "increment"})
    sim, _, out = _run(cfg, "ppc", zeros, fast=fast)
    for a, b in zip(ref_out, out, strict=True):
        np.testing.assert_array_equal(a.reward, b.reward)
    np.testing.assert_array_equal(ref_sim.require_state().followers, sim.require_state().followers)


@pytest.mark.parametrize("fast", PATHS)
def test_reference_start_with_zero_increments_is_the_constant_offset(fast):
    """A start offset held by zero increments gives the episode of the same constant
    action in offset mode, bit for bit (the warm start of a learned policy at a baseline)."""
    start = ((0.3, -0.2), (-0.5, 0.4), (0.1, 0.0))
    base = short("faults-heavy", **{"sim.duration": 2.0, "action.mode": "reference"})
    const = np.broadcast_to(np.asarray(start), (2, 3, 2))
    _, _, offset_out = _run(base, "ppc", [const] * base.sim.max_steps, fast=fast)
    cfg = base.replace(
        **{
            "action.reference_command": "increment",
            "action.reference_start": [list(p) for p in start],
        }
    )
    zeros = [np.zeros((2, 3, 2))] * base.sim.max_steps
    sim, _, out = _run(cfg, "ppc", zeros, fast=fast)
    lower, upper = offset_bounds(cfg)
    np.testing.assert_array_equal(
        sim.require_state().reference_target[0], target_offsets(const[0], lower, upper)
    )
    for a, b in zip(offset_out, out, strict=True):
        np.testing.assert_array_equal(a.reward, b.reward)
        np.testing.assert_array_equal(a.distance, b.distance)
        np.testing.assert_array_equal(a.bearing, b.bearing)
    assert np.abs(out[-1].distance_error).max() > 0.05  # the offset did move the formation


@pytest.mark.parametrize(
    "bad,needle",
    [
        ({"action.reference_start": [[0.1, 0.0]] * 3}, "increment"),  # offset command
        (
            {"action.reference_command": "increment", "action.reference_start": [[0.1, 0.0]] * 2},
            "one pair per follower",
        ),
        (
            {"action.reference_command": "increment", "action.reference_start": [[1.5, 0.0]] * 3},
            "in [-1, 1]",
        ),
        (
            {"action.reference_command": "increment", "action.reference_start": [[0.1]] * 3},
            "in [-1, 1]",
        ),
    ],
)
def test_bad_reference_starts_name_the_field(bad, needle):
    with pytest.raises(ValueError, match="action.reference_start") as e:
        get_preset("default").replace(**{"action.mode": "reference", **bad})
    assert needle in str(e.value)
