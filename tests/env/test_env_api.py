"""Conformance of the adapters: PettingZoo (parallel and AEC), Gymnasium (single and
vector, registered id), Stable-Baselines3 (env checker and the batched VecEnv), rendering,
and the info keys of docs/infos.md."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from conftest import SHORT, quiet, short, state_arrays

import formation_env
from formation_env.adapters.gymnasium_env import FormationTrackingEnv
from formation_env.core import FormationSim
from formation_env.geometry import distance_bearing, wrap_angle

ENV_ID = "formation_env:FormationTracking-v0"
F = 3
INFO_KEYS = {
    "pose",
    "velocity",
    "leader",
    "leader_pose",
    "distance",
    "bearing",
    "distance_error",
    "bearing_error",
    "connected",
    "collision",
    "obstacle_clearance",
    "fault_active",
    "fault_effectiveness",
    "fault_bias",
    "cost",
    "algebraic_connectivity",
}


def par_env(scenario="default", **kw):
    kw.setdefault("controller", None)
    return formation_env.parallel_env(scenario, **{**SHORT, **kw})


# ----------------------------------------------------------------------------- PettingZoo
@pytest.mark.parametrize("scenario", ["default", "obstacles"])
def test_pettingzoo_parallel_api(scenario):
    from pettingzoo.test import parallel_api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(par_env(scenario), num_cycles=60)


def test_pettingzoo_parallel_seed_test():
    from pettingzoo.test import parallel_seed_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: par_env("faults-heavy"), num_cycles=20)


def test_pettingzoo_aec_api():
    from pettingzoo.test import api_test

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = formation_env.env("default", controller=None, **SHORT)
        api_test(env, num_cycles=60)


def test_pettingzoo_spaces_and_state():
    env = par_env()
    obs, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents == [f"follower_{k}" for k in range(F)]
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert env.action_space(a).shape == (2,)
        assert env.action_space(a).low.tolist() == [-1, -1]
    assert env.state().shape == env.state_space.shape
    assert env.state_space.contains(env.state())
    np.testing.assert_array_equal(env.state(), np.concatenate([obs[a] for a in env.agents]))
    assert infos["follower_2"]["leader"] == 1  # robot index: follower_0
    assert infos["follower_0"]["leader"] == 0  # the root leader
    assert env.metadata["robot_names"] == ["leader", "follower_0", "follower_1", "follower_2"]


def test_step_info_keys_and_values():
    env = par_env("obstacles", **{"faults.kind": "random"})
    env.reset(seed=2)
    for _ in range(3):
        obs, rew, term, trunc, infos = env.step({a: np.full(2, 0.1) for a in env.agents})
    poses, vel = env.sim.robot_arrays()
    for k, a in enumerate(env.agents):
        info = infos[a]
        assert INFO_KEYS <= set(info), INFO_KEYS - set(info)
        assert np.asarray(info["fault_effectiveness"]).shape == (2,)
        assert np.asarray(info["fault_bias"]).shape == (2,)
        assert isinstance(info["connected"], bool) and isinstance(info["collision"], bool)
        assert isinstance(info["cost"], float) and isinstance(rew[a], float)
        np.testing.assert_allclose(info["pose"][:2], poses[0, k + 1, :2])
        assert info["pose"][2] == pytest.approx(wrap_angle(poses[0, k + 1, 2]))
        np.testing.assert_array_equal(info["velocity"], vel[0, k + 1])
        p = env.sim.parents[k]
        np.testing.assert_allclose(info["leader_pose"][:2], poses[0, p, :2])
        d, b = distance_bearing(poses[0, p], poses[0, k + 1], 0.3)
        assert info["distance"] == pytest.approx(d) and info["bearing"] == pytest.approx(b)
        dd = env.config.formation.distance[k]
        assert info["distance_error"] == pytest.approx(d - dd)
        assert info["bearing_error"] == pytest.approx(
            wrap_angle(b - env.config.formation.bearing[k])
        )
    assert "pose" in env.reset(seed=2)[1]["follower_0"]


def test_reset_info_reports_true_geometry():
    env = par_env(**{"sensing.distance_noise": 0.1, "sensing.bearing_noise": 0.05})
    _, infos = env.reset(seed=0)
    poses, _ = env.sim.robot_arrays()
    d, b = distance_bearing(poses[0, env.sim.parents], poses[0, 1:], 0.3)
    for k, a in enumerate(env.agents):
        assert infos[a]["distance"] == pytest.approx(d[k], abs=1e-12)
        assert infos[a]["bearing"] == pytest.approx(b[k], abs=1e-12)


def test_pettingzoo_runs_with_ppc_inner_loop():
    pytest.importorskip("baselines")  # the reference controllers, registered by name
    env = formation_env.parallel_env("default", controller="ppc", **SHORT)
    env.reset(seed=0)
    for _ in range(5):
        obs, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(np.isfinite(o).all() for o in obs.values())
    assert any(np.abs(i["inner_torque"]).max() > 0 for i in infos.values())


# ----------------------------------------------------------------------------- Gymnasium
def test_gym_make_without_prior_import():
    code = (
        "import sys, warnings\n"
        "warnings.simplefilter('error')\n"
        "import gymnasium\n"
        "assert 'formation_env' not in sys.modules\n"
        f"env = gymnasium.make({ENV_ID!r}, controller=None, **{{'sim.duration': 1.0}})\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "check_env(env.unwrapped)\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.observation_space.contains(obs)\n"
        "print('ok', obs.shape)\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/"
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("ok")


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ENV_ID, controller=None, **SHORT)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        # the wrapped env with its passive checker, stepped to the end of an episode
        obs, info = env.reset(seed=1)
        done = False
        n = 0
        while not done:
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            done = term or trunc
            n += 1
    assert n == 40 and trunc
    assert env.observation_space.contains(obs)
    assert isinstance(info["cost"], float) and set(info["agents"]) == {
        "follower_0",
        "follower_1",
        "follower_2",
    }


def test_gym_env_reward_and_cost_aggregate_followers():
    env = FormationTrackingEnv(short(), controller=None)
    env.reset(seed=3)
    a = np.full(6, 0.2, np.float32)
    _, r, _, _, info = env.step(a)
    per = [info["agents"][f"follower_{k}"] for k in range(F)]
    assert info["cost"] == sum(p["cost"] for p in per)
    twin = FormationSim(short(), controller=None)
    twin.reset([3])
    out = twin.step(a.reshape(1, F, 2))
    assert r == pytest.approx(float(out.reward[0].mean()))


def test_sb3_check_env_warnings_are_errors():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = FormationTrackingEnv(short(), controller=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_make_vec_reset_seeds():
    vec = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", controller=None, **SHORT
    )
    o1, i1 = vec.reset(seed=5)
    o2, i2 = vec.reset(seed=[5, 6, 7])
    np.testing.assert_array_equal(o1, o2)
    assert i1["episode_seed"].tolist() == [5, 6, 7]
    o3, _ = vec.reset(seed=6)
    np.testing.assert_array_equal(o3[0], o1[1])


# ----------------------------------------------------------------------------- SB3 VecEnv
def sb3_env(cfg, num_envs=2, seed=100):
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # see test_sb3_vec_env_constructs_without_warnings
        return FormationSB3VecEnv(cfg, num_envs=num_envs, controller=None, seed=seed)


def test_sb3_vec_env_layout_reset_and_terminal_observation():
    cfg = quiet(**{"sim.duration": 0.5})
    env = sb3_env(cfg)
    assert env.num_envs == 2 * F
    obs = env.reset()
    twin = FormationSim(cfg, batch_size=2, controller=None)
    ref = twin.reset([100, 101])
    assert obs.shape == (2 * F, env.observation_space.shape[0])
    np.testing.assert_array_equal(obs, ref.reshape(2 * F, -1))  # sub-env b*F + k
    acts = np.tile([[0.1, 0.2]], (2 * F, 1)).astype(np.float32)
    obs, rew, dones, infos = env.step(acts)
    out = twin.step(acts.reshape(2, F, 2))
    np.testing.assert_array_equal(obs, out.observation.reshape(2 * F, -1))
    np.testing.assert_array_equal(rew, out.reward.reshape(-1).astype(np.float32))
    assert dones.shape == (2 * F,) and not dones.any() and len(infos) == 2 * F
    # env 0 crashes: all its followers are done together, env 1 continues
    for sim in (env.sim, twin):
        sim.state.followers[0, 2, :2] = sim.state.followers[0, 1, :2] + [0.5, 0.0]
    obs, rew, dones, infos = env.step(acts)
    out = twin.step(acts.reshape(2, F, 2))
    assert dones.tolist() == [True] * F + [False] * F
    for k in range(F):
        np.testing.assert_array_equal(infos[k]["terminal_observation"], out.observation[0, k])
        assert infos[k]["TimeLimit.truncated"] is False
        assert "terminal_observation" not in infos[F + k]
    assert infos[0]["episode"]["l"] == 2
    assert [i["cost"] for i in infos] == out.cost.reshape(-1).astype(float).tolist()
    # reset in the same step with the next seed (seed + B)
    np.testing.assert_array_equal(obs[:F], FormationSim(cfg, controller=None).reset([102])[0])
    np.testing.assert_array_equal(obs[F:], out.observation[1])
    # truncation: env 1 at its 10th step
    for _ in range(8):
        obs, rew, dones, infos = env.step(acts)
    assert dones.tolist() == [False] * F + [True] * F
    assert all(infos[F + k]["TimeLimit.truncated"] is True for k in range(F))
    assert env.sim.state.episode.seeds.tolist() == [102, 103]


def test_sb3_vec_env_seed_and_reset():
    env = sb3_env(short())
    env.seed(7)
    o1 = env.reset()
    assert env.sim.state.episode.seeds.tolist() == [7, 8]
    for _ in range(2):
        env.step(np.zeros((2 * F, 2), np.float32))
    o2 = env.reset()  # reset restarts the seed sequence
    np.testing.assert_array_equal(o1, o2)
    assert env.get_attr("num_followers") == [F] * (2 * F)
    assert env.env_is_wrapped(object) == [False] * (2 * F)


def test_sb3_vec_env_constructs_without_warnings():
    pytest.importorskip("stable_baselines3")
    from formation_env.adapters.sb3 import FormationSB3VecEnv

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        env = FormationSB3VecEnv(short(), num_envs=2, controller=None)
    assert env.num_envs == 2 * F


def test_sb3_ppo_learns_a_few_steps_on_the_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    env = sb3_env(short(), num_envs=2)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=8,
        batch_size=24,
        n_epochs=1,
        device="cpu",
        policy_kwargs={"net_arch": [16]},
        seed=0,
    )
    model.learn(total_timesteps=96)
    assert model.num_timesteps >= 96
    assert state_arrays(env.sim)["time"].max() > 0
    act, _ = model.predict(env.reset(), deterministic=True)
    assert act.shape == (2 * F, 2) and np.isfinite(act).all()


# ----------------------------------------------------------------------------- rendering
def test_render_rgb_array():
    env = par_env("obstacles", render_mode="rgb_array")
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    img = env.render()
    assert isinstance(img, np.ndarray) and img.dtype == np.uint8
    assert img.ndim == 3 and img.shape[2] == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img.std() > 0  # not a blank canvas
    env.close()
    g = FormationTrackingEnv(short(), controller=None, render_mode="rgb_array")
    g.reset(seed=0)
    img2 = g.render()
    assert img2.dtype == np.uint8 and img2.shape == img.shape
    g.close()


def test_render_none_and_before_reset():
    env = par_env()
    env.reset(seed=0)
    assert env.render() is None
    env = par_env(render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        env.render()


@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
@pytest.mark.parametrize("mode", ["ascii", "rgb", ""])
def test_invalid_render_mode_raises(mode):
    with pytest.raises(ValueError, match="render_mode"):
        par_env(render_mode=mode)
    with pytest.raises(ValueError, match="render_mode"):
        gymnasium.make(ENV_ID, controller=None, render_mode=mode, **SHORT)
