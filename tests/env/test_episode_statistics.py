"""Episode statistics at episode ends, for every follower, in every api's infos (the
conventions of docs/infos.md): PettingZoo ``infos[agent]["episode"]``, Gymnasium
``info["agents"][agent]["episode"]`` (single and vector, the vector one in
``SyncVectorEnv``'s layout), SB3 ``infos[i]["episode"]`` for every sub-env; the same
numbers everywhere for the same episode, and the libraries' own wrappers (Gymnasium's
``RecordEpisodeStatistics``, SB3's ``VecMonitor``, TorchRL's ``RewardSum`` and
``StepCounter``) agree with them and still work on top."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from conftest import quiet

import formation_env

F = 3
SEED = 21
STEPS = 10  # sim.duration 0.5 s at env_dt 0.05 s


def scenario():
    """10-step episodes with faults (the followers' rewards differ)."""
    return quiet(**{"sim.duration": 0.5, "faults.kind": "random", "initial.distance_offset": 0.3})


def parallel_stats(api: str = "parallel") -> list[dict[str, Any]]:
    env = formation_env.make(scenario(), api=api, controller=None)
    if api == "aec":
        env.reset(seed=SEED)
        stats = {}
        for agent in env.agent_iter():
            _, _, term, trunc, info = env.last()
            if term or trunc:
                stats[agent] = info["episode"]
                env.step(None)
                continue
            assert "episode" not in info
            env.step(np.full(2, 0.2, np.float32))
        return [stats[a] for a in env.possible_agents]
    _, infos = env.reset(seed=SEED)
    assert all("episode" not in i for i in infos.values())
    rewards = np.zeros(F)
    while env.agents:
        _, rew, _, _, infos = env.step({a: np.full(2, 0.2, np.float32) for a in env.agents})
        rewards += np.array([rew[a] for a in env.possible_agents])
        if env.agents:
            assert all("episode" not in i for i in infos.values())
    stats = [infos[a]["episode"] for a in env.possible_agents]
    assert [s["r"] for s in stats] == rewards.tolist()  # the sum of what step returned
    return stats


def test_parallel_and_aec_report_every_agents_return_and_length():
    stats = parallel_stats()
    assert [s["l"] for s in stats] == [STEPS] * F
    assert all(type(s["r"]) is float and type(s["l"]) is int for s in stats)
    assert len({s["r"] for s in stats}) == F  # each agent its own return
    assert parallel_stats("aec") == stats


def test_off_switch_keeps_the_reset_keys():
    env = formation_env.make(scenario(), controller=None, episode_statistics=False)
    env.reset(seed=SEED)
    while env.agents:
        _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all("episode" not in i for i in infos.values())


def test_gymnasium_single_env_per_agent_and_record_episode_statistics():
    want = parallel_stats()
    env = gymnasium.wrappers.RecordEpisodeStatistics(
        formation_env.make(scenario(), api="gymnasium", controller=None)
    )
    env.reset(seed=SEED)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.full(2 * F, 0.2, np.float32))
        done = term or trunc
    assert [info["agents"][f"follower_{k}"]["episode"] for k in range(F)] == want
    # the env-level statistics are Gymnasium's wrapper's (the env leaves the key to it)
    assert info["episode"]["l"] == STEPS
    assert info["episode"]["r"] == pytest.approx(np.mean([s["r"] for s in want]), rel=1e-12)


def test_gymnasium_make_step_limit_reports_at_the_cut():
    env = formation_env.make(scenario(), api="gymnasium", controller=None, max_episode_steps=4)
    env.reset(seed=SEED)
    for t in range(4):
        _, _, term, trunc, info = env.step(np.zeros(2 * F, np.float32))
        assert ("episode" in info["agents"]["follower_1"]) == (t == 3)
    assert trunc and info["agents"]["follower_1"]["episode"]["l"] == 4


