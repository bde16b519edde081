"""Dict observations (``observation_format="dict"``) of the PettingZoo (parallel, AEC) and
Gymnasium adapters: groups derived from the observation names for every layout option,
spaces whose bounds are the flat Box's slices, values equal to the flat observation's
slices bit for bit, and the APIs' own checkers (PettingZoo's ``parallel_api_test`` and
``api_test``, Gymnasium's ``check_env``)."""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import gymnasium
import numpy as np
import pytest
from conftest import SHORT
from gymnasium import spaces

import formation_env
from formation_env.adapters.observation_dict import dict_observation, dict_space
from formation_env.observation_names import (
    BASE_GROUPS,
    BASE_NAMES,
    group_of,
    observation_groups,
    observation_names,
)

F = 3
OPTIONS = {
    "plain": {},
    "neighbors": {"observation.neighbors": True},
    "everything": {
        "observation.neighbors": True,
        "observation.controller_state": True,
        "action.mode": "reference",
        "action.reference_command": "increment",
    },
}
GROUPS = {
    "plain": ["tracking", "own_speed", "leader", "slot", "inner_torque", "obstacles"],
    "neighbors": [
        "tracking",
        "own_speed",
        "leader",
        "slot",
        "inner_torque",
        "obstacles",
        "neighbors",
    ],
}
GROUPS["everything"] = GROUPS["neighbors"] + ["reference", "controller_state"]


def controller_for(option: str) -> Any:
    if option == "everything":
        pytest.importorskip("baselines")  # the PPC's controller state
        return "ppc"
    return None


def test_groups_cover_the_layout_in_order():
    assert sum(BASE_GROUPS.values(), ()) == BASE_NAMES
    cfg = formation_env.get_preset(
        "obstacles", **{"observation.neighbors": True, "action.mode": "reference"}
    )
    names = observation_names(cfg)
    groups = observation_groups(names)
    assert list(groups) == [
        "tracking",
        "own_speed",
        "leader",
        "slot",
        "inner_torque",
        "obstacles",
        "neighbors",
        "reference",
    ]
    covered = [n for s in groups.values() for n in names[s]]
    assert tuple(covered) == names  # consecutive, in order, every feature once
    assert all(group_of(n) == g for g, s in groups.items() for n in names[s])
    assert names[groups["leader"]] == ("leader_v", "leader_omega", "connected")
    with pytest.raises(ValueError, match="not an observation feature name"):
        group_of("nonsense")
    with pytest.raises(AssertionError, match="not one consecutive run"):
        observation_groups(("distance_error", "v", "sin_bearing_error"))


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_parallel_dict_observations_equal_the_flat_slices(option):
    kw = {"controller": controller_for(option), **SHORT, **OPTIONS[option]}
    flat = formation_env.make("obstacles", api="parallel", **kw)
    dct = formation_env.make("obstacles", api="parallel", observation_format="dict", **kw)
    groups = dct.observation_groups
    assert list(groups) == GROUPS[option] and groups == flat.observation_groups
    box = flat.observation_space("follower_0")
    space = dct.observation_space("follower_0")
    assert isinstance(space, spaces.Dict) and list(space.spaces) == GROUPS[option]
    for name, s in groups.items():
        sub = space[name]
        assert isinstance(sub, spaces.Box) and sub.dtype == np.float32
        np.testing.assert_array_equal(sub.low, box.low[s])
        np.testing.assert_array_equal(sub.high, box.high[s])
    rng = np.random.default_rng(0)
    o1, _ = flat.reset(seed=4)
    o2, _ = dct.reset(seed=4)
    for step in range(45):  # past the end of a 40-step episode
        for agent in flat.agents:
            assert space.contains(o2[agent])
            for name, s in groups.items():
                v = o2[agent][name]
                assert v.dtype == np.float32 and v.flags.c_contiguous
                np.testing.assert_array_equal(v, o1[agent][s], err_msg=f"{agent} {name} {step}")
            # layout order: Gymnasium's flatten gives back the flat observation
            np.testing.assert_array_equal(spaces.flatten(space, o2[agent]), o1[agent])
        np.testing.assert_array_equal(dct.state(), flat.state())
        if not flat.agents:
            o1, _ = flat.reset(seed=5)
            o2, _ = dct.reset(seed=5)
            continue
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in flat.agents}
        o1, r1, *_ = flat.step(act)
        o2, r2, *_ = dct.step(act)
        assert r1 == r2


