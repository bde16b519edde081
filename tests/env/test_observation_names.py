"""``env.observation_names`` (one name per observation feature, from the layout of
formation_env.observation) on every api, and ``FormationParallelEnv.state()`` against its
``state_space``, for every option combination: neighbour slots, the action modes with
both reference commands, controller state, other slot counts."""

from __future__ import annotations

import importlib.util
import itertools

import numpy as np
import pytest
from conftest import SHORT

import formation_env
from formation_env.observation import OBS_LIMIT, observation_size
from formation_env.observation_names import (
    BASE_NAMES,
    controller_names,
    observation_names,
)

pytest.importorskip("baselines")  # the PPC: the inner loop with a controller state

F = 3
MODES = {
    "torque": {"action.mode": "torque"},
    "residual": {"action.mode": "residual"},
    "reference-offset": {"action.mode": "reference", "action.reference_command": "offset"},
    "reference-increment": {"action.mode": "reference", "action.reference_command": "increment"},
}
COMBOS = [
    (mode, nb, cs)
    for mode, nb, cs in itertools.product(MODES, (False, True), (False, True))
    if not (mode == "torque" and cs)
]  # controller state needs an inner loop


def build(mode: str, neighbors: bool, controller_state: bool, **more):
    return formation_env.make(
        "obstacles",
        controller="ppc",
        **{
            **SHORT,
            **MODES[mode],
            "observation.neighbors": neighbors,
            "observation.controller_state": controller_state,
            **more,
        },
    )


def names_index(env) -> dict[str, int]:
    names = env.observation_names
    assert len(set(names)) == len(names), "names are unique"
    return {n: i for i, n in enumerate(names)}


@pytest.mark.parametrize("mode,neighbors,controller_state", COMBOS)
def test_names_and_state_match_the_layout(mode, neighbors, controller_state):
    env = build(mode, neighbors, controller_state)
    cfg, sim = env.config, env.sim
    names = env.observation_names
    assert len(names) == sim.obs_size == observation_size(cfg, sim.controller_features)
    assert names[: len(BASE_NAMES)] == BASE_NAMES
    assert any(n.startswith("neighbor_") for n in names) == neighbors
    assert any(n.startswith("reference_offset_") for n in names) == mode.startswith("reference")
    assert any(n.startswith("reference_target_") for n in names) == (mode == "reference-increment")
    assert sum(n.startswith("controller_") for n in names) == sim.controller_features
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        state = env.state()
        assert state.shape == env.state_space.shape == (F * sim.obs_size,)
        assert state.dtype == np.float32 and env.state_space.contains(state)
        np.testing.assert_array_equal(state, np.concatenate([obs[a] for a in env.agents]))
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    check_values(env, obs)


def check_values(env, obs) -> None:
    """The features the names name hold those values (after a few steps)."""
    cfg, sim = env.config, env.sim
    st, s = sim.require_state(), sim.last_sensing
    idx = names_index(env)
    D = cfg.sensing.comm_range
    for k, agent in enumerate(env.possible_agents):
        o = obs[agent]

        def at(name, value, o=o, agent=agent):
            want = np.float32(np.clip(value, -OBS_LIMIT, OBS_LIMIT))
            np.testing.assert_allclose(
                o[idx[name]], want, rtol=1e-6, atol=1e-6, err_msg=f"{agent} {name}"
            )

        at("distance_error", s.distance[0, k] - s.desired_distance[0, k])
        at("connected", float(s.connected[0, k]))
        at("desired_distance_norm", s.desired_distance[0, k] / D)
        at("desired_bearing_norm", s.desired_bearing[0, k] / (np.pi / 2))
        at("inner_torque_left_norm", st.inner_torque[0, k, 1] / cfg.action.torque_limit)
        for j in range(cfg.sensing.max_obstacles):
            at(f"obstacle_{j}_mask", float(s.obstacle_mask[0, k, j]))
            at(f"obstacle_{j}_radius_norm", s.obstacle_radius[0, k, j] / D)
        if cfg.observation.neighbors:
            for j in range(cfg.sensing.max_neighbors):
                at(f"neighbor_{j}_mask", float(s.neighbor_mask[0, k, j]))
                mask = float(s.neighbor_mask[0, k, j])
                at(f"neighbor_{j}_cos_bearing", np.cos(s.neighbor_bearing[0, k, j]) * mask)
        if cfg.action.mode == "reference":
            scale = (cfg.action.reference_distance, cfg.action.reference_bearing)
            at("reference_offset_distance_norm", st.reference_offset[0, k, 0] / scale[0])
            at("reference_offset_bearing_norm", st.reference_offset[0, k, 1] / scale[1])
            if cfg.action.reference_command == "increment":
                at("reference_target_bearing_norm", st.reference_target[0, k, 1] / scale[1])
        if sim.controller_features:
            features = sim.controller.features()[0, k]
            for i in range(sim.controller_features):
                at(controller_names(sim.controller, sim.controller_features)[i], features[i])


@pytest.mark.parametrize(
    "more", [{"sensing.max_obstacles": 1}, {"sensing.max_obstacles": 5, "sensing.max_neighbors": 2}]
)
def test_other_slot_counts(more):
    env = build("reference-increment", True, True, **more)
    assert len(env.observation_names) == env.sim.obs_size
    assert (
        sum(n.endswith("_radius_norm") for n in env.observation_names)
        == env.config.sensing.max_obstacles
    )
    env.reset(seed=1)
    env.step({a: np.zeros(2) for a in env.agents})
    assert env.state().shape == env.state_space.shape


def test_every_api_has_the_same_names():
    kw = {
        **SHORT,
        **MODES["reference-increment"],
        "observation.neighbors": True,
        "observation.controller_state": True,
    }
    want = formation_env.make("obstacles", controller="ppc", **kw).observation_names
    assert isinstance(want, tuple) and want[-1].startswith("controller_")
    apis = ["parallel", "aec", "gymnasium", "vector"]
    if importlib.util.find_spec("stable_baselines3"):
        apis.append("sb3")
    if importlib.util.find_spec("torchrl") and importlib.util.find_spec("tensordict"):
        apis.append("torchrl")
    for api in apis:
        env = formation_env.make("obstacles", api=api, controller="ppc", **kw)
        names = env.unwrapped.observation_names if api == "gymnasium" else env.observation_names
        assert names == want, api
    # without a controller object: the generic controller names
    assert controller_names(object(), 2) == ("controller_0", "controller_1")
    named = type("Named", (), {"feature_names": ("z1", "z2")})()
    assert controller_names(named, 2) == ("controller_z1", "controller_z2")


def test_names_of_a_config_without_an_env():
    cfg = formation_env.get_preset("default")
    names = observation_names(cfg)
    assert len(names) == observation_size(cfg) == 15 + 5 * cfg.sensing.max_obstacles
    assert names[15:20] == (
        "obstacle_0_mask",
        "obstacle_0_distance_norm",
        "obstacle_0_sin_bearing",
        "obstacle_0_cos_bearing",
        "obstacle_0_radius_norm",
    )
