"""The native batched TorchRL env (``formation_env.make(..., api="torchrl")``,
formation_env/adapters/torchrl_env.py): specs, rollouts across episode ends, partial
resets, seeding, the action rule, agreement with the vector and parallel envs, errors,
TorchRL's collector. Skips without the ``integrations`` extra."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_state, assert_unchanged, snapshot, state_arrays

pytest.importorskip("torchrl")

import torch  # noqa: E402

import formation_env  # noqa: E402
from formation_env.adapters.gymnasium_env import FormationVectorEnv  # noqa: E402
from formation_env.adapters.info import INFO_KEYS, MINIMAL_KEYS, VECTOR_KEYS  # noqa: E402

F = 3
ONE_S = {"sim.duration": 1.0}  # 20-step episodes
NO_CRASH = {**ONE_S, "termination.on_collision": False}  # every env ends at the same step


def make(num_envs: int = 4, preset: str = "default", **kw):
    return formation_env.make(preset, api="torchrl", num_envs=num_envs, **{**ONE_S, **kw})


def actions(rng: np.random.Generator, b: int, low: float = -1.2, high: float = 1.2):
    """Random float32 actions (B, F, 2), some outside the box (clipped by the env)."""
    return rng.uniform(low, high, (b, F, 2)).astype(np.float32)


def test_specs_pass_check_env_specs_and_have_the_marl_layout():
    from torchrl.envs.utils import check_env_specs

    env = make(2, "obstacles")
    check_env_specs(env)
    check_env_specs(env, seed=3)
    n = env.sim.obs_size
    obs = env.observation_spec
    assert env.batch_size == torch.Size([2])
    assert obs["follower", "observation"].shape == (2, F, n)
    assert obs["follower", "observation"].dtype == torch.float32
    assert obs["state"].shape == (2, F * n)
    assert obs["episode_seed"].shape == (2, 1)
    act = env.full_action_spec["follower", "action"]
    assert act.shape == (2, F, 2) and act.dtype == torch.float32
    assert float(act.space.low.min()) == -1.0 and float(act.space.high.max()) == 1.0
    assert env.full_reward_spec["follower", "reward"].shape == (2, F, 1)
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (2, 1)
    info = obs["follower", "info"]
    assert set(info.keys()) == set(INFO_KEYS)
    assert info["pose"].shape == (2, F, 3) and info["distance_error"].shape == (2, F, 1)
    assert info["connected"].dtype == torch.bool and info["leader"].dtype == torch.int64
    td = env.reset()
    np.testing.assert_array_equal(
        td["state"].numpy(), td["follower", "observation"].reshape(2, -1).numpy()
    )
    minimal = make(2, info_level="minimal")
    assert set(minimal.observation_spec["follower", "info"].keys()) == set(MINIMAL_KEYS)
    check_env_specs(minimal)


def test_rollout_of_1300_steps_across_episode_ends():
    env = make(4, info_level="minimal", seed=0)
    td = env.rollout(1300, break_when_any_done=False)
    assert td.batch_size == torch.Size([4, 1300])
    nxt = td["next"]
    obs = nxt["follower", "observation"]
    assert obs.shape == (4, 1300, F, env.sim.obs_size) and obs.dtype == torch.float32
    assert torch.isfinite(obs).all() and torch.isfinite(nxt["follower", "reward"]).all()
    ends = nxt["done"].squeeze(-1).sum(dim=1)
    assert (ends >= 1300 // 20 - 1).all(), ends  # 20-step episodes, or shorter on collision
    assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
    # every episode a new seed: as many distinct seeds per env as episodes started
    for i in range(4):
        seeds = td["episode_seed"][i, :, 0].unique()
        assert len(seeds) == int(ends[i]) + (0 if bool(nxt["done"][i, -1]) else 1)
    # the step after an end starts from the new episode's first observation
    i, t = (nxt["done"].squeeze(-1)[:, :-1]).nonzero()[0].tolist()
    assert td["episode_seed"][i, t + 1] != td["episode_seed"][i, t]
    assert not torch.equal(
        td["follower", "observation"][i, t + 1], nxt["follower", "observation"][i, t]
    )


def test_partial_reset_resets_only_the_masked_envs():
    rng = np.random.default_rng(1)
    env, ref = make(3, seed=4), make(3, seed=4)
    td, td_ref = env.reset(), ref.reset()
    for _ in range(6):
        a = torch.from_numpy(actions(rng, 3))
        for e, t in ((env, td), (ref, td_ref)):
            t.set(("follower", "action"), a)
            e.step(t)
        td, td_ref = td["next"].clone(), td_ref["next"].clone()
    before = state_arrays(env.sim)
    seeds_before = td["episode_seed"].clone()
    mask = torch.tensor([[False], [True], [False]])
    td.set("_reset", mask)
    out = env.reset(td)
    st = env.sim.require_state()
    assert st.steps.tolist() == [6, 0, 6]
    assert out["episode_seed"][1] != seeds_before[1]
    assert torch.equal(out["episode_seed"][[0, 2]], seeds_before[[0, 2]])
    for i in (0, 2):  # untouched, bit for bit
        assert_same_state(
            {k: v[i] for k, v in before.items()}, state_arrays(env.sim, i), f"env {i}"
        )
        assert torch.equal(out["follower", "observation"][i], td_ref["follower", "observation"][i])
    # ... and they go on exactly as in an env that was not reset
    for _ in range(4):
        a = torch.from_numpy(actions(rng, 3))
        for e, t in ((env, out), (ref, td_ref)):
            t.set(("follower", "action"), a)
            e.step(t)
        for i in (0, 2):
            assert torch.equal(
                out["next", "follower", "observation"][i],
                td_ref["next", "follower", "observation"][i],
            )
            assert torch.equal(
                out["next", "follower", "reward"][i], td_ref["next", "follower", "reward"][i]
            )
        out, td_ref = out["next"].clone(), td_ref["next"].clone()


def test_same_seed_same_rollout_bit_for_bit():
    def rollout(env, seed: int):
        env.set_seed(seed)
        torch.manual_seed(0)  # the random policy's actions
        return env.rollout(50, break_when_any_done=False)

    a, b = make(3), make(3)
    r1, r2 = rollout(a, 11), rollout(b, 11)
    assert (r1 == r2).all()
    assert (rollout(a, 11) == r1).all()  # seeding again replays it
    r3 = rollout(b, 12)
    assert not torch.equal(
        r3["next", "follower", "observation"], r1["next", "follower", "observation"]
    )
    # environment i's first episode is seed + i, later ones from default_rng(seed + i)
    np.testing.assert_array_equal(r1["episode_seed"][:, 0, 0].numpy(), [11, 12, 13])
    first_end = int(r1["next", "done"][0, :, 0].nonzero()[0])
    later = int(np.random.default_rng(11).integers(0, 2**31 - 1))
    assert int(r1["episode_seed"][0, first_end + 1, 0]) == later


def test_nan_action_is_rejected_and_changes_nothing():
    env = make(2, seed=0)
    td = env.reset()
    td.set(("follower", "action"), torch.zeros(2, F, 2))
    td = env.step(td)["next"].clone()
    before = snapshot(env.sim)
    bad = torch.zeros(2, F, 2)
    bad[1, 2, 0] = float("nan")
    td.set(("follower", "action"), bad)
    with pytest.raises(ValueError, match=r"action of follower_2 of env 1 must be finite"):
        env.step(td)
    bad[1, 2, 0] = float("inf")
    with pytest.raises(ValueError, match="must be finite"):
        env.step(td)
    assert_unchanged(env.sim, before)
    assert "next" not in td.keys()
    td.set(("follower", "action"), torch.full((2, F, 2), 3.0))  # finite: clipped
    assert torch.isfinite(env.step(td)["next", "follower", "observation"]).all()


def test_step_before_reset_and_after_an_end_without_reset():
    env = make(2, max_episode_steps=3)
    td = env.full_action_spec.zero()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(td)
    td = env.reset()
    for _ in range(3):
        td.set(("follower", "action"), torch.zeros(2, F, 2))
        td = env.step(td)["next"].clone()
    assert td["truncated"].all() and not td["terminated"].any()  # the step limit
    before = snapshot(env.sim)
    td.set(("follower", "action"), torch.zeros(2, F, 2))
    with pytest.raises(RuntimeError, match=r"environments \[0, 1\] are done"):
        env.step(td)
    assert_unchanged(env.sim, before)


def _vector_info(info: dict, key: str) -> np.ndarray:
    """(B, F, ...) of a per-agent key from the vector env's info."""
    return np.stack([info["agents"][f"follower_{k}"][key] for k in range(F)], axis=1)