@pytest.mark.parametrize("option", ["plain", "everything"])
def test_gymnasium_dict_observations_equal_the_flat_slices(option):
    kw = {"controller": controller_for(option), **SHORT, **OPTIONS[option]}
    flat = formation_env.make("obstacles", api="gymnasium", **kw)
    dct = formation_env.make("obstacles", api="gymnasium", observation_format="dict", **kw)
    groups = dct.unwrapped.observation_groups
    n = dct.unwrapped.sim.obs_size
    space = dct.observation_space
    assert isinstance(space, spaces.Dict) and list(space.spaces) == GROUPS[option]
    box = flat.observation_space
    for name, s in groups.items():
        assert space[name].shape == (F, s.stop - s.start)
        np.testing.assert_array_equal(space[name].low, box.low.reshape(F, n)[:, s])
        np.testing.assert_array_equal(space[name].high, box.high.reshape(F, n)[:, s])
    rng = np.random.default_rng(1)
    o1, _ = flat.reset(seed=2)
    o2, _ = dct.reset(seed=2)
    for step in range(12):
        assert space.contains(o2)
        per = o1.reshape(F, n)
        for name, s in groups.items():
            np.testing.assert_array_equal(o2[name], per[:, s], err_msg=f"{name} {step}")
        act = rng.uniform(-1, 1, 2 * F).astype(np.float32)
        o1, r1, t1, tr1, _ = flat.step(act)
        o2, r2, t2, tr2, _ = dct.step(act)
        assert (r1, t1, tr1) == (r2, t2, tr2)


def test_gymnasium_check_env_passes_for_the_dict_variant():
    from gymnasium.utils.env_checker import check_env

    env = formation_env.make(
        "obstacles", api="gymnasium", controller=None, observation_format="dict", **SHORT
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=1)  # the wrapped env, its passive checker, to the end
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(env.action_space.sample())
            done = term or trunc
    assert env.observation_space.contains(obs)
    direct = gymnasium.make(
        "formation_env:FormationTracking-v0", controller=None, observation_format="dict", **SHORT
    )
    assert direct.observation_space == env.observation_space


@pytest.mark.parametrize("scenario", ["default", "obstacles"])
def test_pettingzoo_parallel_api_test_passes_for_the_dict_variant(scenario):
    from pettingzoo.test import parallel_api_test

    env = formation_env.make(
        scenario, api="parallel", controller=None, observation_format="dict", **SHORT
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=60)


def test_pettingzoo_aec_api_test_passes_for_the_dict_variant():
    from pettingzoo.test import api_test

    env = formation_env.make(
        "obstacles", api="aec", controller=None, observation_format="dict", **SHORT
    )
    assert list(env.unwrapped.observation_groups) == GROUPS["plain"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # pettingzoo 1.27's api_test warns for any observation (space) that is not an array
        # or a Box/Discrete, a dict observation included (1.28 checks the dict's leaves)
        warnings.filterwarnings("ignore", message="Observation is not a NumPy array")
        warnings.filterwarnings("ignore", message="Observation space for each agent probably")
        api_test(env, num_cycles=60)


def test_helpers_cut_any_leading_shape():
    groups = {"a": slice(0, 2), "b": slice(2, 5)}
    bound = np.arange(10, dtype=np.float32).reshape(2, 5)
    box = spaces.Box(-bound, bound + 1, dtype=np.float32)
    space = dict_space(box, groups)
    assert list(space.spaces) == ["a", "b"] and space["b"].shape == (2, 3)
    np.testing.assert_array_equal(space["b"].low, box.low[:, 2:5])
    obs = np.arange(10, dtype=np.float32).reshape(2, 5)
    out = dict_observation(obs, groups)
    np.testing.assert_array_equal(out["b"], obs[:, 2:5])
    assert not np.shares_memory(out["b"], obs)


@pytest.mark.parametrize(
    "api,option", list(itertools.product(["parallel", "gymnasium"], ["flat", "dict"]))
)
def test_flat_stays_the_default_and_the_attribute_says_which(api, option):
    env = formation_env.make("default", api=api, controller=None, observation_format=option)
    base = env.unwrapped if api == "gymnasium" else env
    assert base.observation_format == option
    obs, _ = env.reset(seed=0)
    one = obs if api == "gymnasium" else obs["follower_0"]
    assert isinstance(one, dict) == (option == "dict")
    if option == "flat":
        assert isinstance(
            env.observation_space if api == "gymnasium" else env.observation_space("follower_0"),
            spaces.Box,
        )
