"""Configuration: the presets (formation_env/presets.py), dotted overrides, plain-data round
trips and YAML/JSON scenario files (with a ``preset:`` base). Invalid values:
test_bad_input.py."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from formation_env import get_preset, list_presets, load_config
from formation_env.config import (
    EnvConfig,
    FaultConfig,
    FaultInterval,
    Obstacle,
    RobotParams,
    SimConfig,
    from_dict,
    to_dict,
)
from formation_env.presets import resolve

REQUIRED_PRESETS = ("default", "obstacles", "faults-heavy", "large")


def test_required_presets_exist_and_are_documented():
    presets = list_presets()
    for name in REQUIRED_PRESETS:
        assert name in presets
        assert presets[name].strip()
    for name in presets:
        cfg = get_preset(name)
        assert isinstance(cfg, EnvConfig)
        assert cfg.name == name
        assert cfg.random_per_seed, f"{name} must list what is random per seed"


def test_default_preset_is_paper_like():
    cfg = get_preset("default")
    assert cfg.num_followers == 3
    assert cfg.faults.kind == "paper"
    assert cfg.disturbance.kind != "none" and max(cfg.disturbance.amplitude) > 0
    assert cfg.model.uncertainty > 0
    assert cfg.obstacles.count == 0
    assert cfg.termination.on_collision and not cfg.termination.on_disconnect
    assert not cfg.termination.on_funnel_violation
    # Assumption 2 holds for every follower
    R, D = cfg.sensing.collision_radius, cfg.sensing.comm_range
    assert all(R < d < D for d in cfg.formation.distance)
    assert all(abs(b) <= math.pi / 2 for b in cfg.formation.bearing)


def test_other_required_presets():
    obs = get_preset("obstacles")
    assert obs.obstacles.count > 0
    assert obs.faults == get_preset("default").faults
    heavy = get_preset("faults-heavy")
    assert heavy.faults.kind == "random" and heavy.obstacles.count > 0
    large = get_preset("large")
    assert large.num_followers == 16
    assert len(large.formation.distance) == 16


def test_sim_derived_counts():
    s = SimConfig(physics_dt=0.005, controller_dt=0.01, env_dt=0.05, duration=2.0)
    assert (s.substeps, s.controller_every, s.max_steps) == (10, 2, 40)
    s = SimConfig(physics_dt=0.001, controller_dt=0.001, env_dt=0.05, duration=2.01)
    assert s.substeps == 50 and s.max_steps == 41


def test_robot_derived_mass_and_inertia():
    p = RobotParams()
    assert p.total_mass == pytest.approx(32.0)
    assert p.total_inertia == pytest.approx(19.455)


def test_configs_are_frozen():
    cfg = get_preset("default")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sim.physics_dt = 0.1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.name = "x"  # type: ignore[misc]


def test_replace_with_dotted_fields():
    cfg = get_preset("default")
    new = cfg.replace(
        **{
            "sim.physics_dt": 0.001,
            "sim.controller_dt": 0.002,
            "action.mode": "torque",
            "model.robot.damping_v": 7.0,
        }
    )
    assert new.sim.physics_dt == 0.001 and new.sim.controller_dt == 0.002
    assert new.action.mode == "torque" and new.model.robot.damping_v == 7.0
    assert new.sim.env_dt == cfg.sim.env_dt and new.faults == cfg.faults
    assert cfg.sim.physics_dt == 0.005  # the original is untouched
    # whole sections as dataclasses
    new = cfg.replace(faults=FaultConfig(kind="none"))
    assert new.faults.kind == "none"
    # and it validates
    with pytest.raises(ValueError, match="sim.controller_dt"):
        cfg.replace(**{"sim.controller_dt": 0.0075})


def test_replace_dotted_list_of_dataclasses():
    cfg = get_preset("default")
    iv = FaultInterval(follower=0, wheel=1, start=1.0, end=2.0, effectiveness=0.5)
    new = cfg.replace(
        **{
            "faults.kind": "custom",
            "faults.intervals": [iv],
            "obstacles.fixed": [Obstacle(5.0, 5.0, 0.5)],
        }
    )
    assert new.faults.intervals == (iv,)
    assert new.obstacles.fixed == (Obstacle(5.0, 5.0, 0.5),)


@pytest.mark.parametrize("name", sorted(list_presets()))
def test_round_trip_through_json(name):
    cfg = get_preset(name)
    data = to_dict(cfg)
    text = json.dumps(data)  # plain, JSON-able data
    back = from_dict(json.loads(text))
    assert back == cfg
    assert to_dict(back) == data


def test_round_trip_with_custom_intervals_and_obstacles():
    cfg = get_preset(
        "default",
        faults=FaultConfig(
            kind="custom", intervals=(FaultInterval(1, 0, 0.5, 1.5, 0.3, 0.2, 0.1, 2.0),)
        ),
        **{"obstacles.fixed": [{"x": 3.0, "y": -2.0, "radius": 0.4}]},
    )
    assert isinstance(cfg.obstacles.fixed[0], Obstacle)
    back = from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    assert back.faults.intervals[0] == cfg.faults.intervals[0]
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_yaml_file_with_preset_base(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text(
        "preset: obstacles\n"
        "name: my-run\n"
        "sim: {physics_dt: 0.001, controller_dt: 0.002}\n"
        "faults: {kind: random, max_bias: 2.0}\n"
        "formation:\n  distance: [3.5, 3.5, 3.0]\n"
    )
    cfg = load_config(path)
    base = get_preset("obstacles")
    assert cfg.name == "my-run"
    assert cfg.sim.physics_dt == 0.001 and cfg.sim.controller_dt == 0.002
    assert cfg.sim.env_dt == base.sim.env_dt  # merged, not replaced
    assert cfg.faults.kind == "random" and cfg.faults.max_bias == 2.0
    assert cfg.faults.max_intervals == base.faults.max_intervals
    assert cfg.formation.distance == (3.5, 3.5, 3.0)
    assert cfg.formation.bearing == base.formation.bearing
    assert cfg.obstacles == base.obstacles
    # resolve() takes the path too
    assert resolve(str(path)) == cfg


def test_yaml_and_json_full_dump_round_trip(tmp_path):
    cfg = get_preset("formation-switch")
    y = tmp_path / "full.yml"
    y.write_text(yaml.safe_dump(to_dict(cfg)))
    assert load_config(y) == cfg
    j = tmp_path / "full.json"
    j.write_text(json.dumps(to_dict(cfg)))
    assert load_config(j) == cfg


def test_json_file_without_preset_uses_defaults(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"sensing": {"comm_range": 6.0}}))
    cfg = load_config(path)
    assert cfg.sensing.comm_range == 6.0
    assert cfg.sim == SimConfig()


def test_resolve_dict_with_preset():
    cfg = resolve({"preset": "large", "sim": {"duration": 5.0}})
    assert cfg.num_followers == 16 and cfg.sim.duration == 5.0
    assert resolve(cfg) is cfg
    assert resolve("faults-heavy") == get_preset("faults-heavy")


def test_get_preset_overrides_validate_and_do_not_leak():
    a = get_preset("default", **{"sim.duration": 2.0})
    b = get_preset("default")
    assert a.sim.duration == 2.0 and b.sim.duration == 30.0


def test_paper_faults_fit_inside_short_episode():
    cfg = get_preset("default", **{"sim.duration": 2.0})
    from formation_env.faults import paper_intervals

    assert all(iv.end <= 2.0 for iv in paper_intervals(cfg))
    assert np.isfinite([iv.start for iv in paper_intervals(cfg)]).all()
