"""The batched vector env's autoreset mode (``autoreset_mode``, ``metadata["autoreset_mode"]``)
and its SAME_STEP option: step by step like Gymnasium's ``SyncVectorEnv(...,
autoreset_mode=SAME_STEP)`` (observations, ``final_obs``, ``final_info``, flags, infos),
final observations equal to a NEXT_STEP twin's bit for bit, ``agent_infos=False``,
Gymnasium's ``RecordEpisodeStatistics``, and TorchRL's ``GymWrapper`` over it
(``check_env_specs``, rollouts across resets; skipped without torchrl)."""

from __future__ import annotations

import importlib.util
from typing import Any

import gymnasium
import numpy as np
import pytest
from conftest import quiet
from gymnasium.vector import AutoresetMode

import formation_env
from formation_env.adapters.gymnasium_env import FormationVectorEnv

ENV_ID = "formation_env:FormationTracking-v0"
F = 3
SAME = AutoresetMode.SAME_STEP
ONE_S = {"sim.duration": 1.0}  # 20-step episodes
HAS_TORCHRL = all(importlib.util.find_spec(m) is not None for m in ("torchrl", "tensordict"))


def assert_same(a: Any, b: Any, where: str = "info") -> None:
    """Same nested dict structure; arrays of the same dtype, shape and values; object
    arrays (``final_obs``) entry by entry (None or an array)."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), f"{where}: {sorted(a)} != {sorted(b)}"
        for key in b:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert (a.dtype, a.shape) == (b.dtype, b.shape), (
        f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
    )
    if b.dtype == object:
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert (x is None) == (y is None), f"{where}[{i}]: {x} != {y}"
            if y is not None:
                assert_same(x, y, f"{where}[{i}]")
        return
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: {a} != {b}"


def crash(sim, env: int) -> None:
    """Put follower 2 of ``env`` on top of follower 1: a collision on the next step."""
    sim.state.followers[env, 2, :2] = sim.state.followers[env, 1, :2] + [0.5, 0.0]


def test_the_mode_is_in_metadata_and_attribute_and_defaults_to_next_step():
    vec = formation_env.make("default", api="vector", num_envs=2, controller=None)
    assert vec.autoreset_mode is vec.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    raw = FormationVectorEnv(2, quiet(), controller=None)
    assert raw.autoreset_mode is AutoresetMode.NEXT_STEP
    for given in (SAME, "SameStep", "same_step", "SAME_STEP"):
        env = formation_env.make(
            "default", api="vector", num_envs=2, controller=None, autoreset_mode=given
        )
        assert env.autoreset_mode is env.metadata["autoreset_mode"] is SAME
    made = gymnasium.make_vec(
        ENV_ID,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        controller=None,
        autoreset_mode=SAME,
    )
    assert made.metadata["autoreset_mode"] is SAME
    assert FormationVectorEnv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # class
    for bad in (AutoresetMode.DISABLED, "Disabled", "sometimes", 1, None):
        with pytest.raises(
            ValueError,
            match=r"^autoreset_mode must be one of \('NextStep', "
            r"'SameStep'\)",
        ):
            FormationVectorEnv(2, quiet(), controller=None, autoreset_mode=bad)


@pytest.mark.parametrize("seed", [7, [3, 11, 5]])
@pytest.mark.parametrize("info_level", ["full", "minimal"])
def test_same_step_steps_like_sync_vector_env_same_step(seed, info_level):
    cfg = quiet(**{"sim.duration": 0.5, "faults.kind": "random"})  # 10 steps
    kw = {"scenario": cfg, "controller": None, "info_level": info_level}
    batched = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", autoreset_mode=SAME, **kw
    )
    sync = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": SAME}, **kw
    )
    assert batched.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == SAME
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_array_equal(ob, os_)
    assert_same(ib, is_, "reset info")
    rng = np.random.default_rng(0)
    crashes = {3: [1], 5: [0], 13: [1], 14: [2]}
    ends = terms = 0
    for t in range(34):
        for b in crashes.get(t, []):
            crash(batched.sim, b)
            crash(sync.envs[b].unwrapped.sim, 0)
        act = rng.uniform(-1.2, 1.2, batched.action_space.shape).astype(np.float32)
        ob, rb, tb, trb, ib = batched.step(act)
        os_, rs, ts, trs, is_ = sync.step(act)
        np.testing.assert_array_equal(ob, os_, err_msg=f"obs at step {t}")
        for name, x, y in (
            ("reward", rb, rs),
            ("terminated", tb, ts),
            ("truncated", trb, trs),
            ("info", ib, is_),
        ):
            assert_same(x, y, f"{name} at step {t}")
        done = tb | trb
        assert ("final_obs" in ib) == done.any()
        if done.any():
            assert ib["_final_obs"].tolist() == ib["_final_info"].tolist() == done.tolist()
            assert batched.sim.state.steps[done].tolist() == [0] * int(done.sum())
        ends += int(done.sum())
        terms += int(tb.sum())
    assert terms == 4 and ends >= 10  # the crashes, then 10-step episodes
    batched.close()
    sync.close()


def test_final_observations_equal_a_next_step_twins_bit_for_bit():
    """Each environment's episodes, observation by observation, with the PPC inner loop
    (controller state across resets), noise and faults: SAME_STEP's final observations
    (and the reset ones after them) are NEXT_STEP's, only one step earlier; rewards and
    flags too. Every environment takes its own action stream, one action per step of its
    episodes (NEXT_STEP's autoreset step takes none), and crashes at its own steps."""
    pytest.importorskip("baselines")  # the PPC, registered by name
    b = 3
    kw: dict[str, Any] = {"num_envs": b, "controller": "ppc", **ONE_S}
    same = formation_env.make("default", api="vector", autoreset_mode="SameStep", **kw)
    nxt = formation_env.make("default", api="vector", **kw)
    streams = [
        np.random.default_rng(100 + i).uniform(-1, 1, (200, 2 * F)).astype(np.float32)
        for i in range(b)
    ]
    crash_at = [{4, 31}, {12}, set()]  # env i crashes at these steps of its own
    logs: dict[str, list[list[Any]]] = {}
    for name, env in (("same", same), ("next", nxt)):
        obs, _ = env.reset(seed=21)
        log: list[list[Any]] = [[("obs", obs[i])] for i in range(b)]
        used = [0] * b  # actions taken by each environment
        pending = np.zeros(b, bool)  # NEXT_STEP: autoreset on this step
        for _ in range(70):
            act = np.zeros((b, 2 * F), np.float32)
            for i in range(b):
                if not pending[i]:
                    act[i] = streams[i][used[i]]
                    if used[i] in crash_at[i]:
                        crash(env.sim, i)
            obs, rew, term, trunc, info = env.step(act)
            for i in range(b):
                if pending[i]:  # the reset observation, nothing else
                    log[i].append(("obs", obs[i]))
                    continue
                used[i] += 1
                ended = bool(term[i] or trunc[i])
                final = info["final_obs"][i] if name == "same" and ended else obs[i]
                log[i].append(("obs", final))
                log[i].append(("step", float(rew[i]), bool(term[i]), bool(trunc[i])))
                if name == "same" and ended:
                    log[i].append(("obs", obs[i]))
            pending = (term | trunc) if name == "next" else pending
        logs[name] = log
    for i in range(b):
        a, n = logs["same"][i], logs["next"][i]
        k = min(len(a), len(n))
        assert k > 100 and sum(e[0] == "step" and (e[2] or e[3]) for e in n[:k]) >= 3
        for j in range(k):
            assert a[j][0] == n[j][0], f"env {i} entry {j}"
            if a[j][0] == "obs":
                assert a[j][1].dtype == n[j][1].dtype == np.float32
                np.testing.assert_array_equal(a[j][1], n[j][1], err_msg=f"env {i} entry {j}")
            else:
                assert a[j] == n[j], f"env {i} entry {j}"
    assert sum(e[0] == "step" and e[2] for e in logs["same"][0]) >= 2  # env 0's crashes


def test_episode_statistics_in_final_info_and_gymnasiums_record_episode_statistics():
    import gymnasium
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    if tuple(int(x) for x in gymnasium.__version__.split(".")[:2]) < (1, 4):
        pytest.skip(
            "gymnasium < 1.4 (the ray leg has 1.2.2): its RecordEpisodeStatistics counts as "
            "under NEXT_STEP (it zeroes the count on the step after an end), so it counts a "
            "SAME_STEP episode one step short"
        )

    vec = formation_env.make(
        quiet(**{"sim.duration": 0.3}),
        api="vector",
        num_envs=2,
        controller=None,
        autoreset_mode=SAME,
    )
    env = RecordEpisodeStatistics(vec)
    env.reset(seed=0)
    rewards = np.zeros(2)
    for t in range(12):  # 6-step episodes; env 1 crashes at step 1
        if t == 1:
            crash(vec.sim, 1)
        _, rew, term, trunc, info = env.step(np.zeros((2, 2 * F), np.float32))
        rewards += rew
        done = term | trunc
        assert "episode" not in info["agents"]["follower_0"]  # the new episodes' infos
        if not done.any():
            assert "final_info" not in info
            continue
        stats = info["final_info"]["agents"]["follower_0"]
        assert stats["_episode"].tolist() == done.tolist()
        np.testing.assert_array_equal(stats["episode"]["l"], info["episode"]["l"])
        assert info["episode"]["l"][done].tolist() == ([2] if t == 1 else [6] * int(done.sum()))
        np.testing.assert_allclose(info["episode"]["r"][done], rewards[done])
        rewards[done] = 0.0
    assert env.episode_count == 4
    with pytest.raises(ValueError, match="Expected autoreset_mode to be NEXT_STEP or DISABLED"):
        NormalizeObservation(vec)  # Gymnasium's observation wrappers: their own rule


def test_agent_infos_false_keeps_the_environment_level_keys_only():
    kw: dict[str, Any] = {"num_envs": 2, "controller": None, **ONE_S}
    for mode in (AutoresetMode.NEXT_STEP, SAME):
        flat = formation_env.make(
            "default", api="vector", agent_infos=False, autoreset_mode=mode, **kw
        )
        full = formation_env.make("default", api="vector", autoreset_mode=mode, **kw)
        keys = {"cost", "algebraic_connectivity", "diverged", "episode_seed"}
        _, i1 = flat.reset(seed=4)
        _, i2 = full.reset(seed=4)
        assert set(i1) == keys | {f"_{k}" for k in keys}
        assert_same(i1, {k: v for k, v in i2.items() if k.lstrip("_") in keys})
        for _ in range(22):
            o1, r1, t1, tr1, i1 = flat.step(np.full((2, 2 * F), 0.1, np.float32))
            o2, r2, t2, tr2, i2 = full.step(np.full((2, 2 * F), 0.1, np.float32))
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)
            top = {k: v for k, v in i2.items() if k.lstrip("_") in keys}
            if "final_info" in i2:
                final = {k: v for k, v in i2["final_info"].items() if k.lstrip("_") in keys}
                top.update(
                    final_info=final,
                    **{k: i2[k] for k in ("_final_info", "final_obs", "_final_obs")},
                )
            assert_same(i1, top)
            assert all(np.ndim(v) == 1 for k, v in i1.items() if k != "final_info")
    minimal = formation_env.make(
        "default", api="vector", agent_infos=False, info_level="minimal", **kw
    )
    assert set(minimal.reset(seed=0)[1]) == {
        "cost",
        "diverged",
        "episode_seed",
        "_cost",
        "_diverged",
        "_episode_seed",
    }