def _assert_infos(td_group, info: dict, keys=INFO_KEYS) -> None:
    for key in keys:
        got = td_group["info", key].numpy()
        want = _vector_info(info, key).astype(got.dtype).reshape(got.shape)
        np.testing.assert_array_equal(got, want, err_msg=key)


def test_values_equal_the_vector_env_bit_for_bit():
    b, seed, rng = 3, 5, np.random.default_rng(2)
    env = make(b, **NO_CRASH)
    vec = formation_env.make("default", api="vector", num_envs=b, **NO_CRASH)
    env.set_seed(seed)
    td = env.reset()
    vobs, vinfo = vec.reset(seed=seed)
    np.testing.assert_array_equal(td["follower", "observation"].numpy().reshape(b, -1), vobs)
    _assert_infos(td["follower"], vinfo)
    ends = 0
    for _ in range(45):  # two episode ends
        a = actions(rng, b)
        td.set(("follower", "action"), torch.from_numpy(a))
        td, nxt = env.step_and_maybe_reset(td)
        step = td["next"]
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(a.reshape(b, -1))
        np.testing.assert_array_equal(step["follower", "observation"].numpy().reshape(b, -1), vobs)
        np.testing.assert_array_equal(step["terminated"].numpy()[:, 0], vterm)
        np.testing.assert_array_equal(step["truncated"].numpy()[:, 0], vtrunc)
        np.testing.assert_array_equal(step["done"].numpy()[:, 0], vterm | vtrunc)
        np.testing.assert_allclose(
            step["follower", "reward"].numpy()[..., 0].astype(np.float64).mean(axis=1),
            vrew,
            rtol=0,
            atol=1e-6,
        )
        np.testing.assert_array_equal(step["episode_seed"].numpy()[:, 0], vinfo["episode_seed"])
        _assert_infos(step["follower"], vinfo)
        if vterm.any() or vtrunc.any():
            assert (vterm | vtrunc).all(), "the comparison needs every env to end together"
            ends += 1
            # the vector env starts the new episodes on its next step (action ignored)
            vobs, vrew, vterm, vtrunc, vinfo = vec.step(np.zeros((b, F * 2)))
            np.testing.assert_array_equal(
                nxt["follower", "observation"].numpy().reshape(b, -1), vobs
            )
            np.testing.assert_array_equal(nxt["episode_seed"].numpy()[:, 0], vinfo["episode_seed"])
            assert not nxt["done"].any() and not (vterm | vtrunc).any()
            _assert_infos(nxt["follower"], vinfo)
        td = nxt
    assert ends == 2


