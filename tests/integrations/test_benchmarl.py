r"""The BenchMARL tasks shipped in the package (formation_env/integrations/benchmarl.py):
every task of formation_env.tasks is a member, its env (the native TorchRL env) passes
``check_env_specs`` with the specs BenchMARL reads, configs and YAML files replace the
defaults' fields, seeds come from the training range, and tiny MAPPO and IPPO experiments
run to completion on CPU, writing only under tmp_path.

Skips without ``benchmarl``. BenchMARL 1.5.2 pins torchrl < 0.12 (the py311 lock has
torchrl 0.15), so CI runs it in its own leg ``benchmarl`` (torchrl 0.11.1), which fails if
it skips. By hand, in a separate venv::

    python3 -m venv /tmp/bmvenv
    /tmp/bmvenv/bin/pip install -e ".[benchmarl,dev]" -c .ci/locks/benchmarl.txt
    /tmp/bmvenv/bin/pytest tests/integrations/test_benchmarl.py \
        tests/integrations/test_torchrl_env.py
"""

from __future__ import annotations

import json
import math
import pickle

import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.algorithms import IppoConfig, MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from formation_env.integrations.benchmarl import (  # noqa: E402
    EXPERIMENT_SEED_STRIDE,
    FormationTask,
    FormationTaskClass,
    get_task,
    task_config,
)
from formation_env.tasks import TASKS, TRAIN_SEED  # noqa: E402

# BenchMARL 1.5.2 builds torchrl 0.11's SyncDataCollector, which warns of its removal
pytestmark = pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated")


def test_every_task_is_a_member_with_its_settings_as_config():
    assert {m.task_name for m in FormationTask} == set(TASKS)
    for member in FormationTask:
        task = member.get_from_yaml()
        assert isinstance(task, FormationTaskClass)
        assert task == member.get_task() == get_task(member.task_name) == get_task(member.name)
        formation = TASKS[member.task_name]
        assert task.config == {
            "preset": formation.preset,
            "overrides": formation.settings(),
            "controller": "ppc",
            "info_level": "minimal",
            "max_steps": None,
            "seed_offset": TRAIN_SEED,
            "render": False,
        }
        assert task.config == task_config(member.task_name)
        assert task.supports_continuous_actions() and not task.supports_discrete_actions()
        assert task.has_state() and task.env_name() == "formation_env"
    assert pickle.loads(pickle.dumps(get_task("faults-heavy"))) == get_task("faults-heavy")
    with pytest.raises(ValueError, match="faults-heavy"):
        get_task("faults")


@pytest.mark.parametrize("member", list(FormationTask), ids=lambda m: m.task_name)
def test_env_passes_check_env_specs_with_benchmarl_specs(member):
    task = member.get_from_yaml()
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    check_env_specs(env)
    cfg = TASKS[member.task_name].config()
    f, n = cfg.num_followers, env.sim.obs_size
    assert env.batch_size == torch.Size([2]) and env.config == cfg
    assert task.group_map(env) == {"follower": [f"follower_{i}" for i in range(f)]}
    assert task.max_steps(env) == cfg.sim.max_steps
    assert set(task.observation_spec(env).keys(True, True)) == {("follower", "observation")}
    assert task.observation_spec(env)["follower", "observation"].shape == (f, n)
    assert task.state_spec(env)["state"].shape == (f * n,)
    assert set(task.state_spec(env).keys(True, True)) == {"state"}
    assert task.action_spec(env)["follower", "action"].shape == (f, 2)
    assert set(task.info_spec(env)["follower", "info"].keys()) == set(env.info_keys)
    assert task.action_mask_spec(env) is None and not task.has_render(env)


def test_episode_seeds_come_from_the_training_range():
    task = get_task("default", {"max_steps": 5})
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=2, device="cpu")()
    td = env.reset()
    first = TRAIN_SEED + 2 * EXPERIMENT_SEED_STRIDE
    assert td["episode_seed"].flatten().tolist() == [first, first + 1, first + 2]
    assert task.max_steps(env) == 5
    td = env.rollout(5, break_when_any_done=False)
    assert bool(td["next", "truncated"][:, -1].all())