def test_infos_do_not_alias_the_simulator_state():
    """An info kept by the caller keeps its values after later steps and resets."""
    for mode in (AutoresetMode.NEXT_STEP, SAME):
        vec = FormationVectorEnv(
            2, quiet(**{"sim.duration": 0.1}), controller=None, autoreset_mode=mode
        )
        _, info = vec.reset(seed=0)
        kept = info["episode_seed"].copy()
        for _ in range(5):
            vec.step(np.zeros((2, 2 * F)))
        np.testing.assert_array_equal(info["episode_seed"], kept)


# ----------------------------------------------------------------------------- TorchRL
def gym_wrapper(num_envs: int = 8, **kw: Any):
    from torchrl.envs import GymWrapper

    vec = formation_env.make(
        "default",
        api="vector",
        num_envs=num_envs,
        autoreset_mode="SameStep",
        agent_infos=False,
        **{**ONE_S, **kw},
    )
    return GymWrapper(vec), vec


@pytest.mark.skipif(not HAS_TORCHRL, reason="needs the integrations extra")
def test_torchrl_gym_wrapper_refuses_next_step_with_its_own_message():
    from torchrl.envs import GymWrapper

    with pytest.raises(RuntimeError, match="auto-reset mode must be one of SAME_STEP"):
        GymWrapper(formation_env.make("default", api="vector", num_envs=2, controller=None))


