"""Hostile files and runs: no crash, no hang, nothing lost.

Atomic model and checkpoint saves (a failure names the file and leaves nothing half
written), the run-folder lock, the run config's type and range checks, the sidecar's
VecNormalize path confined to the model's folder, and the small command-line checks (seed
ranges, --episodes 0, --only, obstacle indices, checkpoint retention). SIGINT / SIGTERM of
train, eval and demo: tests/train/test_run_signals.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import assert_no_temporary_files

import training
from formation_env import get_preset
from training import cli
from training.common import atomic, runlock
from training.common.errors import UserError
from training.evaluation import evaluate as evaluate_mod
from training.learning import checkpoints

PACKAGE = Path(training.__file__).resolve().parent
ROOT = PACKAGE.parent
TINY = PACKAGE / "configs" / "tiny.yaml"


def one_line_error(capsys, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith("formation ") and ": error: " in err, err
    for n in needles:
        assert n in err, f"{n!r} not in {err!r}"
    return err


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if an evaluation or a kernel warm-up starts."""
    import formation_env.warmup

    def boom(*args, **kwargs):
        raise AssertionError("work started although the input was bad")

    monkeypatch.setattr(evaluate_mod, "evaluate_many", boom)
    monkeypatch.setattr(formation_env.warmup, "warm_up", boom)


def _tiny_cfg(**train):
    from training.learning.ppo import load_run_config

    cfg = load_run_config(TINY)
    cfg["train"].update(train)
    return cfg


@pytest.fixture(scope="module")
def tiny_model():
    """An untrained PPO on the tiny run's vec env (reset, so it has a state to save)."""
    pytest.importorskip("stable_baselines3")
    from training.learning.ppo import make_model, make_vec_env

    model = make_model(_tiny_cfg(), make_vec_env(_tiny_cfg()))
    model.get_env().reset()
    return model


# ----------------------------------------------------------------- 1. atomic saves
def test_write_atomic_keeps_the_old_file_on_any_failure(tmp_path):
    path = tmp_path / "model.zip"
    path.write_bytes(b"old")

    def disk_full(fh):
        fh.write(b"half a fi")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match=f"^.*cannot write {path}: No space left on device$"):
        atomic.write_atomic(path, disk_full)
    assert path.read_bytes() == b"old"

    def ctrl_c(fh):
        fh.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic.write_atomic(path, ctrl_c)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]
    atomic.write_atomic(path, lambda fh: fh.write(b"new"))
    assert path.read_bytes() == b"new"


def test_a_checkpoint_whose_model_cannot_be_written_names_it_and_leaves_no_zip(
    tiny_model, tmp_path, monkeypatch
):
    from training.learning.train import write_sidecar

    real_save = tiny_model.save

    def disk_full(path, *args, **kwargs):
        real_save(path, *args, **kwargs)  # the whole zip into the temporary file ...
        raise OSError(28, "No space left on device")  # ... then the disk is full

    monkeypatch.setattr(tiny_model, "save", disk_full)
    zip_name = f"rl_model_{tiny_model.num_timesteps}_steps.zip"
    with pytest.raises(OSError, match=f"cannot write .*{zip_name}: No space left on device"):
        checkpoints.save_checkpoint(
            tiny_model, tmp_path, _tiny_cfg(), 0.0, time.time(), write_sidecar
        )
    assert checkpoints.list_checkpoints(tmp_path) == []  # no zip, not even a partial one
    assert_no_temporary_files(tmp_path)


def test_export_and_final_model_are_atomic(tiny_model, tmp_path, monkeypatch):
    from training.learning.train import export_model, write_sidecar

    src = tmp_path / "src.zip"
    atomic.save_model(tiny_model, src)
    write_sidecar(src, _tiny_cfg())
    dst = tmp_path / "out" / "small.zip"
    dst.parent.mkdir()
    dst.write_bytes(b"previous export")
    real_replace = os.replace

    def fail_for_zips(a, b):
        if str(b).endswith(".zip"):
            raise OSError(28, "No space left on device")
        return real_replace(a, b)

    monkeypatch.setattr(os, "replace", fail_for_zips)
    with pytest.raises(OSError, match=f"cannot write {dst}: No space left on device"):
        export_model(src, dst)
    monkeypatch.setattr(os, "replace", real_replace)
    assert dst.read_bytes() == b"previous export"
    assert_no_temporary_files(tmp_path)
    assert export_model(src, dst) == dst and dst.with_suffix(".json").is_file()
    from stable_baselines3 import PPO

    assert PPO.load(dst, device="cpu").num_timesteps == tiny_model.num_timesteps


