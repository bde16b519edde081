"""The batched Gymnasium vector env (``make_vec(..., vectorization_mode="vector_entry_point")``)
behaves step by step like Gymnasium's ``SyncVectorEnv`` over the single env of the same id:
NEXT_STEP autoreset, observations, rewards, flags, infos (with their masks), the seeds of
later episodes, the step limit, rendering; and Gymnasium's vector wrappers accept it."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from conftest import quiet

from formation_env.adapters.gymnasium_env import FormationVectorEnv

ENV_ID = "formation_env:FormationTracking-v0"
F = 3


def assert_same(a: Any, b: Any, where: str = "info") -> None:
    """Same nested dict structure; arrays of the same dtype, shape and values."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and set(a) == set(b), f"{where}: {sorted(a)} != {sorted(b)}"
        for key in b:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
        return
    a, b = np.asarray(a), np.asarray(b)
    assert (a.dtype, a.shape) == (b.dtype, b.shape), (
        f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
    )
    assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: {a} != {b}"


def pair(num_envs: int, **kw: Any):
    """(batched, sync) vector envs of the same id and arguments."""
    batched = gymnasium.make_vec(
        ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kw
    )
    sync = gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="sync", **kw)
    assert isinstance(batched, FormationVectorEnv)
    return batched, sync


def crash(sim, env: int) -> None:
    """Put follower 2 of ``env`` on top of follower 1: a collision on the next step."""
    sim.state.followers[env, 2, :2] = sim.state.followers[env, 1, :2] + [0.5, 0.0]


def _compare_run(
    batched, sync, steps: int, seed: Any, crashes: dict[int, list[int]], rng: np.random.Generator
) -> dict[str, int]:
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_array_equal(ob, os_)
    assert_same(ib, is_, "reset info")
    seen = {"terminated": 0, "truncated": 0, "autoreset": 0}
    prev_done = np.zeros(batched.num_envs, bool)
    for t in range(steps):
        for b in crashes.get(t, []):
            crash(batched.sim, b)
            crash(sync.envs[b].unwrapped.sim, 0)  # a batch of one
        act = rng.uniform(-1.2, 1.2, batched.action_space.shape).astype(np.float32)
        ob, rb, tb, trb, ib = batched.step(act)
        os_, rs, ts, trs, is_ = sync.step(act)
        np.testing.assert_array_equal(ob, os_, err_msg=f"obs at step {t}")
        assert_same(rb, rs, f"reward at step {t}")
        assert_same(tb, ts, f"terminated at step {t}")
        assert_same(trb, trs, f"truncated at step {t}")
        assert_same(ib, is_, f"info at step {t}")
        seen["terminated"] += int(tb.sum())
        seen["truncated"] += int(trb.sum())
        seen["autoreset"] += int(prev_done.sum())
        if prev_done.any():  # the autoreset step: reward 0, flags False, a new episode seed
            assert not (tb[prev_done].any() or trb[prev_done].any())
            assert (rb[prev_done] == 0.0).all()
        prev_done = tb | trb
    return seen


@pytest.mark.parametrize("seed", [7, [3, 11, 5]])
def test_batched_vector_env_steps_like_sync_vector_env(seed):
    cfg = quiet(**{"sim.duration": 0.5, "faults.kind": "random"})  # 10 steps
    batched, sync = pair(3, scenario=cfg, controller=None)
    assert (
        batched.metadata["autoreset_mode"]
        == sync.metadata["autoreset_mode"]
        == gymnasium.vector.AutoresetMode.NEXT_STEP
    )
    # env 1 crashes at steps 3 and 17, env 0 at step 5: the episodes end apart
    seen = _compare_run(
        batched, sync, 34, seed, {3: [1], 5: [0], 17: [1]}, np.random.default_rng(0)
    )
    assert seen["terminated"] == 3 and seen["truncated"] >= 4 and seen["autoreset"] >= 7
    batched.close()
    sync.close()


def test_batched_vector_env_with_inner_loop_and_step_limit_like_sync():
    """The PPC inner loop (controller state across autoresets) and max_episode_steps
    (Gymnasium's TimeLimit in the sync env, the env's own limit in the batched one).

    The sync env is built from ``formation_env.make(api="gymnasium")``, which gives each
    env its TimeLimit's limit too, so the per-follower episode statistics at a step-limit
    cut are there on both sides (a bare ``gymnasium.make`` TimeLimit cuts where the env
    cannot see it: tested below)."""
    import formation_env

    kw = {"scenario": "default", "controller": "ppc", "max_episode_steps": 6, "sim.duration": 1.0}
    batched = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    sync = gymnasium.vector.SyncVectorEnv(
        [
            lambda: formation_env.make(
                "default",
                api="gymnasium",
                controller="ppc",
                max_episode_steps=6,
                **{"sim.duration": 1.0},
            )
        ]
        * 2
    )
    assert batched.max_steps == 6
    seen = _compare_run(batched, sync, 20, 0, {2: [1]}, np.random.default_rng(1))
    assert seen["terminated"] == 1 and seen["truncated"] >= 4
    batched.close()
    sync.close()


