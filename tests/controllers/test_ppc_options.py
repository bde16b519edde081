"""The PPC's options beyond the paper (baselines.ppc): centred distance normalisation,
smooth start of the reference, bearing funnels that relax with tree depth; and the
registered variants ppc-smooth-start and ppc-deep."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_ppc import context, random_sensing

from baselines import PPCConfig, PPCController, make_controller
from baselines.factories import DEEP_TREE, SMOOTH_START, TUNED
from baselines.funnel import normalize_asymmetric, normalize_centred, start_blend
from baselines.ppc import tree_depths
from formation_env import registry
from formation_env.core import FormationSim
from formation_env.presets import chain, get_preset, wedge

OFF = {
    "distance_normalisation": "paper",
    "start_blend_time": 0.0,
    "start_blend_per_level": 0.0,
    "depth_relax": 0.0,
}


def test_defaults_are_off():
    c = PPCConfig()
    assert all(getattr(c, k) == v for k, v in OFF.items())


@pytest.mark.parametrize(
    "field, value",
    [
        ("distance_normalisation", "middle"),
        ("start_blend_time", -1.0),
        ("depth_relax", -0.5),
        ("start_blend_time", float("nan")),
        ("start_blend_per_level", -1.0),
        ("start_blend_per_level", 1.0),
    ],
)
def test_option_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):  # a per-level blend needs a blend
        PPCConfig(**{field: value})


@pytest.mark.parametrize("fast", [False, True])
def test_options_off_give_the_ppc_bit_for_bit(fast):
    """Spelling the options' off values out changes nothing: same episode, both paths."""
    cfg = get_preset("obstacle-behind", **{"sim.duration": 1.5})
    if fast:
        pytest.importorskip("numba")
    spelled = PPCController(FormationSim(cfg).context, PPCConfig(**OFF), fast=fast)
    sims = [FormationSim(cfg, batch_size=2, controller=c, fast=fast) for c in ("ppc", spelled)]
    for sim in sims:
        sim.reset([5, 6])
    zero = np.zeros((2, cfg.num_followers, 2))
    for _ in range(cfg.sim.max_steps):
        a, b = (sim.step(zero) for sim in sims)
        assert np.array_equal(a.observation, b.observation)
    assert np.array_equal(sims[0].state.followers, sims[1].state.followers)


def test_centred_normalisation_keeps_the_funnel_and_is_zero_at_zero():
    rng = np.random.default_rng(0)
    lo, up = rng.uniform(0.05, 2.0, 500), rng.uniform(0.05, 2.0, 500)
    e = rng.uniform(-3.0, 3.0, 500)
    zc, zp = normalize_centred(e, lo, up), normalize_asymmetric(e, lo, up)
    inside = (e > -lo) & (e < up)
    assert np.array_equal(np.abs(zc) < 1, inside)  # the same constraint set as (9)
    assert np.array_equal(zc[~inside], zp[~inside])  # (9) itself outside
    assert np.all(np.sign(zc[inside]) == np.sign(e[inside]))
    assert np.allclose(normalize_centred(np.array([-1.5, 0.0, 2.0]), 1.5, 2.0), [-1, 0, 1])
    grid = np.linspace(-1.49, 1.99, 400)
    assert np.all(np.diff(normalize_centred(grid, 1.5, 2.0)) > 0)  # increasing
    assert normalize_asymmetric(0.0, 1.5, 2.0) < -0.1  # (9) pushes off the slot at e = 0


def test_start_blend_profile():
    t = np.linspace(0.0, 6.0, 6001)
    s = start_blend(t, 5.0)
    assert s[0] == 1.0 and np.all(s[t >= 5.0] == 0.0)
    assert np.all(np.diff(s) <= 0)
    slope = np.diff(s) / np.diff(t)
    assert abs(slope[0]) < 1e-5 and abs(slope[4999]) < 1e-5  # zero slope at both ends
    assert np.isclose(start_blend(2.5, 5.0), 0.5)


