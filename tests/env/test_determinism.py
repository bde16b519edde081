"""Determinism: an episode depends only on (config, seed, actions), bit for bit, whatever
the batch it runs in, partial resets around it, or the env wrapper used."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from conftest import NOISY, TestController, assert_same_state, short, state_arrays

import formation_env
from formation_env.core import FormationSim
from formation_env.scenario import sample_batch


def noisy_config(preset: str = "faults-heavy", **extra):
    """Random faults, obstacles, disturbance, uncertainty, sensing noise and message loss:
    every source of randomness on."""
    return short(preset, **{**NOISY, **extra})


def same(a, b) -> bool:
    """Bit-for-bit equality of nested dicts/lists/arrays/scalars (NaN equal to NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return (
            type(a) is type(b)
            and len(a) == len(b)
            and all(same(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return (
            a.shape == b.shape
            and a.dtype == b.dtype
            and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
        )
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return type(a) is type(b) and a == b


def pz_episode(seed: int, action_seed: int = 0, preset: str = "faults-heavy"):
    env = formation_env.parallel_env(
        noisy_config(preset, **{"sim.duration": 1.0}), controller=TestController()
    )
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    record = [(obs, infos)]
    while env.agents:
        actions = {a: rng.uniform(-0.3, 0.3, 2).astype(np.float32) for a in env.agents}
        record.append(env.step(actions))
    return record


def test_same_seed_bit_identical_episode():
    a, b = pz_episode(11), pz_episode(11)
    assert len(a) == len(b) == 21
    for k, (x, y) in enumerate(zip(a, b, strict=True)):
        assert same(x, y), f"step {k} differs"
    # the infos really carry the episode (faults, events)
    assert any(inf["fault_active"] for rec in a[1:] for inf in rec[4].values())
    assert not same(a[1][0], a[2][0])


def test_different_seeds_differ():
    a, b = pz_episode(11), pz_episode(12)
    assert not same(a[0][0], b[0][0])  # initial observations
    assert not same(a[-1][4], b[-1][4])
    # and the same seed with different actions differs only after the first step
    c = pz_episode(11, action_seed=1)
    assert same(a[0], c[0]) and not same(a[1][0], c[1][0])


def test_reset_reproduces_episode_after_playing():
    env = formation_env.parallel_env(noisy_config(), controller=TestController())
    first, _ = env.reset(seed=5)
    for _ in range(7):
        env.step({a: np.full(2, 0.2, np.float32) for a in env.agents})
    again, _ = env.reset(seed=5)
    assert same(first, again)
    # unseeded resets continue a sequence fixed by the last seed
    seq1 = [env.reset()[0] for _ in range(3)]
    env.reset(seed=5)
    seq2 = [env.reset()[0] for _ in range(3)]
    assert same(seq1, seq2)
    assert not same(seq1[0], seq1[1])


def actions_for(seed: int, n: int, f: int = 3) -> np.ndarray:
    return np.random.default_rng(1000 + seed).uniform(-0.4, 0.4, (n, f, 2))


def run_alone(cfg, seed: int, actions: np.ndarray) -> dict[str, np.ndarray]:
    sim = FormationSim(cfg, batch_size=1, controller=TestController())
    sim.reset([seed])
    for a in actions:
        sim.step(a[None])
    return state_arrays(sim, 0)


@pytest.mark.parametrize("preset", ["faults-heavy", "large"])
def test_batch_independence(preset):
    cfg = noisy_config(preset)
    seeds = [3, 8, 13]
    n = 15
    f = cfg.num_followers
    acts = np.stack([actions_for(s, n, f) for s in seeds], axis=1)  # (n, B, F, 2)
    sim = FormationSim(cfg, batch_size=len(seeds), controller=TestController())
    sim.reset(seeds)
    for a in acts:
        sim.step(a)
    for b, seed in enumerate(seeds):
        assert_same_state(state_arrays(sim, b), run_alone(cfg, seed, acts[:, b]), f"env {b}")
    # and the environments really are different
    assert not np.array_equal(sim.state.followers[0], sim.state.followers[1])


def test_batch_independence_with_partial_resets():
    cfg = noisy_config(**{"sim.duration": 1.0})  # 20 steps: env truncations mid-run
    seeds = [3, 8, 13]
    n1, n2 = 9, 6
    f = cfg.num_followers
    sim = FormationSim(cfg, batch_size=3, controller=TestController())
    sim.reset(seeds)
    first = np.stack([actions_for(s, n1 + n2, f) for s in seeds], axis=1)
    for a in first[:n1]:
        sim.step(a)
    # reset env 1 only, with a new seed; envs 0 and 2 continue untouched
    obs = sim.reset([21], mask=np.array([False, True, False]))
    alone = FormationSim(cfg, batch_size=1, controller=TestController())
    np.testing.assert_array_equal(obs[1], alone.reset([21])[0])
    second = first[n1:].copy()
    second[:, 1] = actions_for(21, n2, f)
    for a in second:
        sim.step(a)
    assert_same_state(state_arrays(sim, 0), run_alone(cfg, 3, first[:, 0]), "env 0")
    assert_same_state(state_arrays(sim, 2), run_alone(cfg, 13, first[:, 2]), "env 2")
    assert_same_state(state_arrays(sim, 1), run_alone(cfg, 21, second[:, 1]), "env 1 (reset)")
    # the controller was reset for env 1 only
    assert sim.controller.resets[-1].tolist() == [False, True, False]


def test_reset_with_full_length_seed_array_and_mask():
    cfg = noisy_config()
    sim = FormationSim(cfg, batch_size=3, controller=None)
    sim.reset([1, 2, 3])
    before = state_arrays(sim)
    sim.reset([7, 8, 9], mask=np.array([False, True, False]))  # B seeds: the masked one used
    after = state_arrays(sim)
    assert sim.state.episode.seeds.tolist() == [1, 8, 3]
    for key in before:
        np.testing.assert_array_equal(before[key][[0, 2]], after[key][[0, 2]], err_msg=key)


def test_sampling_streams_are_independent_per_family():
    """Changing the fault model does not shift the other per-seed draws."""
    a = sample_batch(short("default"), np.array([4, 5]))
    b = sample_batch(short("faults-heavy"), np.array([4, 5]))
    np.testing.assert_array_equal(a.followers, b.followers)
    np.testing.assert_array_equal(a.leader_pose, b.leader_pose)
    np.testing.assert_array_equal(a.disturbance.phase, b.disturbance.phase)
    for key in a.true_params:
        np.testing.assert_array_equal(a.true_params[key], b.true_params[key])
    assert not np.array_equal(a.followers[0], a.followers[1])


def test_copy_and_pickle_continue_identically():
    cfg = noisy_config()
    sim = FormationSim(cfg, batch_size=2, controller=TestController())
    sim.reset([1, 2])
    for a in actions_for(0, 5, 3):
        sim.step(np.stack([a, -a]))
    twin = copy.deepcopy(sim)
    thawed = pickle.loads(pickle.dumps(sim))
    for a in actions_for(1, 5, 3):
        for s in (sim, twin, thawed):
            s.step(np.stack([a, a]))
    assert_same_state(state_arrays(sim), state_arrays(twin), "deepcopy")
    assert_same_state(state_arrays(sim), state_arrays(thawed), "pickle")


def test_vector_env_matches_single_env():
    from formation_env.adapters.gymnasium_env import FormationTrackingEnv, FormationVectorEnv

    cfg = noisy_config()
    vec = FormationVectorEnv(3, cfg, controller=None)
    vobs, info = vec.reset(seed=40)
    assert info["episode_seed"].tolist() == [40, 41, 42]
    singles = [FormationTrackingEnv(cfg, controller=None) for _ in range(3)]
    sobs = [e.reset(seed=40 + b)[0] for b, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    rng = np.random.default_rng(0)
    for _ in range(10):
        act = rng.uniform(-1, 1, (3, 6)).astype(np.float32)
        vo, vr, vt, vtr, _ = vec.step(act)
        for b, e in enumerate(singles):
            o, r, t, tr, _ = e.step(act[b])
            np.testing.assert_array_equal(vo[b], o)
            assert vr[b] == r and vt[b] == t and vtr[b] == tr


def autoreset_seeds(reset_seed) -> list[int]:
    from formation_env.adapters.gymnasium_env import FormationVectorEnv

    vec = FormationVectorEnv(2, short(**{"sim.duration": 0.1}), controller=None)
    vec.reset(seed=reset_seed)
    for _ in range(3):  # truncation at step 2, the next episodes start at step 3 (NEXT_STEP)
        vec.step(np.zeros((2, 6), np.float32))
    return vec.sim.state.episode.seeds.tolist()


def test_vector_env_autoreset_seeds_follow_an_int_seed():
    a, b = autoreset_seeds(5), autoreset_seeds(5)
    assert a == b and a != [5, 6]


def test_vector_env_autoreset_seeds_follow_a_list_seed():
    assert autoreset_seeds([5, 6]) == autoreset_seeds([5, 6])