def test_vector_env_per_agent_in_sync_layout_and_record_episode_statistics():
    want = parallel_stats()
    vec = gymnasium.wrappers.vector.RecordEpisodeStatistics(
        formation_env.make(scenario(), api="vector", num_envs=2, controller=None)
    )
    vec.reset(seed=[SEED, SEED + 1])
    for t in range(STEPS):
        _, _, term, trunc, info = vec.step(np.full((2, 2 * F), 0.2, np.float32))
        per = info["agents"]["follower_0"]
        assert ("episode" in per) == (t == STEPS - 1)
    assert (term | trunc).all()
    for k in range(F):
        per = info["agents"][f"follower_{k}"]
        assert per["_episode"].tolist() == [True, True]
        ep = per["episode"]
        assert ep["r"].dtype == np.float64 and ep["l"].dtype == np.int64
        assert ep["_r"].tolist() == ep["_l"].tolist() == [True, True]
        assert ep["r"][0] == want[k]["r"] and ep["l"].tolist() == [STEPS, STEPS]
    assert info["_episode"].tolist() == [True, True]  # Gymnasium's wrapper, env level
    assert info["episode"]["l"].tolist() == [STEPS, STEPS]
    # the autoreset step: reset infos, no statistics
    _, _, _, _, info = vec.step(np.zeros((2, 2 * F), np.float32))
    assert "episode" not in info["agents"]["follower_0"]


def sb3_last_step(wrap=None):
    """The infos of the step that ends the first episodes of 2 environments (seeds SEED,
    SEED + 1), optionally through a VecEnv wrapper."""
    venv = formation_env.make(scenario(), api="sb3", num_envs=2, controller=None, seed=SEED)
    if wrap is not None:
        venv = wrap(venv)
    venv.reset()
    for t in range(STEPS):
        _, _, dones, infos = venv.step(np.full((2 * F, 2), 0.2, np.float32))
        assert dones.all() == (t == STEPS - 1) and dones.any() == dones.all()
    return infos


def test_sb3_every_follower_and_vec_monitor_agree():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecMonitor

    want = parallel_stats()
    mine = [i["episode"] for i in sb3_last_step()]
    assert mine[:F] == want  # environment 0 ran episode SEED
    assert all(m["l"] == STEPS and type(m["r"]) is float for m in mine)
    assert mine[F:] != mine[:F]  # environment 1 its own
    # SB3's VecMonitor (which writes its own over them): same lengths, same returns to its
    # float32 sums
    monitored = [i["episode"] for i in sb3_last_step(VecMonitor)]
    for m, v in zip(mine, monitored, strict=True):
        assert v["l"] == m["l"] and v["r"] == pytest.approx(m["r"], abs=1e-4)


def test_sb3_episode_returns_restore_from_per_environment_means():
    """Older checkpoints (training.learning.ppo.TrainingVecEnv) hold (B,) mean returns: each
    follower continues from that mean; (B, F) is the layout now."""
    pytest.importorskip("stable_baselines3")
    env = formation_env.make(scenario(), api="sb3", num_envs=2, controller=None)
    env.episode_returns = np.array([1.0, 2.0])
    assert env.episode_returns.tolist() == [[1.0] * F, [2.0] * F]
    env.episode_returns = np.arange(2 * F, dtype=float).reshape(2, F)
    assert env.episode_returns.shape == (2, F)
    with pytest.raises(ValueError, match="episode_returns must have shape"):
        env.episode_returns = np.zeros(5)


def test_torchrl_reward_sum_and_step_counter_give_the_same_statistics():
    """TorchRL's convention is its transforms (the env writes no statistics of its own):
    RewardSum and StepCounter over api="torchrl" give each follower's return and the
    length, equal to the parallel env's (as float32)."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    want = parallel_stats()
    env = TransformedEnv(
        formation_env.make(scenario(), api="torchrl", num_envs=1, controller=None, seed=SEED),
        Compose(
            RewardSum(in_keys=[("follower", "reward")], out_keys=[("follower", "episode_reward")]),
            StepCounter(),
        ),
    )

    def policy(td):
        return td.set(("follower", "action"), torch.full((1, F, 2), 0.2))

    td = env.rollout(STEPS, policy=policy, break_when_any_done=False)
    assert bool(td["next", "done"][0, -1])
    got = td["next", "follower", "episode_reward"][0, -1, :, 0]
    np.testing.assert_allclose(got.numpy(), [s["r"] for s in want], rtol=1e-5)
    assert int(td["next", "step_count"][0, -1]) == STEPS