def test_tree_depths():
    assert tree_depths((0, 0, 1)).tolist() == [1, 1, 2]
    assert tree_depths(chain(5).parents).tolist() == [1, 2, 3, 4, 5]
    assert tree_depths(wedge(6).parents).tolist() == [1, 1, 2, 2, 3, 3]
    assert tree_depths((0, 3, 1)).tolist() == [1, 3, 2]  # a child listed before its leader
    with pytest.raises(ValueError, match="cycle"):
        tree_depths((2, 1))


def _started(config: PPCConfig, seed: int = 1):
    rng = np.random.default_rng(seed)
    s, _, _ = random_sensing(rng, spread=0.4)
    ctrl = PPCController(context(), config, fast=False)
    ctrl.reset(np.ones(s.batch_size, bool), s)
    return ctrl, s


def test_start_blend_starts_the_reference_at_the_measured_pose():
    ctrl, s = _started(PPCConfig(start_blend_time=2.0))
    plain, _ = _started(PPCConfig())
    d0, dd = s.distance, s.desired_distance + s.distance_offset
    assert np.allclose(ctrl._distance_ref(s), d0)  # e1(0) = 0
    assert np.allclose(plain._distance_ref(s), dd)
    # the distance funnel starts wide enough for both d(0) and d_des, and no wider than
    # R_m < d < D allows: at every time the funnel's edges stay inside (R_m, D)
    ctx = context()
    lo0, up0 = ctrl.distance_start[..., 0], ctrl.distance_start[..., 1]
    assert np.allclose(lo0, np.minimum(d0, dd) - ctx.collision_radius)
    assert np.allclose(up0, ctx.comm_range - np.maximum(d0, dd))
    for t in np.linspace(0.0, 4.0, 41):
        ctrl.elapsed = np.full_like(ctrl.elapsed, t)
        lo, up, _, _ = ctrl._widths()
        ref = ctrl._distance_ref(s)
        assert np.all(ref - lo >= ctx.collision_radius - 1e-12)
        assert np.all(ref + up <= ctx.comm_range + 1e-12)
    # after the blend the reference is the desired one again
    assert np.allclose(ctrl._distance_ref(s), dd)
    psi_d = s.desired_bearing
    assert np.allclose(ctrl._bearing_ref(psi_d, s), psi_d)
    ctrl.elapsed = np.zeros_like(ctrl.elapsed)
    assert np.allclose(ctrl._bearing_ref(psi_d, s), s.bearing)  # starts at psi(0)


def test_start_blend_per_level_lengthens_the_blend_deeper_in_the_tree():
    ctrl, s = _started(PPCConfig(start_blend_time=2.0, start_blend_per_level=1.5))
    assert ctrl.blend_time.tolist() == [2.0, 2.0, 3.5]  # depths (1, 1, 2)
    ctrl.elapsed = np.full_like(ctrl.elapsed, 2.5)  # past the first level's blend only
    dd = s.desired_distance + s.distance_offset
    ref = ctrl._distance_ref(s)
    assert np.allclose(ref[:, :2], dd[:, :2])
    assert not np.allclose(ref[:, 2], dd[:, 2])
    ctrl.elapsed = np.full_like(ctrl.elapsed, 3.5)
    assert np.allclose(ctrl._distance_ref(s), dd)


def test_centred_start_blend_starts_with_zero_distance_error():
    ctrl, s = _started(PPCConfig(**SMOOTH_START))
    ctrl.step(s, 0.01)
    z = ctrl.diagnostics()["z"]
    assert np.allclose(z[..., 0], 0.0, atol=1e-12)  # the paper's z1 would be (lo-up)/(lo+up)
    paper, _ = _started(PPCConfig(start_blend_time=5.0))
    paper.step(s, 0.01)
    assert np.abs(paper.diagnostics()["z"][..., 0]).min() > 1e-3


