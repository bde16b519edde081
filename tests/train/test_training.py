"""Training pipeline: tiny run -> loadable model + sidecar, zero residual == PPC,
fixed-seed determinism, interrupt + resume bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402

import training  # noqa: E402
from formation_env.core import FormationSim  # noqa: E402
from formation_env.presets import get_preset  # noqa: E402
from training.learning import train as train_mod  # noqa: E402
from training.learning.ppo import load_run_config, make_model, make_vec_env, resolve_run_config  # noqa: E402

PACKAGE = Path(training.__file__).resolve().parent  # the installed package (CI: the wheel)
TINY = PACKAGE / "configs" / "tiny.yaml"
ROLLOUT = 4 * 3 * 32  # tiny.yaml: num_envs x followers x n_steps


def _train(out: Path, *extra: str) -> None:
    assert train_mod.main(["--config", str(TINY), "--out", str(out), "--no-progress", *extra]) == 0


def _params(path: Path) -> dict[str, torch.Tensor]:
    return PPO.load(path, device="cpu").policy.state_dict()


def _same_params(a: Path, b: Path) -> bool:
    pa, pb = _params(a), _params(b)
    return pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    """Two rollouts of the tiny config, never interrupted."""
    out = tmp_path_factory.mktemp("ref")
    _train(out, "--timesteps", str(2 * ROLLOUT))
    return out


def test_tiny_run_gives_loadable_model_sidecar_and_records(reference_run: Path) -> None:
    out = reference_run
    model = PPO.load(out / "final_model.zip", device="cpu")
    assert model.num_timesteps == 2 * ROLLOUT
    obs = np.zeros((5, model.observation_space.shape[0]), np.float32)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (5, 2)
    side = json.loads((out / "final_model.json").read_text())
    assert side == {
        "action_mode": "residual",
        "controller": "ppc",
        "scenario": "default",
        "scenario_overrides": {"sim.duration": 2.0},
    }
    cfg = load_run_config(out / "config.yaml")
    assert cfg["train"]["total_timesteps"] == 2 * ROLLOUT and cfg["seed"] == 0
    info = json.loads((out / "run_info.json").read_text())
    assert {"stable_baselines3", "torch", "git", "formation_env"} <= set(info)
    seg = [json.loads(x) for x in (out / "segments.jsonl").read_text().splitlines()]
    assert len(seg) == 1 and seg[0]["timesteps_end"] == 2 * ROLLOUT
    assert seg[0]["wall_clock_s"] > 0 and seg[0]["env_steps_per_s"] > 0
    assert list((out / "tb").rglob("events.out.tfevents*"))
    steps = [s for s, _ in train_mod.list_checkpoints(out)]
    assert steps == [ROLLOUT, 2 * ROLLOUT]
    for s in steps:  # every checkpoint has its sidecar
        assert (out / "checkpoints" / f"rl_model_{s}_steps.json").exists()


def test_fixed_seed_run_is_deterministic(reference_run: Path, tmp_path: Path) -> None:
    _train(tmp_path, "--timesteps", str(2 * ROLLOUT))
    assert _same_params(reference_run / "final_model.zip", tmp_path / "final_model.zip")


def test_interrupted_run_resumes_bit_for_bit(
    reference_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_save = train_mod.save_checkpoint

    def save_then_crash(model, *args, **kwargs):
        real_save(model, *args, **kwargs)
        raise KeyboardInterrupt("simulated interruption after the first checkpoint")

    monkeypatch.setattr(train_mod, "save_checkpoint", save_then_crash)
    assert (
        train_mod.main(
            [
                "--config",
                str(TINY),
                "--out",
                str(tmp_path),
                "--no-progress",
                "--timesteps",
                str(2 * ROLLOUT),
            ]
        )
        == 130
    )  # one line, no traceback
    monkeypatch.setattr(train_mod, "save_checkpoint", real_save)
    partial = json.loads((tmp_path / "summary_interrupted.json").read_text())
    assert partial["checkpoint_timesteps"] == ROLLOUT and partial["signal"] == "SIGINT"
    assert not (tmp_path / "summary.json").exists()
    assert [s for s, _ in train_mod.list_checkpoints(tmp_path)] == [ROLLOUT]
    assert not (tmp_path / "final_model.zip").exists()
    # resume (with or without --config) and extend to 2N
    assert (
        train_mod.main(
            ["--resume", "--out", str(tmp_path), "--no-progress", "--timesteps", str(2 * ROLLOUT)]
        )
        == 0
    )
    model = PPO.load(tmp_path / "final_model.zip", device="cpu")
    assert model.num_timesteps == 2 * ROLLOUT
    assert [s for s, _ in train_mod.list_checkpoints(tmp_path)] == [ROLLOUT, 2 * ROLLOUT]
    # nothing lost: weights, optimiser, counters, env episodes, RNGs all continued
    assert _same_params(reference_run / "final_model.zip", tmp_path / "final_model.zip")
    ref = PPO.load(reference_run / "final_model.zip", device="cpu")
    assert model._n_updates == ref._n_updates
    opt_a = model.policy.optimizer.state_dict()["state"]
    opt_b = ref.policy.optimizer.state_dict()["state"]
    assert all(torch.equal(opt_a[k]["exp_avg"], opt_b[k]["exp_avg"]) for k in opt_a)
    seg = [json.loads(x) for x in (tmp_path / "segments.jsonl").read_text().splitlines()]
    assert seg[-1]["resumed"] and seg[-1]["timesteps_start"] == ROLLOUT
    assert not (tmp_path / "summary_interrupted.json").exists()  # stale once finished
    # and extend a finished run: N -> 2N -> 3N
    assert (
        train_mod.main(
            [
                "--resume",
                "--config",
                str(TINY),
                "--out",
                str(tmp_path),
                "--no-progress",
                "--timesteps",
                str(3 * ROLLOUT),
            ]
        )
        == 0
    )
    assert PPO.load(tmp_path / "final_model.zip").num_timesteps == 3 * ROLLOUT


def test_resume_refuses_changed_hyper_parameters(reference_run: Path, tmp_path: Path) -> None:
    changed = tmp_path / "changed.yaml"
    changed.write_text(TINY.read_text().replace("learning_rate: 3.0e-4", "learning_rate: 1.0e-3"))
    assert train_mod.main(["--resume", "--config", str(changed), "--out", str(reference_run)]) == 2
    # a fresh run must not overwrite an existing one
    assert train_mod.main(["--config", str(TINY), "--out", str(reference_run)]) == 2


def test_unknown_config_key_raises() -> None:
    with pytest.raises(ValueError, match="ppo.n_step"):
        resolve_run_config({"ppo": {"n_step": 8}})
    with pytest.raises(ValueError, match="action_mode"):
        resolve_run_config({"env": {"action_mode": "velocity"}})


def _tiny_cfg(**policy):
    cfg = load_run_config(TINY)
    cfg["normalize"]["reward"] = False
    cfg["env"]["num_envs"] = 2
    cfg["policy"].update(policy)
    return cfg


def _rollout_vec(cfg, actions_fn, steps: int):
    env = make_vec_env(cfg)
    obs = env.reset()
    traj = [obs.copy()]
    for _ in range(steps):
        obs, rew, done, _ = env.step(actions_fn(obs))
        traj += [
            obs.copy(),
            rew.copy(),
            env.sim.state.followers.copy(),
            env.sim.state.applied_torque.copy(),
        ]
    return traj


def _rollout_ppc(cfg, steps: int):
    """The reference: the bare simulator with the PPC inner loop and zero action, the way
    ``formation eval --policy ppc`` runs it."""
    scen = get_preset(
        cfg["env"]["scenario"], **cfg["env"]["scenario_overrides"], **{"action.mode": "residual"}
    )
    b = cfg["env"]["num_envs"]
    sim = FormationSim(scen, batch_size=b, controller="ppc")
    f = scen.num_followers
    obs = sim.reset(cfg["env"]["seed"] + np.arange(b))
    traj = [obs.reshape(b * f, -1).copy()]
    for _ in range(steps):
        out = sim.step(np.zeros((b, f, 2)))
        traj += [
            out.observation.reshape(b * f, -1).copy(),
            out.reward.reshape(-1).astype(np.float32),
            sim.state.followers.copy(),
            sim.state.applied_torque.copy(),
        ]
    return traj


def _identical(a, b) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_zero_residual_reproduces_ppc_bit_for_bit() -> None:
    cfg = _tiny_cfg()
    steps = 30  # < 40 steps of a 2 s episode: no auto-reset inside
    ppc = _rollout_ppc(cfg, steps)
    zero = _rollout_vec(cfg, lambda o: np.zeros((o.shape[0], 2), np.float32), steps)
    assert _identical(ppc, zero)
    # a residual policy with a zero-initialised action mean starts exactly at the PPC
    model = make_model(cfg, make_vec_env(cfg))
    acts = model.predict(np.asarray(ppc[0]), deterministic=True)[0]
    assert np.array_equal(acts, np.zeros_like(acts))
    learned = _rollout_vec(cfg, lambda o: model.predict(o, deterministic=True)[0], steps)
    assert _identical(ppc, learned)


def test_default_initialised_policy_is_not_the_ppc() -> None:
    """Without zero_init_action_mean, SB3's orthogonal init (gain 0.01) gives small but
    non-zero deterministic actions, so the fresh policy is *not* the PPC."""
    cfg = _tiny_cfg(zero_init_action_mean=False)
    model = make_model(cfg, make_vec_env(cfg))
    steps = 10
    acts = model.predict(np.asarray(_rollout_ppc(cfg, 0)[0]), deterministic=True)[0]
    assert np.abs(acts).max() > 0
    learned = _rollout_vec(cfg, lambda o: model.predict(o, deterministic=True)[0], steps)
    assert not _identical(_rollout_ppc(cfg, steps), learned)


def test_zero_init_still_learns_and_actions_stay_in_bounds() -> None:
    cfg = _tiny_cfg()
    model = make_model(cfg, make_vec_env(cfg))
    assert torch.count_nonzero(model.policy.action_net.weight) == 0
    model.learn(ROLLOUT // 2)  # 2 envs: one rollout of 2 x 3 x 32
    assert torch.count_nonzero(model.policy.action_net.weight) > 0  # gradients reach it
    obs = np.random.default_rng(0).normal(size=(64, model.observation_space.shape[0]))
    a, _ = model.predict(obs.astype(np.float32), deterministic=False)
    assert np.all(np.abs(a) <= 1.0)


def test_export_is_small_and_predicts_the_same(reference_run: Path, tmp_path: Path) -> None:
    src = reference_run / "final_model.zip"
    dst = train_mod.export_model(src, tmp_path / "small.zip")
    assert dst.stat().st_size < src.stat().st_size
    assert json.loads(dst.with_suffix(".json").read_text())["controller"] == "ppc"
    a, b = PPO.load(src, device="cpu"), PPO.load(dst, device="cpu")
    obs = (
        np.random.default_rng(1).normal(size=(16, a.observation_space.shape[0])).astype(np.float32)
    )
    assert np.array_equal(
        a.predict(obs, deterministic=True)[0], b.predict(obs, deterministic=True)[0]
    )


def test_every_shipped_model_loads_and_runs_its_task() -> None:
    """Each model in training/models/ loads through its sidecar (action mode, inner
    controller, interface overrides), is listed in selection.json with the task it was
    selected on, and runs a short episode of that task; all together stay under 5 MB."""
    from formation_env.tasks import get_task
    from training.evaluation.evaluate import evaluate
    from training.evaluation.policies import read_model_metadata

    models = PACKAGE / "models"
    zips = sorted(models.glob("*.zip"))
    if not zips:
        pytest.skip("no shipped model")
    assert sum(p.stat().st_size for p in models.iterdir()) < 5_000_000
    selection = json.loads((models / "selection.json").read_text())
    task_of = {v["shipped"]: task for task, v in selection["tasks"].items()}
    assert sorted(task_of) == [p.name for p in zips]
    for path in zips:
        side = read_model_metadata(path)
        assert side["action_mode"] in ("residual", "reference", "torque")
        r = evaluate(
            str(path),
            get_task(task_of[path.name]).config(),
            episodes=1,
            seed=0,
            overrides={"sim.duration": 0.5},
        )
        assert r["action_mode"] == side["action_mode"] and r["episodes"] == 1
        assert np.isfinite(r["torque_rms"]) and r["diverged_episodes"] == 0
    for path in sorted(models.glob("offset_*.json")):  # the calibrated constant offsets
        task = json.loads(path.read_text())["task"]
        r = evaluate(
            str(path), get_task(task).config(), episodes=1, seed=0, overrides={"sim.duration": 0.5}
        )
        assert r["action_mode"] == "reference" and np.isfinite(r["torque_rms"])


@pytest.mark.parametrize(
    "key,value",
    [
        ("vecnormalize.ret_rms.var", np.ones(7)),  # another run's layout
        ("vecnormalize.returns", np.full(12, np.nan)),
        ("vecnormalize.ret_rms.var", -np.ones(())),
    ],
)
def test_a_checkpoint_with_bad_normalisation_statistics_is_skipped(
    reference_run: Path, tmp_path: Path, capsys, key, value
) -> None:
    """VecNormalize statistics of the wrong shape, not finite or negative are refused at
    load (naming the array), so the resume takes the checkpoint before instead of failing
    mid-training."""
    import shutil

    from formation_env.state_io import write_npz

    run = tmp_path / "run"
    shutil.copytree(reference_run, run)
    state = run / "checkpoints" / f"rl_model_envstate_{2 * ROLLOUT}_steps.npz"
    with np.load(state) as data:
        arrays = {k: data[k] for k in data.files}
    if key == "vecnormalize.returns":
        value = np.full(arrays[key].shape, np.nan)
    arrays[key] = value
    write_npz(state, arrays)
    capsys.readouterr()
    args = ["--resume", "--out", str(run), "--no-progress", "--timesteps", str(2 * ROLLOUT)]
    assert train_mod.main(args) == 0
    err = capsys.readouterr().err
    assert f"skipping checkpoint rl_model_{2 * ROLLOUT}_steps.zip" in err and key in err
    seg = [json.loads(x) for x in (run / "segments.jsonl").read_text().splitlines()]
    assert seg[-1]["timesteps_start"] == ROLLOUT


def test_resume_falls_back_to_the_newest_checkpoint_that_loads(
    reference_run: Path, tmp_path: Path, capsys
) -> None:
    """A truncated newest checkpoint is skipped with a warning naming it; the run continues
    from the one before, and reaches the uninterrupted run's weights."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(reference_run, run)
    steps = [s for s, _ in train_mod.list_checkpoints(run)]
    assert steps == [ROLLOUT, 2 * ROLLOUT]
    newest = run / "checkpoints" / f"rl_model_{2 * ROLLOUT}_steps.zip"
    newest.write_bytes(newest.read_bytes()[:100])  # truncated
    assert not list((run / "checkpoints").glob("*.pkl"))  # no pickled env state
    capsys.readouterr()
    assert (
        train_mod.main(
            ["--resume", "--out", str(run), "--no-progress", "--timesteps", str(2 * ROLLOUT)]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert f"skipping checkpoint rl_model_{2 * ROLLOUT}_steps.zip" in err
    seg = [json.loads(x) for x in (run / "segments.jsonl").read_text().splitlines()]
    assert seg[-1]["timesteps_start"] == ROLLOUT
    assert _same_params(reference_run / "final_model.zip", run / "final_model.zip")