def test_seed_stride_is_the_training_cli_one():
    from training.learning.train import SEED_STRIDE

    assert EXPERIMENT_SEED_STRIDE == SEED_STRIDE


def test_config_and_yaml_replace_the_defaults_fields(tmp_path):
    path = tmp_path / "task.yaml"
    path.write_text(
        "defaults:\n  - formation_env_faults_heavy_config\n  - _self_\n"
        "max_steps: 40\ninfo_level: full\n"
        "overrides:\n  sim.duration: 5.0\n"
    )
    task = FormationTask.FAULTS_HEAVY.get_from_yaml(str(path))
    assert task.config == {
        **task_config("faults-heavy"),
        "max_steps": 40,
        "info_level": "full",
        "overrides": {"sim.duration": 5.0},
    }
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=None, device="cpu")()
    assert env.config.sim.duration == 5.0 and env.max_steps == 40 and env.info_level == "full"
    assert task.max_steps(env) == 40
    with pytest.raises(ValueError, match="unknown task config fields"):
        get_task("default", {"max_cycles": 10})
    with pytest.raises(ValueError, match="info_level"):
        get_task("default", {"info_level": "some"})
    with pytest.raises(ValueError, match="max_steps"):
        get_task("default", {"max_steps": 0})
    with pytest.raises(ValueError):
        get_task("default", {"overrides": {"sim.duration": -1.0}})
    with pytest.raises(ValueError, match="lacks the fields"):
        FormationTaskClass("custom", {"max_steps": 10})
    custom = FormationTaskClass("custom", {"preset": "obstacles", "overrides": {}})
    assert custom.config["controller"] == "ppc"
    with pytest.raises(ValueError, match="continuous actions only"):
        get_task("default").get_env_fun(1, False, 0, "cpu")


def tiny_config(save_folder, evaluation: bool) -> ExperimentConfig:
    """One iteration of 200 frames (2 envs x 100 steps), CPU, no loggers, all files under
    ``save_folder``."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_iters, cfg.max_n_frames = 1, None
    cfg.on_policy_collected_frames_per_batch = 200
    cfg.on_policy_n_envs_per_worker = 2
    cfg.on_policy_minibatch_size, cfg.on_policy_n_minibatch_iters = 100, 2
    cfg.evaluation, cfg.evaluation_interval, cfg.evaluation_episodes = evaluation, 200, 2
    cfg.render, cfg.loggers = False, []
    cfg.create_json = evaluation  # the evaluation is logged only with a logger or the json
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
    cfg.save_folder = str(save_folder)
    return cfg


def test_mappo_experiment_runs_on_faults_heavy(tmp_path, monkeypatch):
    """50-step episodes (two per environment in the iteration) and a 2-episode evaluation,
    whose returns land in BenchMARL's json."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "runs"
    out.mkdir()
    exp = Experiment(
        task=FormationTask.FAULTS_HEAVY.get_task({"max_steps": 50}),
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=tiny_config(out, evaluation=True),
    )
    assert exp.state_spec is not None  # the centralised critic reads "state"
    exp.run()
    assert exp.n_iters_performed == 1 and exp.total_frames == 200
    assert math.isfinite(exp.mean_return)
    (folder,) = out.iterdir()
    data = json.loads((folder / f"{folder.name}.json").read_text())
    returns = data["formation_env"]["faults_heavy"]["mappo"]["seed_0"]["absolute_metrics"]
    assert all(math.isfinite(r) for r in returns["follower_return"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]


@pytest.mark.filterwarnings("ignore:No episode terminated this iteration")
def test_ippo_experiment_runs_on_faults_heavy(tmp_path, monkeypatch):
    """The task's own configuration (800-step episodes: none ends in the iteration)."""
    monkeypatch.chdir(tmp_path)
    exp = Experiment(
        task=FormationTask.FAULTS_HEAVY.get_from_yaml(),
        algorithm_config=IppoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=tiny_config(tmp_path, evaluation=False),
    )
    exp.run()
    assert exp.n_iters_performed == 1 and exp.total_frames == 200