# ----------------------------------------------------------------- 2. the run lock
def test_a_folder_held_by_a_live_training_is_refused(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from training.learning import train

    out = tmp_path / "run"
    out.mkdir()
    with runlock.acquire(out):  # held by this (live) process
        for extra in ([], ["--resume"]):
            assert (
                train.main(["--config", str(TINY), "--out", str(out), "--no-progress", *extra]) == 2
            )
            one_line_error(
                capsys,
                "--out",
                str(out),
                "in use by another live formation train",
                f"(pid {os.getpid()})",
                "another --out",
            )
    assert sorted(p.name for p in out.iterdir()) == [runlock.LOCK_NAME]  # nothing written


def test_a_lock_left_by_a_dead_process_does_not_block(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from training.common.runlock import acquire; "
            "lock = acquire(sys.argv[1]); print('locked', flush=True); time.sleep(60)",
            str(out),
        ],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(UserError, match=rf"in use by .* \(pid {holder.pid}\)"):
            runlock.acquire(out)
    finally:
        holder.kill()  # SIGKILL: no cleanup of its own runs
        holder.wait(timeout=30)
    assert (out / runlock.LOCK_NAME).read_text().strip() == str(holder.pid)  # stale file
    with runlock.acquire(out) as lock:
        assert lock.held
        assert (out / runlock.LOCK_NAME).read_text().strip() == str(os.getpid())
    with runlock.acquire(out):  # released: taken again
        pass


# ----------------------------------------------------------------- 3. run config checks
@pytest.mark.parametrize(
    "data,message",
    [
        (
            {"policy": {"net_arch": {"pi": [-3]}}},
            "policy.net_arch must be a list of positive integers (layer widths) or a mapping "
            "{pi: [...], vf: [...]} of such lists; got {'pi': [-3]}",
        ),
        ({"policy": {"net_arch": {"pi": [64], "q": [64]}}}, "policy.net_arch must be a list"),
        ({"policy": {"net_arch": [64, 0]}}, "policy.net_arch must be a list"),
        (
            {"policy": {"log_std_init": "abc"}},
            "policy.log_std_init must be a finite number; got 'abc'",
        ),
        ({"policy": {"log_std_init": float("nan")}}, "policy.log_std_init must be a finite number"),
        (
            {"ppo": {"target_kl": "abc"}},
            "ppo.target_kl must be null or a finite number > 0; got 'abc'",
        ),
        ({"ppo": {"target_kl": 0}}, "ppo.target_kl must be null or a finite number > 0; got 0"),
        (
            {"env": {"scenario_overrides": [1, 2]}},
            "env.scenario_overrides must be a mapping of dotted keys to values (e.g. "
            "{sim.duration: 2}); got [1, 2]",
        ),
        ({"ppo": {"gamma": 5}}, "ppo.gamma must be a number in (0, 1]; got 5"),
        ({"ppo": {"gamma": 0}}, "ppo.gamma must be a number in (0, 1]; got 0"),
        ({"ppo": {"gae_lambda": 7}}, "ppo.gae_lambda must be a number in [0, 1]; got 7"),
        ({"ppo": {"use_sde": "maybe"}}, "ppo.use_sde must be true or false; got 'maybe'"),
        (
            {"name": ""},
            "name must be a plain folder name (no path separators; not empty, '.' or '..'); got ''",
        ),
        ({"name": "../.."}, "name must be a plain folder name"),
        ({"name": ".."}, "name must be a plain folder name"),
        ({"name": "."}, "name must be a plain folder name"),
        ({"name": "a/b"}, "name must be a plain folder name"),
        ({"name": 7}, "name must be a plain folder name"),
        ({"seed": 2**32}, "seed must be an integer in [0, 4294967295]; got 4294967296"),
        (
            {"train": {"keep_checkpoints": 0}},
            "train.keep_checkpoints must be null (keep every checkpoint) or an integer >= 1; got 0",
        ),
        (
            {"train": {"device": "gpu"}},
            "train.device must be one of ('cpu', 'auto', 'cuda', 'cuda:N', 'mps'); got 'gpu'",
        ),
        ({"env": {"num_envs": 0}}, "env.num_envs must be an integer >= 1; got 0"),
    ],
)
def test_run_config_fields_are_checked(data, message):
    pytest.importorskip("stable_baselines3")
    from training.learning.ppo import resolve_run_config

    with pytest.raises(ValueError) as info:
        resolve_run_config(data)
    assert str(info.value).startswith(message), str(info.value)
    assert "\n" not in str(info.value)


def test_valid_run_config_values_pass():
    pytest.importorskip("stable_baselines3")
    from training.learning.ppo import resolve_run_config

    cfg = resolve_run_config(
        {
            "name": "my run",
            "ppo": {"gamma": 1, "gae_lambda": 0, "target_kl": 0.02},
            "policy": {"net_arch": [16, 16], "log_std_init": -2},
            "train": {"keep_checkpoints": 2.0, "device": "auto"},
        }
    )
    assert cfg["train"]["keep_checkpoints"] == 2 and isinstance(
        cfg["train"]["keep_checkpoints"], int
    )
    assert resolve_run_config({})["train"]["keep_checkpoints"] is None  # keeps all


def test_cuda_on_a_machine_without_it_is_an_error_not_the_cpu(monkeypatch):
    pytest.importorskip("stable_baselines3")
    import torch

    from training.learning.ppo import resolve_run_config

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for device in ("cuda", "cuda:1"):
        with pytest.raises(
            ValueError,
            match=rf"^train\.device '{device}': CUDA is not "
            r"available on this machine .*use 'cpu'$",
        ):
            resolve_run_config({"train": {"device": device}})


# ----------------------------------------------------------------- 4. sidecars
def _model_with_sidecar(folder: Path, sidecar: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    model = folder / "model.zip"
    model.write_bytes(b"not loaded: the sidecar is refused first")
    (folder / "model.json").write_text(sidecar)
    return model


@pytest.mark.parametrize(
    "name", ["../outside.pkl", str(Path("/etc/passwd")), "sub/../../outside.pkl", "..", 3]
)
def test_sidecar_vecnormalize_must_stay_in_the_model_folder(tmp_path, name, capsys, no_work):
    from training.evaluation.policies import make_policy, read_model_metadata

    (tmp_path / "outside.pkl").write_bytes(b"")
    model = _model_with_sidecar(tmp_path / "m", json.dumps({"vecnormalize": name}))
    side = tmp_path / "m" / "model.json"
    for load in (read_model_metadata, make_policy):
        with pytest.raises(ValueError) as info:
            load(str(model))
        msg = str(info.value)
        assert msg.startswith(
            f"{side}: vecnormalize must name a file inside the model's folder {tmp_path / 'm'}"
        ), msg
        assert msg.endswith(f"(no absolute path, no '..'); got {name!r}"), msg
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                str(model),
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    one_line_error(capsys, str(side), "vecnormalize", "inside the model's folder")


def test_a_link_out_of_the_model_folder_is_refused_and_a_plain_file_accepted(tmp_path):
    from training.evaluation.policies import read_model_metadata, vecnormalize_path

    (tmp_path / "outside.pkl").write_bytes(b"")
    model = _model_with_sidecar(tmp_path / "m", json.dumps({"vecnormalize": "vn.pkl"}))
    assert vecnormalize_path(read_model_metadata(model), model) == tmp_path / "m" / "vn.pkl"
    (tmp_path / "m" / "vn.pkl").symlink_to(tmp_path / "outside.pkl")
    with pytest.raises(ValueError, match="vecnormalize must name a file inside"):
        read_model_metadata(model)


def test_a_sidecar_that_is_not_json_names_the_file(tmp_path, capsys, no_work):
    from training.evaluation.policies import read_model_metadata

    model = _model_with_sidecar(tmp_path, '{"action_mode": "residual",')
    side = tmp_path / "model.json"
    with pytest.raises(
        ValueError,
        match=rf"^{side}: the model's sidecar is not valid JSON "
        r"\(.* at line 1, column \d+\)$",
    ):
        read_model_metadata(model)
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "ppc",
                "--policy",
                str(model),
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    one_line_error(capsys, str(side), "not valid JSON")


# ----------------------------------------------------------------- 5. small CLI items
EVAL = [
    "eval",
    "--policy",
    "zero",
    "--scenario",
    "default",
    "--no-progress",
    "--set",
    "sim.duration=0.1",
]


@pytest.mark.parametrize(
    "seed,episodes,top",
    [(2**63 - 1, 2, 2**63 - 2), (2**63, 1, 2**63 - 1), (2**63 - 10, 16, 2**63 - 16)],
)
def test_eval_seed_range_is_one_line(seed, episodes, top, capsys, no_work):
    assert cli.main([*EVAL, "--seed", str(seed), "--episodes", str(episodes)]) == 2
    one_line_error(capsys, "--seed must be an integer in", f"[0, {top}]", f"got {seed}")


def test_evaluate_refuses_episode_seeds_beyond_64_bits():
    with pytest.raises(
        ValueError,
        match=r"^seed must be an integer in \[0, "
        rf"{2**63 - 2}\] .*; got {2**63 - 1}$",
    ):
        evaluate_mod.evaluate("zero", "default", episodes=2, seed=2**63 - 1)


def test_train_seed_beyond_32_bits_is_refused_before_writing(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from training.learning import train

    out = tmp_path / "out"
    assert (
        train.main(
            ["--config", str(TINY), "--out", str(out), "--seed", "99999999999", "--no-progress"]
        )
        == 2
    )
    one_line_error(capsys, "--seed must be an integer in [0, 4294967295]", "99999999999")
    assert not out.exists()


def test_demo_episodes_0_is_refused_before_warming_up(tmp_path, capsys, no_work):
    out = tmp_path / "demo"
    assert cli.main(["demo", "--episodes", "0", "--out", str(out), "--no-progress"]) == 2
    one_line_error(capsys, "formation demo: error: --episodes must be an integer >= 1; got 0")
    assert not out.exists()
    assert cli.main(["demo", "--seed", "-1", "--out", str(out)]) == 2
    one_line_error(capsys, "--seed must be an integer >= 0; got -1")


def test_a_missing_second_policy_is_found_before_the_first_runs(tmp_path, capsys, no_work):
    missing = tmp_path / "missing.zip"
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "ppc",
                "--policy",
                str(missing),
                "--scenario",
                "default",
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    one_line_error(capsys, "--policy", str(missing), "file not found")


@pytest.mark.parametrize(
    "obstacles,message",
    [
        (
            [{"x": 0, "y": 9, "radius": 1}, {"x": 0, "y": 0, "radius": -1}],
            "obstacles.fixed[1]: obstacle.radius must be a finite number > 0; got -1",
        ),
        (
            [{"x": 0, "y": 9, "radius": 1}, {"x": 0, "y": 0, "rad": 1}],
            "obstacles.fixed[1]: unknown field(s) ['rad']",
        ),
        (
            [{"x": 0, "y": 9, "radius": 1}, {"x": 0, "y": 9, "radius": 1}, 3],
            "obstacles.fixed[2] must be a mapping; got 3",
        ),
    ],
)
def test_obstacle_errors_name_the_obstacle(obstacles, message):
    with pytest.raises(ValueError) as info:
        get_preset("default", **{"obstacles.fixed": obstacles})
    assert str(info.value).startswith(message), str(info.value)


def test_on_path_obstacle_errors_name_the_index(tmp_path, capsys, no_work):
    with pytest.raises(
        ValueError,
        match=r"^obstacles\.on_paths\[1\] must be a follower "
        r"index in \[0, 2\]; got 7$",
    ):
        get_preset("default", **{"obstacles.on_paths": [0, 7]})
    with pytest.raises(
        ValueError,
        match=r"^obstacles\.on_paths\[0\] must be a follower "
        r"index >= 0; got -1$",
    ):
        get_preset("default", **{"obstacles.on_paths": [-1]})
    path = tmp_path / "s.yaml"
    path.write_text(
        "preset: default\nobstacles: {fixed: [{x: 0, y: 9, radius: 1}, {x: 0, y: 0, radius: 0}]}\n"
    )
    assert (
        cli.main(
            [
                "eval",
                "--policy",
                "zero",
                "--scenario",
                str(path),
                "--episodes",
                "1",
                "--no-progress",
            ]
        )
        == 2
    )
    one_line_error(capsys, "s.yaml", "obstacles.fixed[1]", "radius", "> 0")


def _fake_checkpoint(out: Path, steps: int, complete: bool = True) -> None:
    for p in checkpoints.checkpoint_files(out, steps)[: 4 if complete else 3]:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")


def test_prune_keeps_the_newest_complete_checkpoints(tmp_path):
    for steps in (10, 20, 30, 40):
        _fake_checkpoint(tmp_path, steps)
    _fake_checkpoint(tmp_path, 5, complete=False)  # incomplete ones are left alone
    assert checkpoints.prune_checkpoints(tmp_path, None) == []
    assert len(checkpoints.complete_checkpoints(tmp_path)) == 4
    assert checkpoints.prune_checkpoints(tmp_path, 2) == [10, 20]
    assert [s for s, _ in checkpoints.list_checkpoints(tmp_path)] == [5, 30, 40]
    left = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert not [n for n in left if "_10_" in n or "_20_" in n], left  # every file of them
    assert checkpoints.prune_checkpoints(tmp_path, 5) == []


def test_keep_checkpoints_deletes_older_ones_after_a_new_one_is_written(
    tiny_model, tmp_path, monkeypatch
):
    from training.learning.train import write_sidecar

    cfg = _tiny_cfg(keep_checkpoints=1)
    start = tiny_model.num_timesteps
    try:
        for steps in (start, start + 384):
            monkeypatch.setattr(tiny_model, "num_timesteps", steps)
            checkpoints.save_checkpoint(tiny_model, tmp_path, cfg, 0.0, time.time(), write_sidecar)
    finally:
        monkeypatch.undo()
    assert [s for s, _ in checkpoints.complete_checkpoints(tmp_path)] == [start + 384]
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == sorted(
        p.name for p in checkpoints.checkpoint_files(tmp_path, start + 384)
    )
