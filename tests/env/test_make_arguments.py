"""``formation_env.make`` checks its own arguments the same way for every ``api``
(formation_env.adapters.common.check_make_arguments) and the overrides' types before
their ranges (formation_env.adapters.field_types): one table, every case on every api."""

from __future__ import annotations

import importlib.util
from typing import Any

import pytest
from conftest import SHORT

import formation_env
from formation_env.adapters.field_types import FieldTypeError, check_field_types
from formation_env.entry import APIS


def available(api: str) -> bool:
    need = {"sb3": ("stable_baselines3",), "torchrl": ("torchrl", "tensordict")}.get(api, ())
    return all(importlib.util.find_spec(m) is not None for m in need)


# case -> (make's keyword arguments, a regular expression the message must match)
CASES: dict[str, tuple[dict[str, Any], str]] = {
    "num_envs=0": ({"num_envs": 0}, r"^num_envs must be an integer >= 1; got 0$"),
    "num_envs=-3": ({"num_envs": -3}, r"^num_envs must be an integer >= 1; got -3$"),
    "num_envs=2.5": ({"num_envs": 2.5}, r"^num_envs must be an integer >= 1; got 2\.5$"),
    "num_envs='4'": ({"num_envs": "4"}, r"^num_envs must be an integer >= 1; got '4'$"),
    "num_envs=True": ({"num_envs": True}, r"^num_envs must be an integer >= 1; got True$"),
    "seed='7'": ({"seed": "7"}, r"^seed must be .*; got '7'$"),
    "seed=1.7": ({"seed": 1.7}, r"^seed must be .*; got 1\.7$"),
    "seed=-1": ({"seed": -1}, r"^seed must be an integer in \[0, 2\*\*63 - 1\]; got -1$"),
    "seed='abc'": ({"seed": "abc"}, r"^seed must be .*; got 'abc'$"),
    "seed=True": ({"seed": True}, r"^seed must be .*; got True$"),
    "seed=2**63": ({"seed": 2**63}, r"^seed must be an integer in \[0, 2\*\*63 - 1\]"),
    "sim.duration='ten'": ({"sim.duration": "ten"}, r"^sim\.duration must be a number; got 'ten'$"),
    "sim.duration=None": ({"sim.duration": None}, r"^sim\.duration must be a number; got None$"),
    "sim.duration=True": ({"sim.duration": True}, r"^sim\.duration must be a number; got True$"),
    "sim={'duration': '10'}": (
        {"sim": {"duration": "10"}},
        r"^sim\.duration must be a number; got '10'$",
    ),
    "sensing.max_obstacles='3'": (
        {"sensing.max_obstacles": "3"},
        r"^sensing\.max_obstacles must be an integer; got '3'$",
    ),
    "formation.distance=[3, 'x', 3]": (
        {"formation.distance": [3.0, "x", 3.0]},
        r"^formation\.distance\[1\] must be a number; got 'x'$",
    ),
    "model.robot.body_mass='heavy'": (
        {"model.robot": {"body_mass": "heavy"}},
        r"^model\.robot\.body_mass must be a number; got 'heavy'$",
    ),
    "episode_statistics='yes'": (
        {"episode_statistics": "yes"},
        r"^episode_statistics must be a bool; got 'yes'$",
    ),
    "max_episode_steps=-1": (
        {"max_episode_steps": -1},
        r"^max_episode_steps must be an integer >= 1 \(env steps\) or "
        r"None; got -1$",
    ),
    "max_episode_steps=0": ({"max_episode_steps": 0}, r"^max_episode_steps must be .*; got 0$"),
    "max_episode_steps=2.5": (
        {"max_episode_steps": 2.5},
        r"^max_episode_steps must be .*; got 2\.5$",
    ),
    "max_cycles=-1": ({"max_cycles": -1}, r"^max_cycles must be an integer >= 1 .*; got -1$"),
}