@pytest.mark.skipif(not HAS_TORCHRL, reason="needs the integrations extra")
def test_torchrl_gym_wrapper_passes_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    env, vec = gym_wrapper(8, controller=None)
    check_env_specs(env)
    check_env_specs(env, seed=3)
    n = vec.single_observation_space.shape[0]
    assert env.batch_size == (8,)
    assert env.observation_spec["observation"].shape == (8, n)
    assert env.full_action_spec["action"].shape == (8, 2 * F)
    # with the PPC inner loop too (its state across resets)
    if importlib.util.find_spec("baselines") is not None:
        check_env_specs(gym_wrapper(2, controller="ppc")[0])


@pytest.mark.skipif(not HAS_TORCHRL, reason="needs the integrations extra")
def test_torchrl_gym_wrapper_rollout_crosses_resets_like_the_vector_env():
    """45 steps of 20-step episodes, env 2 crashing at step 7: the done flags where the
    episodes end, the final observation in ``("next", "observation")`` and the new
    episode's first one in the next step's ``"observation"``, as a twin vector env
    stepped with the rollout's actions returns them (float32, bit for bit)."""
    import torch

    env, vec = gym_wrapper(4, controller=None)
    twin = FormationVectorEnv(4, "default", controller=None, autoreset_mode=SAME, **ONE_S)

    def crash_now(sim) -> None:  # env 2 at step 7 of its first episode
        if sim.state.steps[2] == 7 and sim.state.episode.seeds[2] == first_seeds[2]:
            crash(sim, 2)

    def policy(td):
        crash_now(vec.sim)
        td.set("action", torch.as_tensor(rng.uniform(-1, 1, (4, 2 * F)), dtype=torch.float32))
        return td

    rng = np.random.default_rng(5)
    td0 = env.reset(seed=11)
    obs, _ = twin.reset(seed=11)
    first_seeds = td0["episode_seed"].tolist()
    np.testing.assert_array_equal(td0["observation"].numpy(), obs)
    td = env.rollout(45, policy, auto_reset=False, tensordict=td0, break_when_any_done=False)
    assert td.batch_size == (4, 45)
    done = td["next", "done"].squeeze(-1).numpy()
    assert [np.flatnonzero(done[i]).tolist() for i in (0, 1, 3)] == [[19, 39]] * 3
    assert np.flatnonzero(done[2]).tolist() == [7, 27]  # the crash, then 20 steps
    assert td["next", "terminated"].squeeze(-1).numpy()[2, 7]
    assert not td["next", "truncated"].squeeze(-1).numpy()[2, 7]
    for t in range(45):
        crash_now(twin.sim)
        o, r, term, trunc, info = twin.step(td["action"][:, t].numpy())
        ended = term | trunc
        np.testing.assert_array_equal(ended, done[:, t])
        np.testing.assert_array_equal(td["next", "terminated"][:, t, 0].numpy(), term)
        np.testing.assert_array_equal(td["next", "reward"][:, t, 0].numpy(), r.astype(np.float32))
        last = np.stack([info["final_obs"][i] if ended[i] else o[i] for i in range(4)])
        np.testing.assert_array_equal(
            td["next", "observation"][:, t].numpy(), last, err_msg=f"step {t}"
        )
        seeds = (
            np.where(ended, info["final_info"]["episode_seed"], info["episode_seed"])
            if ended.any()
            else info["episode_seed"]
        )
        np.testing.assert_array_equal(td["next", "episode_seed"][:, t].numpy(), seeds)
        if t + 1 < 45:
            np.testing.assert_array_equal(td["observation"][:, t + 1].numpy(), o)
            np.testing.assert_array_equal(
                td["episode_seed"][:, t + 1].numpy(), info["episode_seed"]
            )
