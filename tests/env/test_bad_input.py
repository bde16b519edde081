"""Bad input is rejected with a clear error and leaves the simulator exactly as it was:
actions (NaN/inf, shapes, range, agent names), call order, configs, seeds, presets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import TestController, assert_unchanged, quiet, short, snapshot

import formation_env
from formation_env import get_preset
from formation_env.adapters.gymnasium_env import FormationTrackingEnv, FormationVectorEnv
from formation_env.config import EnvConfig, FaultConfig, FaultInterval, SensingConfig
from formation_env.core import FormationSim
from formation_env.presets import load_config, resolve

F = 3
BAD_ACTIONS = {
    "nan": np.full((1, F, 2), np.nan),
    "one-nan": np.where(np.eye(F, 2, dtype=bool)[None], np.nan, 0.1),
    "inf": np.full((1, F, 2), np.inf),
    "-inf": np.full((1, F, 2), -np.inf),
    "too-large": np.full((1, F, 2), 1.5),
    "too-small": np.full((1, F, 2), -1.01),
    "shape-flat": np.zeros(F * 2),
    "shape-agents": np.zeros((1, F + 1, 2)),
    "shape-wheels": np.zeros((1, F, 3)),
    "shape-transposed": np.zeros((1, 2, F)),
    "string": np.array([["a", "b"]] * F)[None],
}


def running_sim(controller=None, steps: int = 3) -> FormationSim:
    sim = FormationSim(
        short(), batch_size=1, controller=controller if controller is not None else TestController()
    )
    sim.reset([7])
    for _ in range(steps):
        sim.step(np.full((1, F, 2), 0.1))
    return sim


# ----------------------------------------------------------------------------- core
@pytest.mark.parametrize("name", sorted(BAD_ACTIONS))
def test_core_rejects_bad_action_and_keeps_state(name):
    sim = running_sim()
    before = snapshot(sim)
    with pytest.raises(ValueError, match=None if name == "string" else "action"):
        sim.step(BAD_ACTIONS[name])
    assert_unchanged(sim, before)
    sim.step(np.zeros((1, F, 2)))  # still usable
    assert sim.state.steps[0] == 4


@pytest.mark.parametrize(
    "name", [n for n in sorted(BAD_ACTIONS) if n.startswith("shape") or n == "string"]
)
def test_core_checked_step_still_rejects_what_is_not_a_float64_batch(name):
    """``checked=True`` (the adapters, after their own action rule) skips only the value
    checks: an action of another shape or dtype goes through the full check."""
    sim = running_sim()
    before = snapshot(sim)
    with pytest.raises(ValueError, match=None if name == "string" else "action"):
        sim.step(BAD_ACTIONS[name], checked=True)
    assert_unchanged(sim, before)


def test_core_accepts_boundary_actions():
    sim = running_sim()
    sim.step(np.ones((1, F, 2)))
    sim.step(-np.ones((1, F, 2)))
    assert sim.state.steps[0] == 5


def test_core_step_before_reset():
    sim = FormationSim(short(), controller=None)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.zeros((1, F, 2)))
    assert sim.state is None


def test_core_step_after_done_raises_and_keeps_state():
    sim = FormationSim(short(**{"sim.duration": 0.1}), batch_size=2, controller=None)
    sim.reset([0, 1])
    sim.step(np.zeros((2, F, 2)))
    out = sim.step(np.zeros((2, F, 2)))
    assert out.truncated.all()
    before = snapshot(sim)
    with pytest.raises(RuntimeError, match="done"):
        sim.step(np.zeros((2, F, 2)))
    assert_unchanged(sim, before)
    # a partial reset is not enough: env 1 is still done
    sim.reset([5], mask=np.array([True, False]))
    with pytest.raises(RuntimeError, match=r"\[1\]"):
        sim.step(np.zeros((2, F, 2)))


def test_core_bad_constructor_arguments():
    with pytest.raises(ValueError, match="batch_size"):
        FormationSim(short(), batch_size=0)
    with pytest.raises(ValueError, match="batch_size"):
        FormationSim(short(), batch_size=2.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="config"):
        FormationSim({"sim": {}})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="controller"):
        FormationSim(short(), controller=object())


def test_core_bad_reset_arguments():
    sim = FormationSim(short(), batch_size=2, controller=None)
    with pytest.raises(RuntimeError, match="first reset"):
        sim.reset([1], mask=np.array([True, False]))
    assert sim.state is None
    with pytest.raises(ValueError, match="seeds"):
        sim.reset([1, 2, 3])
    with pytest.raises(ValueError, match=">= 0"):
        sim.reset([1, -2])
    assert sim.state is None
    sim.reset([1, 2])
    before = snapshot(sim)
    with pytest.raises(ValueError, match="mask"):
        sim.reset([3], mask=np.array([True, False, True]))
    with pytest.raises(ValueError, match="seeds"):
        sim.reset([3, 4, 5], mask=np.array([True, False]))
    with pytest.raises(ValueError, match=">= 0"):
        sim.reset([-3], mask=np.array([True, False]))
    assert_unchanged(sim, before)


def test_core_rejects_non_integer_seed():
    sim = FormationSim(short(), controller=None)
    with pytest.raises(ValueError, match="seed"):
        sim.reset([1.5])


# ----------------------------------------------------------------------------- PettingZoo
def pz_env(**kw):
    env = formation_env.parallel_env(short(), controller=TestController(), **kw)
    env.reset(seed=3)
    env.step({a: np.zeros(2) for a in env.agents})
    return env


PZ_BAD = {
    "unknown-agent": (
        {"follower_0": [0, 0], "follower_1": [0, 0], "follower_2": [0, 0], "follower_9": [0, 0]},
        "unknown",
    ),
    "leader-name": (
        {"follower_0": [0, 0], "follower_1": [0, 0], "follower_2": [0, 0], "leader": [0, 0]},
        "unknown",
    ),
    "missing-agent": ({"follower_0": [0, 0], "follower_1": [0, 0]}, "missing"),
    "nan": ({"follower_0": [np.nan, 0], "follower_1": [0, 0], "follower_2": [0, 0]}, "finite"),
    "inf": ({"follower_0": [0, 0], "follower_1": [0, np.inf], "follower_2": [0, 0]}, "finite"),
    "string": (
        {"follower_0": [0, 0], "follower_1": [0, 0], "follower_2": ["a", 0]},
        "follower_2 must be numeric",
    ),
    "none": (
        {"follower_0": None, "follower_1": [0, 0], "follower_2": [0, 0]},
        "follower_0 must be numeric",
    ),
    "shape": ({"follower_0": [0, 0, 0], "follower_1": [0, 0], "follower_2": [0, 0]}, "shape"),
    "scalar": ({"follower_0": 0.5, "follower_1": [0, 0], "follower_2": [0, 0]}, "shape"),
    "not-a-dict": (np.zeros((3, 2)), "dict"),
}


@pytest.mark.parametrize("name", sorted(PZ_BAD))
def test_pettingzoo_rejects_bad_actions_and_keeps_state(name):
    env = pz_env()
    actions, match = PZ_BAD[name]
    before = snapshot(env.sim)
    agents = list(env.agents)
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    assert_unchanged(env.sim, before)
    assert env.agents == agents
    env.step({a: np.zeros(2) for a in env.agents})


def test_pettingzoo_step_before_reset_and_after_done():
    env = formation_env.parallel_env(short(**{"sim.duration": 0.1}), controller=None)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    env.reset(seed=0)
    for _ in range(2):
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(trunc.values()) and env.agents == []
    before = snapshot(env.sim)
    with pytest.raises(RuntimeError):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    assert_unchanged(env.sim, before)


@pytest.mark.parametrize("seed", [-1, 1.5, "3", [1, 2]])
def test_pettingzoo_rejects_invalid_seed(seed):
    env = formation_env.parallel_env(short(), controller=None)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)


def test_pettingzoo_rejects_negative_episode_seed_option():
    env = formation_env.parallel_env(short(), controller=None)
    with pytest.raises(ValueError, match="seed"):
        env.reset(options={"episode_seed": -4})


# ----------------------------------------------------------------------------- Gymnasium
def gym_env():
    env = FormationTrackingEnv(short(), controller=None)
    env.reset(seed=1)
    return env


@pytest.mark.parametrize(
    "action,match",
    [
        (np.full(F * 2, np.nan), "follower_0 must be finite"),
        (np.array(["1"] * (F * 2)), "numeric"),
        (np.array([0.1] * (F * 2), object), "numeric"),
        (np.zeros((F, 2)), "shape"),
        (np.zeros(F * 2 + 1), "shape"),
    ],
)
def test_gym_env_rejects_bad_actions(action, match):
    env = gym_env()
    env.step(np.zeros(F * 2))
    before = snapshot(env.sim)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert_unchanged(env.sim, before)


def test_gym_env_step_before_reset_and_after_done():
    env = FormationTrackingEnv(short(**{"sim.duration": 0.1}), controller=None)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(F * 2))
    env.reset(seed=0)
    env.step(np.zeros(F * 2))
    _, _, term, trunc, _ = env.step(np.zeros(F * 2))
    assert trunc and not term
    with pytest.raises(RuntimeError):
        env.step(np.zeros(F * 2))


@pytest.mark.parametrize("seed", [-1, 1.5, "a"])
def test_gym_env_rejects_invalid_seed(seed):
    import gymnasium

    env = FormationTrackingEnv(short(), controller=None)
    with pytest.raises((ValueError, gymnasium.error.Error), match="[Ss]eed"):
        env.reset(seed=seed)


def test_vector_env_rejects_nan_and_keeps_state():
    env = FormationVectorEnv(2, short(), controller=None)
    env.reset(seed=0)
    before = snapshot(env.sim)
    bad = np.zeros((2, F * 2))
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    assert_unchanged(env.sim, before)
    with pytest.raises(ValueError):
        env.reset(seed=[1, 2, 3])
    assert_unchanged(env.sim, before)


@pytest.mark.parametrize("shape", [(F * 2, 4), (4 * F * 2,)])
def test_vector_env_rejects_wrong_action_shape(shape):
    env = FormationVectorEnv(4, short(), controller=None)
    env.reset(seed=0)
    before = snapshot(env.sim)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(shape))
    assert_unchanged(env.sim, before)


@pytest.mark.filterwarnings("ignore:The `render_mode` attribute")
def test_sb3_vec_env_rejects_nan():
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    env = FormationSB3VecEnv(short(), num_envs=2, controller=None)
    env.reset()
    before = snapshot(env.sim)
    bad = np.zeros((2 * F, 2))
    bad[4, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    assert_unchanged(env.sim, before)


@pytest.mark.filterwarnings("ignore:The `render_mode` attribute")
def test_sb3_vec_env_rejects_wrong_action_shape():
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    env = FormationSB3VecEnv(short(), num_envs=2, controller=None)
    env.reset()
    before = snapshot(env.sim)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 2 * F)))
    assert_unchanged(env.sim, before)


# ----------------------------------------------------------------------------- configs
INVALID = [
    ("model.kind", "foo", "model.kind"),
    ("model.uncertainty", 1.0, "model.uncertainty"),
    ("model.robot.axle_offset", 0.0, "axle_offset"),
    ("model.robot.body_mass", -30.0, "body_mass"),
    ("disturbance.kind", "x", "disturbance.kind"),
    ("disturbance.amplitude", [1.0], "disturbance.amplitude"),
    ("disturbance.components", 0, "disturbance.components"),
    ("faults.kind", "x", "faults.kind"),
    ("faults.effectiveness_floor", 2.0, "faults.effectiveness_floor"),
    ("faults.max_duration", 1.0, "faults.max_duration"),
    ("faults.probability", -0.1, "faults.probability"),
    ("faults.max_intervals", 2.5, "faults.max_intervals"),
    ("leader.kind", "zigzag", "leader.kind"),
    ("leader.speed", -1.0, "leader.speed"),
    ("leader.turn_rate", 5.0, "leader.turn_rate"),
    ("leader.randomize", 1.0, "leader.randomize"),
    ("formation.parents", [0, 2, 1], r"formation.parents\[1\]"),
    ("formation.distance", [3.0, 3.0], "formation.distance"),
    ("obstacles.radius", 0.0, "obstacles.radius"),
    ("obstacles.on_paths", [5], "obstacles.on_paths"),
    ("obstacles.encounter_time", [5.0, 1.0], "obstacles.encounter_time"),
    ("obstacles.fixed", [{"x": 0.0, "y": 0.0, "radius": -1.0}], "radius"),
    ("sensing.comm_range", -1.0, "sensing.comm_range"),
    ("sensing.comm_range", 1.0, "sensing.comm_range"),  # below R_m
    ("sensing.collision_radius", 0.0, "sensing.collision_radius"),
    ("sensing.max_obstacles", 0, "sensing.max_obstacles"),
    ("sensing.message_loss", 1.0, "sensing.message_loss"),
    ("sensing.distance_noise", math.nan, "sensing.distance_noise"),
    ("initial.bearing_offset", 2.0, "initial.bearing_offset"),
    ("initial.distance_offset", 2.0, "initial.distance_offset"),
    ("reward.w_track", -1.0, "reward.w_track"),
    ("reward.distance_scale", 0.0, "reward.distance_scale"),
    ("sim.physics_dt", 0.1, "sim.physics_dt"),
    ("sim.physics_dt", math.inf, "sim.physics_dt"),
    ("sim.physics_dt", 1e-9, "sim.physics_dt"),  # 65 s for one env step before
    ("sim.physics_dt", 1e-300, "sim.physics_dt"),  # died in compiled code before
    ("sim.duration", 1e300, "sim.duration"),
    ("sim.controller_dt", 0.007, "sim.controller_dt"),
    ("sim.env_dt", 0.055, "sim.env_dt"),
    ("sim.duration", 0.01, "sim.duration"),
    ("action.mode", "x", "action.mode"),
    ("action.torque_limit", 0.0, "action.torque_limit"),
    ("action.residual_scale", 2.0, "action.residual_scale"),
    ("action.saturate", "yes", "action.saturate"),
    ("termination.on_collision", 1, "termination.on_collision"),
    ("formation.switch_time", 3.0, "formation.switch_distance"),
    ("sim.foo", 1, "foo"),
    ("bogus.x", 1, "bogus"),
]


@pytest.mark.parametrize("field,value,match", INVALID, ids=[f"{f}={v!r}" for f, v, _ in INVALID])
def test_invalid_config_names_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        get_preset("default", **{field: value})


@pytest.mark.parametrize(
    "field,value",
    [
        ("formation.distance", [6.0, 3.0, 3.0]),  # beyond D
        ("formation.distance", [1.0, 3.0, 3.0]),  # inside R_m
        ("formation.bearing", [2.0, 0.0, 0.0]),  # |psi_d| > pi/2
        ("formation.bearing", [0.0, -1.6, 0.0]),
    ],
)
def test_assumption_2_violations(field, value):
    with pytest.raises(ValueError, match=r"formation\.(distance|bearing)\[\d\].*Assumption 2"):
        get_preset("default", **{field: value})


def test_assumption_2_for_switched_formation():
    with pytest.raises(ValueError, match=r"formation.switch_distance\[0\]"):
        get_preset("formation-switch", **{"formation.switch_distance": [5.5, 3.0, 3.0]})
    with pytest.raises(ValueError, match=r"formation.switch_bearing\[1\]"):
        get_preset("formation-switch", **{"formation.switch_bearing": [0.0, 3.0, 0.0]})


def test_slot_spacing_below_collision_radius():
    # followers 0 and 1 both 3 m from the leader at bearings 0.2 and 0: 0.6 m apart
    with pytest.raises(ValueError, match="follower_0 and follower_1.*collision_radius"):
        get_preset(
            "default", **{"formation.bearing": [0.2, 0.0, -0.9], "formation.parents": [0, 0, 0]}
        )
    # a non-edge pair: follower 2 (behind follower 0) onto follower 1's slot
    with pytest.raises(ValueError, match="slots"):
        get_preset(
            "default",
            **{
                "formation.parents": [0, 0, 0],
                "formation.distance": [3.0, 3.0, 3.2],
                "formation.bearing": [math.pi / 4, -math.pi / 4, -0.7],
            },
        )
    # a valid, tighter wedge passes
    ok = get_preset("default", **{"formation.bearing": [0.6, -0.6, 0.0]})
    assert ok.formation.bearing[0] == 0.6


def test_fault_interval_for_missing_follower():
    with pytest.raises(ValueError, match="fault.follower"):
        get_preset(
            "default",
            faults=FaultConfig(kind="custom", intervals=(FaultInterval(5, 0, 0.0, 1.0, 0.5),)),
        )


def test_overlapping_custom_intervals_rejected_at_construction():
    with pytest.raises(ValueError, match="overlap"):
        get_preset(
            "default",
            faults=FaultConfig(
                kind="custom",
                intervals=(FaultInterval(0, 0, 1.0, 3.0, 0.5), FaultInterval(0, 0, 2.0, 4.0, 0.7)),
            ),
        )


def test_overlapping_custom_intervals_never_run():
    """Rejected at construction (the fix) or, today, at the latest by reset."""
    with pytest.raises(ValueError, match="overlap"):
        cfg = get_preset(
            "default",
            faults=FaultConfig(
                kind="custom",
                intervals=(FaultInterval(0, 0, 1.0, 3.0, 0.5), FaultInterval(0, 0, 2.0, 4.0, 0.7)),
            ),
        )
        FormationSim(cfg, controller=None).reset([0])


@pytest.mark.parametrize("how", ["dict", "dataclass"])
def test_string_number_names_field(how):
    with pytest.raises(ValueError, match="sensing.comm_range"):
        if how == "dict":
            get_preset("default", **{"sensing.comm_range": "5"})
        else:
            SensingConfig(comm_range="5")  # type: ignore[arg-type]


def test_wrongly_typed_nested_sections():
    with pytest.raises(ValueError, match="sim must be a mapping"):
        EnvConfig.from_dict({"sim": 3})
    with pytest.raises(ValueError, match="config must be a mapping"):
        EnvConfig.from_dict([1, 2])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="robot"):
        EnvConfig.from_dict({"model": {"robot": {"mass": 3.0}}})


# ----------------------------------------------------------------------------- presets/files
def test_unknown_preset_names():
    with pytest.raises(ValueError, match="default"):
        get_preset("nope")
    with pytest.raises(ValueError, match="scenario"):
        resolve("nope")
    with pytest.raises(ValueError, match="scenario"):
        formation_env.parallel_env("nope", controller=None)
    with pytest.raises(ValueError):
        resolve({"preset": "nope"})


def test_bad_config_files(tmp_path):
    txt = tmp_path / "s.txt"
    txt.write_text("sim: {}\n")
    with pytest.raises(ValueError, match=r"\.yaml"):
        load_config(txt)
    lst = tmp_path / "s.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="mapping"):
        load_config(lst)
    bad_preset = tmp_path / "p.yaml"
    bad_preset.write_text("preset: nope\n")
    with pytest.raises(ValueError, match="nope"):
        load_config(bad_preset)
    bad_field = tmp_path / "f.json"
    bad_field.write_text('{"preset": "default", "sensing": {"comm_rang": 4.0}}')
    with pytest.raises(ValueError, match="comm_rang"):
        load_config(bad_field)
    bad_value = tmp_path / "v.yaml"
    bad_value.write_text("sim: {physics_dt: 0.2}\n")
    with pytest.raises(ValueError, match="sim.physics_dt"):
        load_config(bad_value)


def test_invalid_render_mode():
    with pytest.raises(ValueError, match="render_mode"):
        formation_env.parallel_env(short(), controller=None, render_mode="ascii")
    with pytest.raises(ValueError, match="render_mode"):
        FormationTrackingEnv(short(), controller=None, render_mode="ascii")


def test_config_is_validated_once_at_construction():
    cfg = quiet()
    assert dataclasses.is_dataclass(cfg)
    with pytest.raises(ValueError):
        dataclasses.replace(cfg.sim, physics_dt=-1.0)


def test_an_env_step_is_capped_at_a_bounded_number_of_substeps():
    from formation_env.config.task import MAX_SUBSTEPS, MIN_PHYSICS_DT

    ok = get_preset(
        "default",
        **{
            "sim.physics_dt": MIN_PHYSICS_DT,
            "sim.controller_dt": 0.01,
            "sim.env_dt": MIN_PHYSICS_DT * MAX_SUBSTEPS,
        },
    )
    assert ok.sim.substeps == MAX_SUBSTEPS
    with pytest.raises(ValueError, match=f"at most {MAX_SUBSTEPS} physics sub-steps"):
        get_preset(
            "default",
            **{"sim.physics_dt": MIN_PHYSICS_DT, "sim.controller_dt": 0.01, "sim.env_dt": 0.2},
        )
