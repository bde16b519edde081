"""MAPPO / IPPO through BenchMARL (training/learning/marl.py) and the exported actor as a policy of
``formation eval`` (training/evaluation/marl_policy.py).

Torch only (every leg with torch): a policy file written here by hand loads, acts as its
network says, runs in ``formation eval``, and every malformed file is refused with the
field named; the ``train`` command's argument errors. With BenchMARL (CI's ``benchmarl``
leg): tiny MAPPO (with an evaluation) and IPPO runs of the ``train`` command end to end
(200 frames, 2 environments), the export, the exported action equal to BenchMARL's
deterministic action on real observations, and ``formation eval`` of the export.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from training import cli  # noqa: E402
from training.evaluation import marl_policy  # noqa: E402
from training.evaluation.policies import make_policy  # noqa: E402
from training.learning import marl  # noqa: E402

pytestmark = [
    pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated"),
    pytest.mark.filterwarnings("ignore:No episode terminated this iteration"),
    pytest.mark.filterwarnings("ignore::training.common.config_diff.TrainingConfigWarning"),
]

TASK = "faults-heavy"
TINY = [
    "--frames",
    "200",
    "--frames-per-batch",
    "200",
    "--envs",
    "2",
    "--minibatch-size",
    "100",
    "--minibatch-iters",
    "2",
]
"""One iteration of 200 frames (2 environments x 100 steps), 2 minibatches of 100."""


def obs_size(task: str = TASK) -> int:
    from formation_env.core import FormationSim
    from formation_env.tasks import get_task

    return FormationSim(get_task(task).config(), batch_size=1, controller="ppc").obs_size


def synthetic(folder: Path, hidden: tuple[int, ...] = (16, 8), **changes: Any) -> Path:
    """A policy file and its weights written by hand (a random Tanh MLP for the task);
    ``changes`` replace fields of the JSON (None: the field is left out)."""
    n = obs_size()
    sizes = [n, *hidden, 4]
    torch.manual_seed(0)
    layers: list[Any] = []
    for i in range(len(sizes) - 1):
        layers += [torch.nn.Linear(sizes[i], sizes[i + 1]), torch.nn.Tanh()]
    net = torch.nn.Sequential(*layers[:-1])
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), folder / "policy.pt")
    data = {
        "kind": "marl-mlp",
        "version": 1,
        "weights": "policy.pt",
        "action_mode": "residual",
        "controller": "ppc",
        "task": TASK,
        "task_config": {
            "preset": TASK,
            "overrides": {"termination.on_collision": False},
            "controller": "ppc",
        },
        "scenario_overrides": {},
        "observation_size": n,
        "network": {
            "input_size": n,
            "hidden_sizes": list(hidden),
            "output_size": 4,
            "activation": "tanh",
        },
        "action": {"rule": "tanh-of-loc", "low": -1.0, "high": 1.0},
    }
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    (folder / "policy.json").write_text(json.dumps(data))
    return folder / "policy.json"


def by_hand(path: Path, obs: np.ndarray) -> np.ndarray:
    """The documented rule, computed here: tanh of the first half of the output, clamped
    to +-(1 - 1e-6)."""
    state = torch.load(path.parent / "policy.pt", weights_only=True)
    x = torch.as_tensor(obs, dtype=torch.float32)
    k = 0
    while f"{2 * k}.weight" in state:
        x = x @ state[f"{2 * k}.weight"].T + state[f"{2 * k}.bias"]
        k += 1
        if f"{2 * k}.weight" in state:
            x = torch.tanh(x)
    return x[..., :2].tanh().clamp(-(1 - 1e-6), 1 - 1e-6).numpy().astype(np.float64)


def test_a_policy_file_loads_and_acts_as_its_network(tmp_path):
    path = synthetic(tmp_path / "p")
    spec = make_policy(str(path))
    assert spec.action_mode == "residual" and spec.controller == "ppc"
    assert spec.scenario_overrides == {} and spec.training_config is not None
    assert spec.training_config.action.mode == "residual"
    obs = np.random.default_rng(0).uniform(-3, 3, (5, 3, obs_size())).astype(np.float32)
    assert spec.act is not None
    a = spec.act(obs)
    assert a.shape == (5, 3, 2) and a.dtype == np.float64
    assert np.all(np.abs(a) < 1.0)
    np.testing.assert_allclose(a, by_hand(path, obs), atol=1e-6)
    np.testing.assert_array_equal(a, spec.act(obs))  # deterministic
    # shared parameters: a follower's action depends on its own observation only
    swapped = obs[:, ::-1].copy()
    np.testing.assert_array_equal(spec.act(swapped), a[:, ::-1])
    with pytest.raises(ValueError, match=r"the evaluated scenario gives \(5, 3, 7\)"):
        spec.act(obs[..., :7])


def test_formation_eval_runs_a_policy_file(tmp_path, capsys):
    path = synthetic(tmp_path / "p")
    out = tmp_path / "res.json"
    argv = ["eval", "--policy", str(path), "--policy", "ppc", "--task", TASK]
    argv += ["--episodes", "1", "--set", "sim.duration=0.5", "--no-progress"]
    assert cli.main(argv + ["--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    mine, ppc = doc["results"]
    assert mine["policy"] == str(path) and mine["action_mode"] == "residual"
    assert mine["controller"] == "ppc" and mine["task"] == TASK
    for key in ("success_rate", "slot_error_rms", "robot_collision_episodes"):
        assert key in mine and key in ppc
    assert np.isfinite(mine["torque_variation"]) and np.isfinite(mine["bearing_error_rms"])
    assert str(path) in capsys.readouterr().out


def _state(hidden: tuple[int, ...], n: int) -> dict[str, Any]:
    sizes = [n, *hidden, 4]
    return {
        **{f"{2 * k}.weight": torch.zeros(sizes[k + 1], sizes[k]) for k in range(len(sizes) - 1)},
        **{f"{2 * k}.bias": torch.zeros(sizes[k + 1]) for k in range(len(sizes) - 1)},
    }


REFUSALS = [
    ({"kind": "constant-offset"}, "not a marl-mlp policy file"),
    ({"version": 2}, "version 2; this reader reads version 1"),
    ({"network": None}, r"lacks the key\(s\) \['network'\]"),
    ({"task": "faults"}, "task must be one of"),
    ({"action_mode": "steer"}, "action_mode must be one of"),
    ({"action_mode": "reference"}, "action_mode 'reference' is not the task's"),
    ({"controller": "nope"}, "controller: unknown controller"),
    ({"observation_size": 29}, "observation_size 29 is not the network's input_size"),
    ({"weights": "../policy.pt"}, "weights must name a file in the policy file's folder"),
    ({"weights": "/tmp/policy.pt"}, "weights must name a file in the policy file's folder"),
    ({"scenario_overrides": {"sim.duration": 5.0}}, "interface fields only"),
    ({"action": {"rule": "loc-clip"}}, "action.rule must be 'tanh-of-loc'"),
    ({"action": {"rule": "tanh-of-loc", "low": -2.0}}, r"action bounds must be \[-1, 1\]"),
]


@pytest.mark.parametrize("changes,message", REFUSALS, ids=lambda v: str(v)[:40])
def test_a_malformed_policy_file_is_refused_naming_the_field(tmp_path, changes, message):
    path = synthetic(tmp_path / "p", **changes)
    with pytest.raises(ValueError, match=message) as info:
        marl_policy.read_policy_file(path)
    assert str(path) in str(info.value)
    if "kind" not in changes:  # what formation eval loads (another kind: another reader)
        with pytest.raises(ValueError, match=message):
            make_policy(str(path))


def test_network_fields_and_the_task_observation_size_are_checked(tmp_path):
    n = obs_size()
    net = {"input_size": n, "hidden_sizes": [16, 8], "output_size": 4, "activation": "tanh"}
    cases = [
        ({**net, "activation": "swish"}, "network.activation must be one of"),
        ({**net, "output_size": 2}, "network.output_size must be 4"),
        ({**net, "hidden_sizes": [16, 0]}, "network.hidden_sizes must be a list"),
        ({k: v for k, v in net.items() if k != "activation"}, "network lacks the key"),
    ]
    for network, message in cases:
        path = synthetic(tmp_path / "n", network=network)
        with pytest.raises(ValueError, match=message):
            make_policy(str(path))
    # a task config whose env has another observation size than the network's input
    wide = {
        "preset": TASK,
        "overrides": {"termination.on_collision": False, "sensing.max_obstacles": 5},
        "controller": "ppc",
    }
    path = synthetic(tmp_path / "w", task_config=wide)
    with pytest.raises(ValueError, match=f"takes observations of {n} features, but task"):
        make_policy(str(path))


def test_weights_that_do_not_match_are_refused(tmp_path):
    n = obs_size()
    path = synthetic(tmp_path / "p")
    torch.save(_state((32, 8), n), path.parent / "policy.pt")
    with pytest.raises(ValueError, match=r"shapes do not match.*0\.weight \(32, 30\)"):
        make_policy(str(path))
    state = _state((16, 8), n)
    del state["4.bias"]
    state["6.weight"] = torch.zeros(4, 4)
    torch.save(state, path.parent / "policy.pt")
    with pytest.raises(ValueError, match=r"missing \['4.bias'\], unexpected \['6.weight'\]"):
        make_policy(str(path))
    state = _state((16, 8), n)
    state["0.bias"][0] = float("nan")
    torch.save(state, path.parent / "policy.pt")
    with pytest.raises(ValueError, match="non-finite weights"):
        make_policy(str(path))
    torch.save({"0.weight": object()}, path.parent / "policy.pt")  # weights_only refuses it
    with pytest.raises(ValueError, match="not a torch state dict"):
        make_policy(str(path))
    (path.parent / "policy.pt").unlink()
    with pytest.raises(ValueError, match="weights file .* not found"):
        make_policy(str(path))


def test_formation_eval_reports_a_bad_policy_file_in_one_line(tmp_path, capsys):
    path = synthetic(tmp_path / "p", version=7)
    argv = ["eval", "--policy", str(path), "--task", TASK, "--episodes", "1", "--no-progress"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "version 7; this reader reads version 1" in err and len(err.strip().splitlines()) == 1


def test_a_marl_policy_file_is_no_base_policy(tmp_path):
    """A base policy is a reference-mode baseline; the residual MARL policy is refused."""
    from training.evaluation import base_policy

    path = synthetic(tmp_path / "p")
    data = json.loads(path.read_text())
    with pytest.raises(ValueError, match="kind must be one of"):
        base_policy.check(data)
    with pytest.raises(ValueError, match="env.base_policy: kind must be one of"):
        base_policy.resolve(str(path))  # a path too, not only embedded content


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--task", "faults"], "--task: unknown task 'faults'"),
        (["--frames", "0"], "--frames must be an integer >= 1"),
        (["--frames", "100"], "--frames 100 is less than one batch"),
        (["--envs", "3"], "--frames-per-batch 200 must be a multiple of --envs 3"),
        (["--minibatch-size", "400"], "--minibatch-size 400 exceeds --frames-per-batch"),
        (["--eval-interval", "300"], "--eval-interval must be 0 or a multiple"),
        (["--seed", "-1"], "--seed must be an integer >= 0"),
        (["--set", "action.mode"], "--set expects KEY=VALUE"),
        (["--set", "reward.w_slot=-1"], "--set: reward.w_slot"),
        (["--set", "action.mode=steer"], "--set: action.mode"),
    ],
)
def test_train_arguments_are_checked_naming_the_flag(tmp_path, capsys, extra, message):
    argv = ["train", "--task", TASK, "--algorithm", "mappo", "--seed", "0"]
    argv += ["--out", str(tmp_path / "run"), *TINY, *extra]
    assert marl.main(argv) == 2
    assert message in capsys.readouterr().err


def test_train_refuses_an_out_that_is_a_file_or_a_finished_run(tmp_path, capsys):
    base = ["train", "--task", TASK, "--algorithm", "ippo", "--seed", "0", *TINY]
    (tmp_path / "file").write_text("")
    assert marl.main([*base, "--out", str(tmp_path / "file")]) == 2
    assert "--out: " in capsys.readouterr().err
    synthetic(tmp_path / "done")
    assert marl.main([*base, "--out", str(tmp_path / "done")]) == 2
    assert "already holds policy.json" in capsys.readouterr().err


def test_train_without_benchmarl_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "benchmarl", None)  # import benchmarl fails
    argv = ["train", "--task", TASK, "--algorithm", "mappo", "--seed", "0", *TINY]
    assert marl.main([*argv, "--out", str(tmp_path / "run")]) == 2
    assert "needs BenchMARL: pip install 'formation-env[benchmarl]'" in capsys.readouterr().err


# ---- with BenchMARL (CI's benchmarl leg) -------------------------------------------------


@pytest.fixture(scope="module")
def mappo_run(tmp_path_factory) -> tuple[Path, Any]:
    """``python -m training.learning.marl train`` of MAPPO (one 200-frame iteration and a 2-episode
    evaluation) run in-process: (its --out folder, the trained Experiment)."""
    pytest.importorskip("benchmarl")
    root = tmp_path_factory.mktemp("marl")
    out = root / "run"
    built: list[Any] = []
    real = marl.build_experiment

    def keep(args):
        built.append(real(args))
        return built[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(root)
        mp.setattr(marl, "build_experiment", keep)
        argv = ["train", "--task", TASK, "--algorithm", "mappo", "--seed", "3"]
        argv += ["--out", str(out), *TINY, "--eval-interval", "200", "--eval-episodes", "2"]
        assert marl.main(argv) == 0
    assert sorted(p.name for p in root.iterdir()) == ["run"]  # nothing written elsewhere
    return out, built[0]


def test_batch_flag_defaults_are_benchmarls():
    pytest.importorskip("benchmarl")
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    for field, value in marl.BENCHMARL_DEFAULTS.items():
        assert getattr(cfg, field) == value, field


def test_train_writes_benchmarls_output_and_the_export(mappo_run):
    out, exp = mappo_run
    data = json.loads((out / "policy.json").read_text())
    assert data["kind"] == "marl-mlp" and data["version"] == 1
    assert data["algorithm"] == "mappo" and data["seed"] == 3 and data["frames"] == 200
    assert data["frames_collected"] == 200 and data["iterations"] == 1
    assert data["task"] == TASK and data["action_mode"] == "residual"
    assert data["task_config"] == dict(exp.task.config) and data["controller"] == "ppc"
    assert data["network"] == {
        "input_size": obs_size(),
        "hidden_sizes": [256, 256],
        "output_size": 4,
        "activation": "tanh",
    }
    assert data["observation_size"] == obs_size() and data["num_followers"] == 3
    assert data["wall_time_s"] > 0 and data["export_check"]["equal"]
    assert data["git_commit"] is None or len(data["git_commit"]) == 40
    assert data["git_dirty"] in (True, False, None)
    nd = data["benchmarl"]["non_default"]
    assert nd["algorithm"] == {} and nd["model"] == {} and nd["critic_model"] == {}
    assert nd["experiment"]["max_n_frames"] == {"value": 200, "default": 3_000_000}
    assert nd["experiment"]["loggers"]["value"] == ["csv"]
    assert set(nd["experiment"]) == {
        "max_n_frames",
        "on_policy_collected_frames_per_batch",
        "on_policy_n_envs_per_worker",
        "on_policy_minibatch_size",
        "on_policy_n_minibatch_iters",
        "evaluation_interval",
        "evaluation_episodes",
        "loggers",
        "save_folder",
        "checkpoint_at_end",
    }
    state = torch.load(out / "policy.pt", weights_only=True)
    assert sorted(state) == ["0.bias", "0.weight", "2.bias", "2.weight", "4.bias", "4.weight"]
    folder = out / data["benchmarl"]["experiment_folder"]
    assert folder.is_dir() and (folder / "config.pkl").is_file()
    assert list(folder.rglob("*.json")) and list((folder / "checkpoints").glob("*.pt"))


def test_the_exported_action_is_benchmarls_deterministic_action(mappo_run):
    """On observations of a rollout of the task (3 environments, 12 steps, episode seeds
    unseen in training), BenchMARL's policy module under ExplorationType.DETERMINISTIC
    (its evaluation's setting) and the exported policy give the same actions, bit for
    bit; the stochastic policy differs (the comparison is not vacuous)."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    out, exp = mappo_run
    act = make_policy(str(out / "policy.json")).act
    assert act is not None
    env = exp.task.get_env_fun(num_envs=3, continuous_actions=True, seed=9, device="cpu")()
    with set_exploration_type(ExplorationType.RANDOM):  # wander off the deterministic path
        td = env.rollout(12, policy=exp.policy, break_when_any_done=False)
    observations = td["follower", "observation"]  # (3, 12, F, n)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for t in range(observations.shape[1]):
            obs = observations[:, t].contiguous()
            batch = TensorDict({"follower": {"observation": obs}}, batch_size=[3])
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                ref = exp.policy(batch.clone())["follower", "action"]
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                noisy = exp.policy(batch.clone())["follower", "action"]
            mine = act(obs.numpy())
            assert mine.shape == tuple(ref.shape) == (3, 3, 2)
            np.testing.assert_array_equal(mine, ref.numpy().astype(np.float64))
            assert not np.array_equal(mine, noisy.numpy().astype(np.float64))
    finally:
        torch.set_num_threads(threads)


def test_formation_eval_runs_the_exported_policy(mappo_run, tmp_path):
    out, _ = mappo_run
    res = tmp_path / "res.json"
    argv = ["eval", "--policy", str(out / "policy.json"), "--task", TASK, "--episodes", "2"]
    argv += ["--set", "sim.duration=1", "--no-progress", "--json", str(res)]
    assert cli.main(argv) == 0
    (r,) = json.loads(res.read_text())["results"]
    assert r["action_mode"] == "residual" and r["controller"] == "ppc" and r["episodes"] == 2
    for key in ("success_rate", "slot_error_rms", "distance_error_rms", "torque_variation"):
        assert r[key] is not None, key
    assert [e["seed"] for e in r["per_episode"]] == [r["seed"], r["seed"] + 1]


def test_ippo_train_command_end_to_end(tmp_path, monkeypatch, capsys):
    pytest.importorskip("benchmarl")
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--task", TASK, "--algorithm", "ippo", "--seed", "0"]
    assert marl.main([*argv, "--out", "run", *TINY, "--eval-interval", "0"]) == 0
    data = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert data["algorithm"] == "ippo" and data["export_check"]["equal"]
    assert data["benchmarl"]["non_default"]["experiment"]["evaluation"]["value"] is False
    assert "policy: run/policy.json" in capsys.readouterr().out
    assert make_policy(str(tmp_path / "run" / "policy.json")).action_mode == "residual"


def test_batch_flags_left_out_take_the_defaults_of_the_algorithms_family():
    base = ["train", "--task", TASK, "--seed", "0", "--frames", "6000", "--out", "x"]
    parse = marl.build_parser().parse_args
    off = marl.with_defaults(parse([*base, "--algorithm", "masac"]))
    assert (off.minibatch_size, off.minibatch_iters) == (128, 1000)  # off_policy_* defaults
    on = marl.with_defaults(parse([*base, "--algorithm", "mappo"]))
    assert (on.minibatch_size, on.minibatch_iters) == (400, 45)  # on_policy_* defaults
    given = marl.with_defaults(parse([*base, "--algorithm", "masac", "--minibatch-size", "64"]))
    assert given.minibatch_size == 64 and given.frames_per_batch == 6000
    assert marl.batch_fields("masac")["minibatch_iters"] == "off_policy_n_optimizer_steps"
    assert marl.batch_fields("ippo")["minibatch_iters"] == "on_policy_n_minibatch_iters"


def test_masac_trains_off_policy_and_exports_its_actor(tmp_path, monkeypatch, capsys):
    pytest.importorskip("benchmarl")
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--task", TASK, "--algorithm", "masac", "--seed", "0", "--out", "run"]
    # a training batch larger than one collection is refused on-policy only
    assert (
        marl.main(
            [
                *argv,
                *TINY[:-4],
                "--minibatch-size",
                "300",
                "--minibatch-iters",
                "2",
                "--eval-interval",
                "0",
            ]
        )
        == 0
    )
    data = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert data["algorithm"] == "masac" and data["export_check"]["equal"]
    changed = data["benchmarl"]["non_default"]["experiment"]
    assert changed["off_policy_train_batch_size"]["value"] == 300
    assert changed["off_policy_n_optimizer_steps"]["value"] == 2
    assert changed["off_policy_memory_size"]["value"] == 200  # capped at the run's frames
    assert not any(k.startswith("on_policy_") for k in changed)
    assert "policy: run/policy.json" in capsys.readouterr().out
    assert make_policy(str(tmp_path / "run" / "policy.json")).action_mode == "residual"


def test_the_reference_interface_through_set_is_recorded_and_evaluated(tmp_path, monkeypatch):
    pytest.importorskip("benchmarl")
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--task", TASK, "--algorithm", "mappo", "--seed", "0", "--out", "run"]
    argv += [*TINY, "--eval-interval", "0", "--set", "action.mode=reference"]
    argv += ["--set", "action.reference_distance=0.2", "--set", "reward.w_slot=1.0"]
    assert marl.main(argv) == 0
    data = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert data["action_mode"] == "reference" and data["export_check"]["equal"]
    assert data["task_config"]["overrides"]["reward.w_slot"] == 1.0  # trained on it
    # the interface is imposed at evaluation, the reward is not
    assert data["scenario_overrides"] == {"action.reference_distance": 0.2}
    spec = make_policy(str(tmp_path / "run" / "policy.json"))
    assert spec.action_mode == "reference" and spec.controller == "ppc"
    res = tmp_path / "eval.json"
    args = ["eval", "--task", TASK, "--policy", "run/policy.json", "--episodes", "2"]
    assert cli.main([*args, "--set", "sim.duration=1.0", "--json", str(res), "--no-gif"]) == 0
    (r,) = json.loads(res.read_text())["results"]
    assert r["action_mode"] == "reference" and r["episodes"] == 2