def test_rewards_equal_the_parallel_env_bit_for_bit():
    rng = np.random.default_rng(3)
    env = make(1, seed=9)
    par = formation_env.make("default", api="parallel", **ONE_S)
    td = env.reset()
    pobs, _ = par.reset(seed=9)
    names = [f"follower_{k}" for k in range(F)]
    for _ in range(25):  # across an episode end
        a = actions(rng, 1)
        td.set(("follower", "action"), torch.from_numpy(a))
        td, nxt = env.step_and_maybe_reset(td)
        pobs, prew, pterm, ptrunc, _ = par.step({n: a[0, k] for k, n in enumerate(names)})
        np.testing.assert_array_equal(
            td["next", "follower", "reward"].numpy()[0, :, 0], np.float32([prew[n] for n in names])
        )
        np.testing.assert_array_equal(
            td["next", "follower", "observation"].numpy()[0], np.stack([pobs[n] for n in names])
        )
        assert bool(td["next", "done"]) == (pterm[names[0]] or ptrunc[names[0]])
        if not par.agents:
            pobs, _ = par.reset()  # the next seed of its generator, as the torchrl env's
            np.testing.assert_array_equal(
                nxt["follower", "observation"].numpy()[0], np.stack([pobs[n] for n in names])
            )
            assert int(nxt["episode_seed"]) == par.episode_seed
        td = nxt


