"""The separate cost critic of PPO-Lagrangian (training/learning/cost_critic.py): the cost GAE,
the mixed advantages PPO trains on, the critic's checkpoint state, and short runs that
resume bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from resume_cut import assert_same_final_policy, train_whole_and_cut  # noqa: E402  (tests/resume_cut.py)
from stable_baselines3 import PPO  # noqa: E402

import training  # noqa: E402
from training.learning import cost_critic  # noqa: E402
from training.learning import train as train_mod  # noqa: E402
from training.learning.cost_critic import CostCritic, gae, mix_advantages, reward_scale  # noqa: E402
from training.learning.lagrangian import DEFAULTS, CostPrice  # noqa: E402
from training.learning.ppo import load_run_config, make_vec_env, resolve_run_config  # noqa: E402

TINY = Path(training.__file__).resolve().parent / "configs" / "tiny.yaml"


def _scalar_gae(costs, values, starts, last_v, last_done, gamma, lam):
    """The textbook recursion, one environment at a time, written out with scalars."""
    n, m = costs.shape
    out = np.zeros((n, m))
    for e in range(m):
        acc = 0.0
        for t in range(n - 1, -1, -1):
            if t == n - 1:
                keep, nxt = 1.0 - last_done[e], last_v[e]
            else:
                keep, nxt = 1.0 - starts[t + 1, e], values[t + 1, e]
            acc = costs[t, e] + gamma * nxt * keep - values[t, e] + gamma * lam * keep * acc
            out[t, e] = acc
    return out


def test_gae_matches_the_recursion_and_the_plain_sum() -> None:
    rng = np.random.default_rng(3)
    costs = (rng.random((9, 4)) < 0.3).astype(float)
    values = rng.random((9, 4))
    starts = rng.random((9, 4)) < 0.2
    last_v, last_done = rng.random(4), np.array([0.0, 1.0, 0.0, 1.0])
    got = gae(costs, values, starts.astype(float), last_v, last_done, 0.9, 0.8)
    want = _scalar_gae(costs, values, starts, last_v, last_done, 0.9, 0.8)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # gamma = lambda = 1, zero values, one episode: the cost still to come
    plain = gae(costs, np.zeros_like(costs), np.zeros_like(costs), np.zeros(4), np.ones(4), 1, 1)
    np.testing.assert_array_equal(plain, np.cumsum(costs[::-1], axis=0)[::-1])


def test_mixed_advantages() -> None:
    a_r, a_c = np.array([1.0, -2.0, 0.5]), np.array([0.0, 1.0, -1.0])
    mixed = mix_advantages(a_r, a_c, multiplier=3.0, scale=0.5)
    assert mixed.dtype == np.float32
    np.testing.assert_allclose(mixed, (a_r - 1.5 * a_c) / 2.5, rtol=1e-6)
    np.testing.assert_array_equal(mix_advantages(a_r, a_c, 0.0, 1.0), a_r.astype(np.float32))


def test_reward_scale_is_vecnormalize_s() -> None:
    from stable_baselines3.common.vec_env import VecNormalize

    cfg = resolve_run_config(load_run_config(TINY))
    venv = make_vec_env(cfg)
    assert isinstance(venv, VecNormalize)
    venv.ret_rms.var = np.array(4.0)
    assert reward_scale(venv) == pytest.approx(1.0 / np.sqrt(4.0 + venv.epsilon))
    assert reward_scale(None) == 1.0
    venv.norm_reward = False
    assert reward_scale(venv) == 1.0


def _critic(seed: int = 0) -> CostCritic:
    return CostCritic(5, [8, 8], "tanh", lr=1e-2, epochs=2, batch_size=16, seed=seed)


def test_critic_is_seeded_fits_and_round_trips() -> None:
    before = torch.get_rng_state()
    a, b = _critic(), _critic()
    assert torch.equal(before, torch.get_rng_state())  # the global stream is untouched
    x = np.random.default_rng(0).normal(size=(40, 5))
    np.testing.assert_array_equal(a.values(x), b.values(x))
    y = x[:, 0] ** 2
    first = a.fit(x, y)
    for _ in range(30):
        last = a.fit(x, y)
    assert last < first  # it learns the target
    meta, arrays = a.get_state()
    c = _critic()  # the run's seed (it orders the minibatches), other weights and moments:
    c.fit(-x, y + 1.0)
    c.set_state(meta, arrays)
    np.testing.assert_array_equal(c.values(x), a.values(x))
    a.fit(x, y), c.fit(x, y)  # same Adam moments, same minibatch order: same next step
    np.testing.assert_array_equal(c.values(x), a.values(x))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda m, a: a.pop("cost_critic_param_0"), "no cost_critic_param_0"),
        (lambda m, a: a.__setitem__("cost_critic_param_1", np.full(8, np.nan)), "finite"),
        (lambda m, a: a.__setitem__("cost_critic_param_0", np.zeros((3, 3))), "shape"),
        (lambda m, a: m.__setitem__("fits", -1), "fits must be an integer"),
        (lambda m, a: m.__setitem__("adam_slots", 2), "adam_slots must be 0 or 6"),
    ],
)
def test_critic_state_hostile_values_leave_it_unchanged(change, message) -> None:
    a = _critic()
    x = np.ones((4, 5))
    a.fit(x, np.ones(4))
    meta, arrays = a.get_state()
    change(meta, arrays)
    b = _critic(seed=1)
    before = b.values(x)
    with pytest.raises(ValueError, match=message):
        b.set_state(meta, arrays)
    np.testing.assert_array_equal(b.values(x), before)
    assert b.fits == 0


def test_price_with_a_critic_leaves_rewards_alone_and_saves_the_critic() -> None:
    price = CostPrice(3, {**DEFAULTS, "lagrangian": True, "cost_critic": True})
    r = price.penalise(np.ones(3), np.array([0.0, 1.0, 2.0]), np.array([False, True, False]))
    assert r.tolist() == [1.0, 1.0, 1.0] and price.finished == [1.0]
    price.critic = _critic()
    meta, arrays = price.get_state()
    assert "cost_critic_param_0" in arrays
    other = CostPrice(3, {**DEFAULTS, "lagrangian": True, "cost_critic": True})
    other.critic = _critic(seed=5)
    with pytest.raises(ValueError, match="no cost critic"):
        other.set_state({"multiplier": 1.0}, arrays)
    other.set_state(meta, arrays)
    np.testing.assert_array_equal(other.critic.values(np.ones(5)), price.critic.values(np.ones(5)))


def test_config_checks() -> None:
    with pytest.raises(ValueError, match="cost_critic needs constraint.lagrangian"):
        resolve_run_config({"constraint": {"cost_critic": True}})
    with pytest.raises(ValueError, match="constraint.cost_critic_epochs"):
        resolve_run_config({"constraint": {"lagrangian": True, "cost_critic_epochs": 0}})


def _obstacle_config(tmp_path: Path) -> Path:
    """tiny.yaml on obstacle-behind (4 s episodes, collisions do not end them) with the
    cost critic on."""
    cfg = load_run_config(TINY)
    cfg["env"]["scenario"] = "obstacle-behind"
    cfg["env"]["scenario_overrides"] = {
        "sim.duration": 4.0,
        "reward.w_cost": 0.0,
        "termination.on_collision": False,
    }
    cfg["constraint"] = {**DEFAULTS, "lagrangian": True, "cost_critic": True}
    path = tmp_path / "cc.yaml"
    path.write_text(json.dumps(cfg))  # JSON is YAML
    return path


def test_ppo_trains_on_the_mixed_advantages(tmp_path: Path, monkeypatch) -> None:
    """Every policy update sees exactly the advantages the callback mixed, and the critic
    is fitted once per rollout."""
    mixed: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    real_mix, real_train = cost_critic.mix_advantages, PPO.train

    def record_mix(*args, **kwargs):
        mixed.append(real_mix(*args, **kwargs))
        return mixed[-1]

    def record_train(self):
        seen.append(self.rollout_buffer.advantages.copy())
        return real_train(self)

    monkeypatch.setattr(cost_critic, "mix_advantages", record_mix)
    monkeypatch.setattr(PPO, "train", record_train)
    out = tmp_path / "run"
    args = ["--config", str(_obstacle_config(tmp_path)), "--out", str(out), "--no-progress"]
    assert train_mod.main(args) == 0
    assert len(mixed) == len(seen) == 4
    for m, s in zip(mixed, seen, strict=True):
        np.testing.assert_array_equal(m, s)
    state = json.loads((out / "checkpoints" / "rl_model_envstate_1536_steps.json").read_text())
    assert state["env"]["price"]["critic"]["fits"] == 4


def test_cost_critic_run_resumes_bit_for_bit(tmp_path: Path, monkeypatch) -> None:
    whole, cut = train_whole_and_cut(_obstacle_config(tmp_path), tmp_path, monkeypatch)
    assert_same_final_policy(whole, cut)
    name = "rl_model_envstate_1536_steps.npz"
    with np.load(whole / "checkpoints" / name) as x, np.load(cut / "checkpoints" / name) as y:
        keys = [k for k in x.files if k.startswith("cost_critic_")]
        assert keys and all(np.array_equal(x[k], y[k]) for k in keys)