def test_depth_relax_slows_the_bearing_funnel_by_depth():
    ctrl, s = _started(PPCConfig(depth_relax=2.0))
    plain, _ = _started(PPCConfig())
    for c in (ctrl, plain):
        c.elapsed = np.full_like(c.elapsed, 3.0)
    _, _, w, _ = ctrl._widths()
    _, _, w0, _ = plain._widths()
    depth = tree_depths(context().parents)  # (1, 1, 2)
    cfg = PPCConfig()
    for f, k in enumerate(depth):
        rate = cfg.bearing_rate / (1.0 + 2.0 * (k - 1))
        expect = (cfg.bearing_start - cfg.bearing_end) * np.exp(-rate * 3.0) + cfg.bearing_end
        assert np.allclose(w[:, f, 1], expect)
    assert np.array_equal(w[..., [0, 2, 3, 4]], w0[..., [0, 2, 3, 4]])  # other channels
    assert np.array_equal(w[:, :2, 1], w0[:, :2, 1]) and np.all(w[:, 2, 1] > w0[:, 2, 1])


def test_registered_variants():
    names = registry.names()
    assert {"ppc-smooth-start", "ppc-deep", "ppc-tuned"} <= set(names)
    tuned = make_controller("ppc-tuned", context())
    assert isinstance(tuned, PPCController)
    assert tuned.config == PPCConfig(**TUNED) and TUNED == {"bearing_rate": 0.15}
    ctx = context()
    smooth = make_controller("ppc-smooth-start", ctx)
    deep = make_controller("ppc-deep", ctx, bearing_rate=0.4)  # overrides still apply
    assert isinstance(smooth, PPCController) and isinstance(deep, PPCController)
    for key, value in SMOOTH_START.items():
        assert getattr(smooth.config, key) == value
    for key, value in DEEP_TREE.items():
        assert getattr(deep.config, key) == value
    assert deep.config.bearing_rate == 0.4
    assert dataclasses.replace(smooth.config, **OFF) == PPCConfig()


def test_remedy_lowers_the_start_transient_on_the_same_seeds():
    """A few episodes: the smooth start lowers the torque variation of the first 5 s and
    leaves every funnel (docs/sensitivity.md has the 100-episode numbers)."""
    from training.studies.sensitivity_run import Cell, run_cell

    cfg = get_preset("default", **{"sim.duration": 6.0})
    ppc = run_cell(Cell(cfg, "ppc"), 4, 1000)
    smooth = run_cell(Cell(cfg, "ppc-smooth-start"), 4, 1000)
    assert smooth["funnel_violation"] == 0 and smooth["holds"]
    assert smooth["tv_start"] < 0.7 * ppc["tv_start"]
    assert smooth["tv_start_worst_wheel"] < ppc["tv_start_worst_wheel"]


@pytest.mark.slow
def test_deep_variant_keeps_a_chain_of_eight_connected_where_the_ppc_does_not():
    from training.studies.sensitivity_grid import scene_config
    from training.studies.sensitivity_run import Cell, run_cell

    cfg = scene_config("chain-8")
    ppc = run_cell(Cell(cfg, "ppc"), 40, 1000)
    deep = run_cell(Cell(cfg, "ppc-deep"), 40, 1000)
    assert deep["connected"] == 40 and deep["holds"]
    assert ppc["connected"] < 40 and ppc["funnel_violation"] == 40


@pytest.mark.slow
def test_remedy_removes_the_start_transient_over_100_episodes():
    from training.studies.sensitivity_run import Cell, run_cell

    cfg = get_preset("default")
    ppc = run_cell(Cell(cfg, "ppc"), 100, 1000)
    smooth = run_cell(Cell(cfg, "ppc-smooth-start"), 100, 1000)
    assert smooth["holds"] and smooth["funnel_violation"] == 0
    assert smooth["tv_start"] < 0.55 * ppc["tv_start"]  # 5.75 vs 11.46 N m/s
    assert smooth["tv_late"] < 1.2 * ppc["tv_late"]