def _message(fn) -> str:
    with pytest.raises(ValueError) as err:
        fn()
    return str(err.value)


@pytest.mark.parametrize("num_envs", [0, -2, 1.5, True, "4"])
def test_bad_num_envs_same_message_as_the_vector_env(num_envs):
    want = _message(lambda: FormationVectorEnv(num_envs, "default"))
    assert _message(lambda: formation_env.make("default", api="torchrl", num_envs=num_envs)) == want


@pytest.mark.parametrize("seed", [-1, 1.5, "7", True, 2**63, [1, 2.5]])
def test_bad_seed_same_message_as_the_vector_env(seed):
    vec = FormationVectorEnv(2, "default", controller=None, **ONE_S)
    want = _message(lambda: vec.reset(seed=seed))
    env = make(2, controller=None)
    env.set_seed(4)
    assert _message(lambda: env.set_seed(seed)) == want
    assert env.reset()["episode_seed"][:, 0].tolist() == [4, 5]  # the bad call changed nothing
    assert _message(lambda: make(2, seed=seed)) == want


def test_other_make_arguments():
    with pytest.raises(ValueError, match="render_mode"):
        make(2, render_mode="human")
    with pytest.raises(ValueError, match="info_level"):
        make(2, info_level="none")
    with pytest.raises(ValueError, match="max_episode_steps"):
        make(2, max_episode_steps=0)
    with pytest.raises(ValueError, match="device applies to api='torchrl'"):
        formation_env.make("default", api="vector", device="cpu")
    env = make(2, device="cpu", render_mode="rgb_array")
    assert env.device == torch.device("cpu")
    td = env.reset()
    assert td.device == torch.device("cpu")
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert make(1).render() is None
    env.close()


def test_missing_torchrl_names_the_integrations_extra(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "torchrl" else real(name, *a)
    )
    with pytest.raises(ImportError, match=r"torchrl.*integrations"):
        formation_env.make("default", api="torchrl", num_envs=2)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torchrl.collectors on import
def test_sync_data_collector_with_a_random_policy():
    try:  # torchrl >= 0.12 (SyncDataCollector before)
        from torchrl.collectors import Collector
    except ImportError:
        from torchrl.collectors import SyncDataCollector as Collector

    env = make(4, seed=0)
    collector = Collector(env, None, frames_per_batch=40, total_frames=120)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 3
    for batch in batches:
        assert batch.batch_size == torch.Size([4, 10])
        assert batch["next", "follower", "reward"].shape == (4, 10, F, 1)
    done = torch.cat([b["next", "done"] for b in batches], dim=1)
    assert done.sum() >= 4  # the 20-step episodes ended and were reset by the collector


def test_vector_info_keys_are_float32_arrays():
    env = make(2, seed=1)
    td = env.reset()
    for key, n in VECTOR_KEYS.items():
        assert td["follower", "info", key].shape == (2, F, n)
        assert td["follower", "info", key].dtype == torch.float32