@pytest.mark.parametrize("api", APIS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_every_api_rejects_bad_arguments_with_one_message(api, case):
    if not available(api):
        pytest.skip(f"api={api!r} needs its extra")
    kwargs, message = CASES[case]
    with pytest.raises(ValueError, match=message) as info:
        formation_env.make("default", api=api, controller=None, **kwargs)
    assert "invalid literal" not in str(info.value)
    assert "batch_size" not in str(info.value)
    if case.startswith(("sim", "sensing", "formation", "model")):
        assert isinstance(info.value, TypeError), "a type error (also a ValueError)"


@pytest.mark.parametrize("api", ["parallel", "aec", "gymnasium"])
def test_one_environment_apis_take_num_envs_1_only(api):
    assert formation_env.make("default", api=api, num_envs=1, controller=None, **SHORT)
    with pytest.raises(ValueError, match=r"^num_envs must be 1 or None with api="):
        formation_env.make("default", api=api, num_envs=4, controller=None)


@pytest.mark.parametrize("api", ["parallel", "aec", "gymnasium", "vector"])
def test_a_valid_seed_is_refused_where_reset_takes_it(api):
    with pytest.raises(ValueError, match=r"^seed applies to api='sb3' and api='torchrl'"):
        formation_env.make("default", api=api, seed=7, controller=None)


def test_sb3_seed_checked_at_construction_and_in_seed():
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    for bad in ("7", 1.7, -1, "abc", True, None):
        with pytest.raises(ValueError, match="seed must be an integer"):
            FormationSB3VecEnv("default", num_envs=1, controller=None, seed=bad)
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1; got 0"):
        FormationSB3VecEnv("default", num_envs=0, controller=None)
    env = FormationSB3VecEnv("default", num_envs=2, controller=None, seed=5, **SHORT)
    with pytest.raises(ValueError, match="seed must be an integer"):
        env.seed(-1)
    env.seed(9)
    env.reset()
    assert env.sim.state.episode.seeds.tolist() == [9, 10]


def test_valid_values_still_pass_the_type_check():
    """Numbers of every kind, None where the field allows it, whole sections and scenario
    dicts go through to the config's own checks unchanged."""
    import numpy as np

    check_field_types(
        {
            "sim.duration": np.float32(3.0),
            "sim.env_dt": 0.1,
            "sensing.max_obstacles": 4,
            "formation.switch_time": None,
            "formation.distance": (3.0, np.int64(3), 3),
            "name": "x",
            "preset": "obstacles",
            "action.reference_start": [[0.1, 0.0]] * 3,
        }
    )
    env = formation_env.make({"preset": "default", "sim": {"duration": 2}}, controller=None)
    assert env.config.sim.duration == 2.0
    with pytest.raises(FieldTypeError, match=r"^sim\.duration must be a number; got 'x'$"):
        formation_env.make({"preset": "default", "sim": {"duration": "x"}})
    # a range error is still the config's, naming the range
    with pytest.raises(ValueError, match=r"sim\.duration must be in \["):
        formation_env.make("default", **{"sim.duration": 1e9})


def test_adapter_constructors_check_override_types_too():
    from formation_env.adapters.gymnasium_env import FormationTrackingEnv, FormationVectorEnv

    for build in (
        lambda: formation_env.parallel_env("default", **{"sim.duration": "ten"}),
        lambda: FormationTrackingEnv("default", **{"sim.duration": "ten"}),
        lambda: FormationVectorEnv(2, "default", **{"sim.duration": "ten"}),
    ):
        with pytest.raises(FieldTypeError, match=r"^sim\.duration must be a number"):
            build()


def test_sb3_takes_render_mode_but_no_step_limit_or_info_level():
    pytest.importorskip("stable_baselines3")
    env = formation_env.make(
        "default", api="sb3", num_envs=1, controller=None, render_mode="rgb_array"
    )
    assert env.render_mode == "rgb_array"
    for kw in ({"max_episode_steps": 5}, {"max_cycles": 5}, {"info_level": "minimal"}):
        with pytest.raises(ValueError, match="api='sb3' takes no episode step limit"):
            formation_env.make("default", api="sb3", controller=None, **kw)
    with pytest.raises(ValueError, match="render_mode must be one of"):
        formation_env.make("default", api="sb3", controller=None, render_mode="human")


# the options of one api or a few: each value checked on every api, then whether the api
# takes it (one line naming the argument and the allowed values or apis)
OPTION_CASES: dict[str, tuple[dict[str, Any], str]] = {
    "autoreset_mode='Disabled'": (
        {"autoreset_mode": "Disabled"},
        r"^autoreset_mode must be one of \('NextStep', 'SameStep'\) \(gymnasium\.vector\."
        r"AutoresetMode\.NEXT_STEP or SAME_STEP\); got 'Disabled'$",
    ),
    "autoreset_mode=3": ({"autoreset_mode": 3}, r"^autoreset_mode must be one of .*; got 3$"),
    "observation_format='tuple'": (
        {"observation_format": "tuple"},
        r"^observation_format must be one of \('flat', 'dict'\); got 'tuple'$",
    ),
    "observation_format=None": (
        {"observation_format": None},
        r"^observation_format must be one of .*; got None$",
    ),
    "agent_infos='no'": ({"agent_infos": "no"}, r"^agent_infos must be a bool; got 'no'$"),
}


@pytest.mark.parametrize("api", APIS)
@pytest.mark.parametrize("case", sorted(OPTION_CASES))
def test_every_api_rejects_bad_option_values_with_one_message(api, case):
    if not available(api):
        pytest.skip(f"api={api!r} needs its extra")
    kwargs, message = OPTION_CASES[case]
    with pytest.raises(ValueError, match=message):
        formation_env.make("default", api=api, controller=None, **kwargs)


@pytest.mark.parametrize("api", [a for a in APIS if a != "vector"])
def test_vector_options_are_refused_by_the_other_apis(api):
    if not available(api):
        pytest.skip(f"api={api!r} needs its extra")
    with pytest.raises(
        ValueError,
        match=rf"^autoreset_mode applies to api='vector'; got "
        rf"autoreset_mode='SameStep' with api='{api}'$",
    ):
        formation_env.make("default", api=api, controller=None, autoreset_mode="SameStep")
    with pytest.raises(
        ValueError,
        match=rf"^agent_infos=False applies to api='vector'; "
        rf"got api='{api}'$",
    ):
        formation_env.make("default", api=api, controller=None, agent_infos=False)
    # the default values are every api's
    formation_env.make("default", api=api, controller=None, agent_infos=True, **SHORT)


@pytest.mark.parametrize("api", ["vector", "sb3", "torchrl"])
def test_dict_observations_are_refused_by_the_batched_apis(api):
    if not available(api):
        pytest.skip(f"api={api!r} needs its extra")
    with pytest.raises(
        ValueError,
        match=rf"^observation_format='dict' applies to api="
        rf"'parallel', 'aec' or 'gymnasium'; got "
        rf"api='{api}'$",
    ):
        formation_env.make("default", api=api, controller=None, observation_format="dict")
    formation_env.make("default", api=api, controller=None, observation_format="flat", **SHORT)
