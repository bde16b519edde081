"""The compiled PPC step (baselines.ppc_kernel) against the numpy law of baselines.ppc.

Both controllers get the same sensing records; torques, every state array, the
diagnostics and the violation flags must agree to rounding (1e-9 relative to 1 + |x|;
the printed variant's 1/eps terms reach 1e6 and amplify last-bit differences of libm
against numpy's vector math, hence the relative measure). Needs numba; skipped without.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from baselines import make_controller
from baselines.ppc import PPCController
from baselines.testing import follower_at, sensing_from_world
from formation_env.compiled import jit
from formation_env.controller import ControllerContext
from formation_env.core import FormationSim
from formation_env.presets import get_preset

pytestmark = pytest.mark.skipif(not jit.AVAILABLE, reason="numba missing or switched off")

TOL = 1e-9
STATE = (
    "elapsed",
    "bearing_filtered",
    "heading_error",
    "effectiveness_estimate",
    "bias_estimate",
    "max_abs_z",
    "start_width",
    "distance_start",
    "avoid_range",
)
A = 0.3  # axle offset [m]


def _context(f: int = 2) -> ControllerContext:
    return ControllerContext(
        num_followers=f,
        parents=tuple(range(f)),
        axle_offset=A,
        wheel_radius=0.1,
        half_track=0.25,
        nominal_mass=10.0,
        nominal_inertia=5.0,
        collision_radius=0.5,
        comm_range=5.0,
        torque_limit=20.0,
        control_period=0.01,
    )


def _close(a: Any, b: Any, what: str) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    fin = np.isfinite(a)
    assert np.array_equal(fin, np.isfinite(b)), f"{what}: finiteness differs"
    assert np.array_equal(a[~fin], b[~fin]), f"{what}: non-finite values differ"
    if not fin.any():
        return 0.0
    err = float(np.max(np.abs(a[fin] - b[fin]) / (1.0 + np.abs(a[fin]))))
    assert err <= TOL, f"{what}: relative difference {err:.3g} > {TOL}"
    return err


def _compare(
    ref: PPCController, fast: PPCController, t_ref: np.ndarray, t_fast: np.ndarray, what: str
) -> float:
    err = _close(t_ref, t_fast, f"{what} torque")
    for name in STATE:
        err = max(err, _close(getattr(ref, name), getattr(fast, name), f"{what} {name}"))
    assert np.array_equal(ref.funnel_violation, fast.funnel_violation), f"{what} violation"
    d_ref, d_fast = ref.diagnostics(), fast.diagnostics()
    assert d_ref.keys() == d_fast.keys()
    for key in d_ref:
        if d_ref[key].dtype == bool:
            assert np.array_equal(d_ref[key], d_fast[key]), f"{what} diagnostics {key}"
        else:
            err = max(err, _close(d_ref[key], d_fast[key], f"{what} diagnostics {key}"))
    return err


def _random_scene(rng: np.random.Generator, b: int, f: int, k: int) -> Any:
    """Followers at random offsets from their leaders, obstacles scattered around them (some
    in range of the initiation distance R_a, some straddling the leader), random relay."""
    leader = np.stack(
        [
            rng.uniform(-2, 2, (b, f)),
            rng.uniform(-2, 2, (b, f)),
            rng.uniform(-np.pi, np.pi, (b, f)),
        ],
        axis=-1,
    )
    follower = follower_at(
        leader,
        rng.uniform(1.0, 4.8, (b, f)),
        rng.uniform(-np.pi, np.pi, (b, f)),
        rng.uniform(-np.pi, np.pi, (b, f)),
        A,
    )
    centre = follower[:, :1, :2] + rng.uniform(-3.0, 3.0, (b, k, 2))
    if k > 1:  # an exact copy: two obstacles at the same distance (the argmin tie)
        centre[:, 1] = centre[:, 0]
    obstacles = np.concatenate([centre, rng.uniform(0.2, 1.0, (b, k, 1))], axis=-1)
    return sensing_from_world(
        leader,
        follower,
        axle_offset=A,
        desired_distance=rng.uniform(2.0, 3.5, (b, f)),
        desired_bearing=rng.uniform(-np.pi, np.pi, (b, f)),
        follower_velocity=rng.normal(0.0, 0.8, (b, f, 2)),
        leader_velocity=rng.normal(0.0, 0.8, (b, f, 2)),
        obstacles=obstacles,
        relay=bool(rng.random() < 0.7),
    )


CASES = [
    ("ppc", {}),
    ("ppc-printed", {}),
    ("ppc-nonadaptive", {}),
    ("ppc-own", {}),
    ("ppc", {"obstacle": {"use_leader_relay": False}}),
    ("ppc", {"obstacle": {"enabled": False}}),
    ("ppc", {"obstacle": {"avoid_range": 2.0, "match_tolerance": 1e-3}}),
    ("ppc", {"distance_start_lower": 0.5, "distance_start_upper": 1.0, "bearing_rate": 2.0}),
    ("ppc", {"distance_normalisation": "centred"}),
    ("ppc", {"start_blend_time": 0.3}),  # the 60 ticks run past the blend
    ("ppc", {"start_blend_time": 0.2, "start_blend_per_level": 0.2}),
    ("ppc", {"depth_relax": 2.0, "bearing_rate": 2.0}),
    ("ppc-smooth-start", {"start_blend_time": 0.25}),
    ("ppc-deep", {}),
]


@pytest.mark.parametrize("name, overrides", CASES)
def test_compiled_step_matches_numpy_on_random_scenes(name: str, overrides: dict) -> None:
    rng = np.random.default_rng(7)
    b, f, k = 16, 2, 3
    ref = make_controller(name, _context(f), **overrides)
    fast = make_controller(name, _context(f), **overrides)
    assert isinstance(ref, PPCController) and isinstance(fast, PPCController)
    ref.fast, fast.fast = False, True
    first = _random_scene(rng, b, f, k)
    ref.reset(np.ones(b, bool), first)
    fast.reset(np.ones(b, bool), first)
    active = 0
    for tick in range(60):
        s = _random_scene(rng, b, f, k)
        t_ref, t_fast = ref.step(s, 0.01), fast.step(s, 0.01)
        _compare(ref, fast, t_ref, t_fast, f"{name} tick {tick}")
        active += int(ref.diagnostics()["avoid_active"].sum())
        if tick == 30:  # a partial reset between ticks
            mask = rng.random(b) < 0.5
            ref.reset(mask, s)
            fast.reset(mask, s)
    if overrides.get("obstacle", {}).get("enabled", True):
        assert active > 50  # the scenes exercised the obstacle strategy
    # scenes this random leave the funnels often, so the flags were exercised too
    assert ref.funnel_violation.any()


@pytest.mark.parametrize("preset", ["obstacles", "faults-heavy", "formation-switch"])
def test_closed_loop_compiled_controller_matches_numpy(preset: str) -> None:
    """The simulator with each controller path, 20 simulated seconds, 2 episodes: same
    trajectory to rounding (the closed loop is stable, so it stays within TOL)."""
    cfg = get_preset(preset)
    sims = [FormationSim(cfg, batch_size=2, controller="ppc") for _ in range(2)]
    sims[0].controller.fast = False  # type: ignore[attr-defined]
    for sim in sims:
        sim.reset([3, 4])
    zero = np.zeros((2, cfg.num_followers, 2))
    active = 0
    for step in range(400):
        out = [sim.step(zero) for sim in sims]
        err = _close(
            sims[0].state.followers,
            sims[1].state.followers,  # type: ignore[union-attr]
            f"{preset} step {step} followers",
        )
        assert err <= TOL
        _close(out[0].reward, out[1].reward, "reward")
        assert np.array_equal(out[0].funnel_violation, out[1].funnel_violation)
        active += int(sims[0].controller.diagnostics()["avoid_active"].sum())  # type: ignore[attr-defined]
    if preset == "obstacles":
        assert active > 0


@pytest.mark.parametrize(
    "controller, preset", [("ppc-smooth-start", "obstacles"), ("ppc-deep", "chain-4")]
)
def test_closed_loop_compiled_options_match_numpy(controller: str, preset: str) -> None:
    """The options beyond the paper in closed loop, compiled vs numpy, 5.5 simulated
    seconds (through the smooth start) on 2 episodes: the same trajectory to rounding."""
    cfg = get_preset(preset, **{"sim.duration": 5.5})
    sims = [
        FormationSim(cfg, batch_size=2, controller=controller, fast=fast) for fast in (False, True)
    ]
    for sim in sims:
        sim.reset([3, 4])
    zero = np.zeros((2, cfg.num_followers, 2))
    for step in range(cfg.sim.max_steps):
        out = [sim.step(zero) for sim in sims]
        _close(
            sims[0].state.followers,
            sims[1].state.followers,  # type: ignore[union-attr]
            f"{controller} step {step} followers",
        )
        assert np.array_equal(out[0].funnel_violation, out[1].funnel_violation)
    for name in STATE + ("start_offset",):
        _close(getattr(sims[0].controller, name), getattr(sims[1].controller, name), name)


def test_the_engine_chosen_for_the_simulator_reaches_the_named_controller() -> None:
    """A controller built by name follows the simulator's engine (its context's
    ``compiled``), also one wrapped by another; one passed in keeps its own choice. The
    engine is chosen once: there is no switch."""
    cfg = get_preset("default")
    assert FormationSim(cfg, 1, "ppc", fast=True).controller.fast is True  # type: ignore[attr-defined]
    assert FormationSim(cfg, 1, "ppc", fast=False).controller.fast is False  # type: ignore[attr-defined]
    for fast in (False, True):
        safe_sim = FormationSim(cfg, 1, "ppc-safe", fast=fast)
        assert safe_sim.fast is fast and safe_sim.context.compiled is fast
        assert safe_sim.controller.inner.fast is fast  # type: ignore[attr-defined]
    assert not hasattr(safe_sim, "set_fast")
    with pytest.raises(AttributeError):
        safe_sim.fast = False  # type: ignore[misc]
    own = PPCController(FormationSim(cfg, 1).context, fast=True)
    user_sim = FormationSim(cfg, 1, own, fast=False)
    assert not user_sim.fast and own.fast is True  # a controller passed in keeps its choice
    numpy_context = FormationSim(cfg, 1, fast=False).context
    assert PPCController(numpy_context).fast is False  # None: follow the context
    with pytest.raises(ValueError, match="fast must be"):
        PPCController(numpy_context, fast="yes")  # type: ignore[arg-type]


def test_compiled_step_independent_of_batch_and_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    b, f = 2048, 2  # B * F above PARALLEL_MIN_ROBOTS: split over threads
    s = _random_scene(rng, b, f, 2)
    ctrl = PPCController(_context(f), fast=True)
    ctrl.reset(np.ones(b, bool), s)
    monkeypatch.setattr(jit, "THREADS", 2)
    whole = ctrl.step(s, 0.01)
    one = PPCController(_context(f), fast=True)
    sub = sensing_slice(s, slice(5, 6))
    one.reset(np.ones(1, bool), sub)
    assert np.array_equal(one.step(sub, 0.01), whole[5:6])


def sensing_slice(s: Any, index: slice) -> Any:
    from dataclasses import fields, replace

    return replace(s, **{fl.name: getattr(s, fl.name)[index] for fl in fields(s)})


def test_fast_argument_is_checked() -> None:
    with pytest.raises(ValueError, match="fast"):
        PPCController(_context(), fast="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "preset, overrides",
    [
        ("obstacles", {}),
        ("chain-4", {"controller": "ppc-deep"}),
        ("faults-heavy", {"action.saturate": True}),
        ("formation-switch", {"sensing.distance_noise": 0.01, "sensing.message_loss": 0.2}),
    ],
)
def test_fused_env_step_matches_tick_by_tick(preset: str, overrides: dict) -> None:
    """FormationSim's fused env step (formation_env.compiled.env_step, one compiled call per
    env step) against the same compiled pieces called tick by tick from Python: identical
    episodes, partial resets included."""
    overrides = dict(overrides)
    controller = overrides.pop("controller", "ppc")
    cfg = get_preset(preset, **overrides)
    sims = [FormationSim(cfg, batch_size=3, controller=controller) for _ in range(2)]
    sims[1].controller.compiled_env_step = lambda: None  # type: ignore[attr-defined]
    rng = np.random.default_rng(5)
    for sim in sims:
        sim.reset([0, 1, 2])
    for k in range(240):
        action = rng.uniform(-1.0, 1.0, (3, cfg.num_followers, 2))
        outs = []
        for sim in sims:
            assert sim.state is not None
            if k == 120 or sim.state.done.any():
                mask = sim.state.done.copy() if k != 120 else np.array([True, False, True])
                sim.reset(np.flatnonzero(mask) + 50, mask=mask)
            outs.append(sim.step(action))
        a, b = sims[0].state, sims[1].state
        assert a is not None and b is not None
        for name in (
            "followers",
            "leader_pose",
            "inner_torque",
            "commanded_torque",
            "applied_torque",
            "time",
        ):
            assert np.array_equal(getattr(a, name), getattr(b, name)), f"step {k}: {name}"
        for name in (
            "observation",
            "reward",
            "cost",
            "connected",
            "funnel_violation",
            "distance_error",
            "terminated",
            "truncated",
        ):
            assert np.array_equal(getattr(outs[0], name), getattr(outs[1], name)), name
        for name in ("distance", "bearing", "heading_diff"):
            assert np.array_equal(getattr(a.held, name), getattr(b.held, name)), name
        ca, cb = sims[0].controller, sims[1].controller
        for name in STATE:
            assert np.array_equal(getattr(ca, name), getattr(cb, name)), f"step {k}: {name}"
        da, db = ca.diagnostics(), cb.diagnostics()  # type: ignore[attr-defined]
        for key in da:
            assert np.array_equal(da[key], db[key]), f"step {k}: diagnostics {key}"
    sa, sb = sims[0].last_sensing, sims[1].last_sensing
    assert sa is not None and sb is not None
    for field in (
        "obstacle_distance",
        "neighbor_distance",
        "neighbor_bearing",
        "neighbor_mask",
        "leader_message",
        "distance",
    ):  # the fused step's record is complete
        assert np.array_equal(getattr(sa, field), getattr(sb, field)), field


def test_fused_step_independent_of_batch_size_and_grouping() -> None:
    """Environments in a fused step are grouped (formation_env.compiled.env_step.GROUP_ROBOTS): an
    episode is bit-identical alone and at any position of a larger batch."""
    import pickle

    cfg = get_preset("obstacles")
    seeds = np.arange(30, 53)  # 23 environments: groups of 21 followers' environments
    batch = FormationSim(cfg, batch_size=len(seeds), controller="ppc")
    batch.reset(seeds)
    zero = np.zeros((len(seeds), cfg.num_followers, 2))
    for _ in range(30):
        batch.step(zero)
    copy = pickle.loads(pickle.dumps(batch))  # continues identically after a pickle
    for _ in range(10):
        out = batch.step(zero)
        out_copy = copy.step(zero)
        assert np.array_equal(out.observation, out_copy.observation)
    for k in (0, 20, 21, 22):
        alone = FormationSim(cfg, batch_size=1, controller="ppc")
        alone.reset([int(seeds[k])])
        for _ in range(40):
            last = alone.step(zero[:1])
        assert alone.state is not None and batch.state is not None
        assert np.array_equal(alone.state.followers[0], batch.state.followers[k])
        assert np.array_equal(last.observation[0], out.observation[k])