def test_bare_time_limit_cut_has_no_episode_statistics():
    """``gymnasium.make(..., max_episode_steps=N)``: the TimeLimit truncates, the env
    inside does not know, so no per-follower statistics at that cut (docs/infos.md)."""
    env = gymnasium.make(ENV_ID, scenario=quiet(), controller=None, max_episode_steps=3)
    env.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, info = env.step(np.zeros(2 * F, np.float32))
    assert trunc and not term and "episode" not in info["agents"]["follower_0"]


def test_minimal_info_level_like_sync():
    batched, sync = pair(
        2, scenario=quiet(**{"sim.duration": 0.2}), controller=None, info_level="minimal"
    )
    seen = _compare_run(batched, sync, 9, 4, {}, np.random.default_rng(2))
    assert seen["truncated"] == 4
    _, info = batched.reset(seed=0)
    assert set(info["agents"]["follower_0"]) == {
        "distance_error",
        "bearing_error",
        "connected",
        "collision",
        "cost",
        "diverged",
        "_distance_error",
        "_bearing_error",
        "_connected",
        "_collision",
        "_cost",
        "_diverged",
    }
    assert "algebraic_connectivity" not in info


def test_action_of_an_autoresetting_env_is_ignored():
    cfg = quiet(**{"sim.duration": 0.1})  # 2 steps
    vec = FormationVectorEnv(2, cfg, controller=None)
    twin = FormationVectorEnv(2, cfg, controller=None)
    for env in (vec, twin):
        env.reset(seed=0)
        env.step(np.zeros((2, 6)))
        _, _, _, trunc, _ = env.step(np.zeros((2, 6)))
        assert trunc.all()
    a = np.zeros((2, 6))
    a[1] = 1.0
    o1, r1, _, _, _ = vec.step(a)
    o2, r2, _, _, _ = twin.step(np.zeros((2, 6)))
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, [0.0, 0.0])
    assert vec.sim.state.steps.tolist() == [0, 0]  # both start their new episode


def test_step_before_reset_and_bad_seeds():
    vec = FormationVectorEnv(2, quiet(), controller=None)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 6)))
    for seed in (1.5, -1, [1, 2, 3], "7", [1, 2.5]):
        with pytest.raises(ValueError, match="seed"):
            vec.reset(seed=seed)
    with pytest.raises(ValueError, match="options"):
        vec.reset(seed=0, options=[("episode_seed", 3)])
    with pytest.raises(ValueError, match="num_envs"):
        FormationVectorEnv(0, quiet(), controller=None)


def test_render_mode_rgb_array_like_sync():
    batched, sync = pair(
        2, scenario=quiet(**{"sim.duration": 0.5}), controller=None, render_mode="rgb_array"
    )
    assert batched.render_mode == "rgb_array"
    batched.reset(seed=3)
    sync.reset(seed=3)
    for _ in range(2):
        batched.step(np.zeros((2, 6)))
        sync.step(np.zeros((2, 6)))
    fb, fs = batched.render(), sync.render()
    assert isinstance(fb, tuple) and len(fb) == 2
    for a, b in zip(fb, fs, strict=True):
        assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3
        np.testing.assert_array_equal(a, b)
    batched.close()
    sync.close()
    with pytest.raises(ValueError, match="render_mode"):
        FormationVectorEnv(2, quiet(), controller=None, render_mode="human")


@pytest.mark.filterwarnings("error")
def test_vector_wrappers_accept_the_batched_env():
    from gymnasium.wrappers.vector import (
        FlattenObservation,
        NormalizeObservation,
        RecordEpisodeStatistics,
        TransformObservation,
    )

    vec = gymnasium.make_vec(
        ENV_ID,
        num_envs=4,
        vectorization_mode="vector_entry_point",
        scenario=quiet(**{"sim.duration": 0.3}),
        controller=None,
    )
    norm = NormalizeObservation(vec)
    env = RecordEpisodeStatistics(
        FlattenObservation(
            TransformObservation(
                norm, lambda o: o, single_observation_space=norm.single_observation_space
            )
        )
    )
    obs, _ = env.reset(seed=0)
    ends = 0
    for _ in range(14):
        obs, rew, term, trunc, info = env.step(np.zeros((4, 6), np.float32))
        assert np.isfinite(obs).all() and obs.shape == (4, vec.single_observation_space.shape[0])
        ends += int((term | trunc).sum())
    assert ends == 8  # 6-step episodes, two ends each (one autoreset step in between)
    assert norm.obs_rms.count > 1
