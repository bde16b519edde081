"""The infos contract of docs/infos.md: numbers only, the same keys with the same types and
shapes at reset and at every step (PettingZoo parallel and AEC, Gymnasium), both info
levels; divergence visible (flag and cost); the episode length in steps; reset seeds and
options; render_mode="human" without a display; formation_env.make for every API."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from conftest import SHORT, TestController, assert_unchanged, quiet, snapshot

import formation_env
from formation_env.adapters.info import INFO_KEYS, MINIMAL_KEYS, SCALAR_KEYS, VECTOR_KEYS

F = 3
DOC = "docs/infos.md"


def signature(info: dict[str, Any]) -> dict[str, Any]:
    """key -> Python type for numbers, (dtype, shape) for arrays; anything else fails."""
    out: dict[str, Any] = {}
    for key, val in info.items():
        if isinstance(val, np.ndarray):
            assert val.dtype == np.float64, f"{key}: {val.dtype}"
            out[key] = (str(val.dtype), val.shape)
        else:
            assert type(val) in (int, float, bool), f"{key}: {type(val).__name__} is not a number"
            out[key] = type(val)
    return out


EXPECTED = {
    **{k: t for k, t in SCALAR_KEYS.items()},
    **{k: ("float64", (n,)) for k, n in VECTOR_KEYS.items()},
}


class Exploding(TestController):
    """A controller whose torques blow the plant up after a few ticks."""

    def step(self, sensing: Any, dt: float) -> np.ndarray:
        return super().step(sensing, dt) * 1e200


@pytest.mark.parametrize("stats", [True, False])
@pytest.mark.parametrize("level", ["full", "minimal"])
@pytest.mark.parametrize(
    "scenario,overrides",
    [("faults-heavy", {}), ("obstacles", {"action.mode": "torque"}), ("default", {})],
)
def test_parallel_infos_same_keys_and_types_at_reset_and_every_step(
    level, scenario, overrides, stats
):
    """The reset's keys at every step; at an episode's last step also ``"episode"`` (the
    episode statistics), unless ``episode_statistics=False``."""
    env = formation_env.parallel_env(
        scenario,
        controller=TestController(),
        info_level=level,
        episode_statistics=stats,
        **{**SHORT, "sim.duration": 1.0, **overrides},
    )
    keys = INFO_KEYS if level == "full" else MINIMAL_KEYS
    want = {k: EXPECTED[k] for k in keys}
    rng = np.random.default_rng(0)
    steps = 0
    for episode in range(2):
        _, infos = env.reset(seed=episode)
        assert list(infos) == env.possible_agents
        for info in infos.values():
            assert list(info) == list(keys)
            assert signature(info) == want
        while env.agents:
            _, _, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
            steps += 1
            last = not env.agents
            for info in infos.values():
                if last and stats:
                    episode_stats = info.pop("episode")
                    assert set(episode_stats) == {"r", "l"}
                    assert type(episode_stats["r"]) is float and episode_stats["l"] == 20
                assert list(info) == list(keys) and signature(info) == want
    assert steps == 40


def test_leader_is_a_robot_index_and_names_are_in_metadata():
    env = formation_env.parallel_env("large", controller=None, **SHORT)
    _, infos = env.reset(seed=0)
    names = env.metadata["robot_names"]
    assert names[0] == "leader" and len(names) == env.config.num_followers + 1
    for k, a in enumerate(env.possible_agents):
        assert infos[a]["leader"] == env.config.formation.parents[k]
        assert names[infos[a]["leader"]] in ("leader", *env.possible_agents[:k])


def test_aec_infos_and_gymnasium_infos_keep_their_keys():
    aec = formation_env.env("default", controller=None, **SHORT)
    aec.reset(seed=0)
    first = {a: signature(aec.infos[a]) for a in aec.agents}
    for agent in aec.agent_iter(max_iter=3 * 12):
        _, _, term, trunc, info = aec.last()
        assert signature(info) == first[agent]
        aec.step(None if term or trunc else np.zeros(2))
    g = gymnasium.make("formation_env:FormationTracking-v0", controller=None, **SHORT)
    _, info0 = g.reset(seed=0)
    _, _, _, _, info1 = g.step(np.zeros(F * 2))
    for info in (info0, info1):
        assert list(info) == [
            "agents",
            "cost",
            "algebraic_connectivity",
            "diverged",
            "episode_seed",
        ]
        assert type(info["cost"]) is float and type(info["episode_seed"]) is int
        assert signature(info["agents"]["follower_1"]) == EXPECTED
    assert info0["cost"] == 0.0 and info0["episode_seed"] == info1["episode_seed"] == 0


def test_divergence_is_flagged_costed_and_terminates():
    env = formation_env.parallel_env(quiet(), controller=Exploding(), **{"sim.duration": 1.0})
    env.reset(seed=0)
    for _ in range(20):
        _, _, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
        if any(term.values()):
            break
    assert all(term.values()) and not any(trunc.values())
    assert all(i["diverged"] for i in infos.values())
    assert all(i["cost"] >= 1.0 for i in infos.values())
    assert all(np.isfinite(i["pose"]).all() for i in infos.values())  # the last finite state


def test_printed_ppc_divergence_is_visible():
    pytest.importorskip("baselines")
    env = formation_env.parallel_env("default", controller="ppc-printed")
    env.reset(seed=0)
    for _ in range(50):
        _, _, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
        if any(term.values()):
            break
    assert all(term.values()) and infos["follower_0"]["diverged"]
    assert infos["follower_0"]["cost"] >= 1.0


# ----------------------------------------------------------------------------- step limit
@pytest.mark.parametrize("limit,duration,expected", [(4, 2.0, 4), (60, 2.0, 40), (40, 2.0, 40)])
def test_max_cycles_beside_duration(limit, duration, expected):
    env = formation_env.parallel_env(
        quiet(), controller=None, max_cycles=limit, **{"sim.duration": duration}
    )
    env.reset(seed=0)
    n = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
        n += 1
    assert n == expected and all(trunc.values()) and not any(term.values())


def test_max_episode_steps_in_gymnasium_make_and_direct():
    for env in (
        gymnasium.make(
            "formation_env:FormationTracking-v0",
            controller=None,
            max_episode_steps=5,
            scenario=quiet(),
        ),
        formation_env.make(quiet(), api="gymnasium", controller=None, max_episode_steps=5),
    ):
        assert env.spec.max_episode_steps == 5
        env.reset(seed=0)
        flags = [env.step(np.zeros(F * 2))[3] for _ in range(5)]
        assert flags == [False] * 4 + [True]
    direct = formation_env.adapters.gymnasium_env.FormationTrackingEnv(
        quiet(), controller=None, max_episode_steps=3
    )
    direct.reset(seed=0)
    assert [direct.step(np.zeros(F * 2))[3] for _ in range(3)] == [False, False, True]


@pytest.mark.parametrize("bad", [0, -3, 2.5, "10", True])
def test_bad_step_limits_are_rejected(bad):
    with pytest.raises(ValueError, match="max_cycles"):
        formation_env.parallel_env(quiet(), controller=None, max_cycles=bad)
    with pytest.raises(ValueError, match="max_episode_steps"):
        formation_env.adapters.gymnasium_env.FormationVectorEnv(
            2, quiet(), controller=None, max_episode_steps=bad
        )


# ----------------------------------------------------------------------------- reset input
@pytest.mark.parametrize("api", ["parallel", "gymnasium"])
def test_float_episode_seeds_and_non_dict_options_are_rejected(api):
    env = formation_env.make(quiet(), api=api, controller=None)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    before = snapshot(sim)
    for opts, match in (
        ({"episode_seed": 2.5}, "episode_seed"),
        ({"episode_seed": -1}, "episode_seed"),
        ({"episode_seed": "3"}, "episode_seed"),
        ([("episode_seed", 3)], "options"),
        ("seed=3", "options"),
    ):
        with pytest.raises(ValueError, match=match):
            env.reset(options=opts)
        assert_unchanged(sim, before)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=2.0)
    _, info = env.reset(options={"episode_seed": 9, "other": 1})  # other keys: ignored
    assert int(sim.state.episode.seeds[0]) == 9


def test_render_mode_human_without_a_display_says_so(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    for build in (
        lambda: formation_env.parallel_env(quiet(), render_mode="human"),
        lambda: formation_env.adapters.gymnasium_env.FormationTrackingEnv(
            quiet(), render_mode="human"
        ),
    ):
        with pytest.raises(ValueError, match="display"):
            build()
    env = formation_env.parallel_env(quiet(), controller=None)
    assert env.metadata["render_modes"] == ["rgb_array"]


# ----------------------------------------------------------------------------- AEC actions
def test_aec_rejects_a_bad_action_at_the_agent_that_gives_it():
    aec = formation_env.env(quiet(), controller=None)
    aec.reset(seed=0)
    aec.step(np.zeros(2))  # follower_0
    assert aec.agent_selection == "follower_1"
    before = snapshot(aec.unwrapped.sim)
    for bad in (np.array([np.nan, 0.0]), ["a", "b"], None, np.zeros(3)):
        with pytest.raises(ValueError, match="follower_1"):
            aec.step(bad)
        assert aec.agent_selection == "follower_1"
    assert_unchanged(aec.unwrapped.sim, before)
    aec.step(np.array([5.0, -5.0]))  # clipped
    aec.step(np.zeros(2))  # the last agent: the parallel step runs
    assert aec.unwrapped.sim.state.steps[0] == 1
    act = aec.unwrapped.config.action  # residual mode, zero inner loop: tau = s tau_max a
    np.testing.assert_array_equal(
        aec.unwrapped.sim.state.commanded_torque[0, 1],
        np.array([1.0, -1.0]) * act.residual_scale * act.torque_limit,
    )


# ----------------------------------------------------------------------------- make
def test_make_builds_every_api():
    from pettingzoo import AECEnv, ParallelEnv

    kw = {"controller": None, **SHORT}
    assert isinstance(formation_env.make("default", **kw), ParallelEnv)
    assert isinstance(formation_env.make("default", api="aec", **kw), AECEnv)
    g = formation_env.make("obstacles", api="gymnasium", **kw)
    assert g.spec.id == "FormationTracking-v0" and g.unwrapped.config.name == "obstacles"
    v = formation_env.make("default", api="vector", num_envs=3, **kw)
    assert v.num_envs == 3 and v.metadata["autoreset_mode"].name == "NEXT_STEP"
    p = formation_env.make("default", sim={"duration": 3.0}, controller=None)
    assert p.config.sim.duration == 3.0
    with pytest.raises(ValueError, match="api"):
        formation_env.make("default", api="rllib")
    with pytest.raises(ValueError, match="num_envs"):
        formation_env.make("default", api="parallel", num_envs=4)
    with pytest.raises(ValueError, match="scenario"):
        formation_env.make("no-such-preset")


def test_make_from_a_config_file(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("preset: obstacles\nsim: {physics_dt: 1e-3, duration: 1.0}\n")
    env = formation_env.make(str(path), api="parallel", controller=None)
    assert env.config.sim.physics_dt == 0.001 and env.config.name == "obstacles"


def test_make_sb3():
    pytest.importorskip("stable_baselines3")
    venv = formation_env.make("default", api="sb3", num_envs=2, controller=None, seed=5, **SHORT)
    assert venv.num_envs == 2 * F
    assert venv.reset().shape == (2 * F, venv.observation_space.shape[0])


# ----------------------------------------------------------------------------- obstacles
def test_a_fixed_obstacle_on_a_start_slot_is_an_error_everywhere():
    from formation_env.formation import nominal_slots

    cfg = quiet(**{"initial.distance_offset": 0.0})
    slot = nominal_slots(cfg.formation, cfg.model.robot.axle_offset)[2]
    cfg = cfg.replace(
        **{
            "obstacles.fixed": [
                {"x": 40.0, "y": 0.0, "radius": 0.5},
                {"x": float(slot[0]), "y": float(slot[1]), "radius": 0.3},
            ]
        }
    )
    for api in ("parallel", "gymnasium", "vector"):
        env = formation_env.make(cfg, api=api, controller=None)
        with pytest.raises(
            ValueError,
            match=r"obstacle 1 .* of follower 1 in every one of "
            r"\d+ draws \(episode seed 4\)",
        ):
            env.reset(seed=4)
    from formation_env.core import FormationSim

    sim = FormationSim(cfg, controller=None)
    with pytest.raises(ValueError, match="obstacle 1"):
        sim.reset([4])


def test_random_obstacles_never_start_in_collision():
    """Obstacles drawn per seed are redrawn (from their own stream) when one would start
    within R_m of a follower; the other draws of the episode are untouched."""
    from formation_env.scenario import sample_episode, start_clearance

    cfg = formation_env.get_preset("obstacle-behind")
    for seed in range(1_000_000, 1_000_400):
        ep = sample_episode(cfg, seed)
        assert start_clearance(cfg, ep["obstacles"], ep["followers"]).min() >= 0.0
        free = sample_episode(cfg.replace(**{"obstacles.on_paths": []}), seed)
        np.testing.assert_array_equal(ep["followers"], free["followers"])
        np.testing.assert_array_equal(ep["faults"]["start"], free["faults"]["start"])
