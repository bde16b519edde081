"""``sb3``: the SB3 vec env (steps/s) and the share of PPO training wall time spent in the
env, on the default training config of training/learning/ppo.py."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from training.benchmarks.common import gc_off, log, paths, ppc_available, table, with_engine
from training.benchmarks.repeats import cell


def _timed_vec_env(venv: Any) -> Any:
    """A VecEnvWrapper that accumulates the wall time spent in reset/step_async/step_wait."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Timed(VecEnvWrapper):
        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.env_time = 0.0

        def reset(self) -> Any:
            t0 = time.perf_counter()
            obs = self.venv.reset()
            self.env_time += time.perf_counter() - t0
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            t0 = time.perf_counter()
            self.venv.step_async(actions)
            self.env_time += time.perf_counter() - t0

        def step_wait(self) -> Any:
            t0 = time.perf_counter()
            out = self.venv.step_wait()
            self.env_time += time.perf_counter() - t0
            return out

    return Timed(venv)


def _env_rates(venv: Any, label: str, num_envs: int, quick: bool) -> dict[str, Any]:
    """Steps/s of the vec env alone with zero actions."""
    venv.reset()
    zeros = np.zeros((venv.num_envs, 2), np.float32)
    steps = 30 if quick else 120
    venv.step(zeros)
    with gc_off():
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(zeros)
        wall = time.perf_counter() - t0
    return {
        "path": label,
        "num_envs": num_envs,
        "followers": venv.num_followers,
        "vec_steps_per_s": steps / wall,
        "env_steps_per_s": steps * num_envs / wall,
        "timesteps_per_s": steps * venv.num_envs / wall,
    }


def _ppo_share(venv: Any, cfg: dict[str, Any], ppo_kwargs: dict[str, Any]) -> dict[str, Any]:
    """A short PPO run on ``venv`` (training.learning.ppo's model builder), the env's time measured
    under VecNormalize: one rollout + update after a warm-up one."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from training.learning.ppo import make_model

    timed = _timed_vec_env(venv)
    train_env = (
        VecNormalize(timed, norm_obs=False, norm_reward=True, gamma=cfg["ppo"]["gamma"])
        if cfg["normalize"]["reward"]
        else timed
    )
    torch.set_num_threads(int(cfg["train"]["torch_threads"]))
    model = make_model({**cfg, "ppo": ppo_kwargs}, train_env)
    total = int(ppo_kwargs["n_steps"]) * venv.num_envs
    model.learn(total_timesteps=total)  # warm-up: first-call costs of torch and SB3
    timed.env_time = 0.0
    t0 = time.perf_counter()
    model.learn(total_timesteps=total, reset_num_timesteps=False)  # one rollout + update
    learn = time.perf_counter() - t0
    return {
        "ppo_timesteps": total,
        "ppo_wall_s": learn,
        "ppo_env_s": timed.env_time,
        "env_share_of_training": timed.env_time / learn,
        "ppo_timesteps_per_s": total / learn,
    }


def run(quick: bool = False) -> dict[str, Any]:
    """FormationSB3VecEnv steps/s, and the env's share of a short PPO run's wall time on
    the default training config (training/learning/ppo.py DEFAULTS: default scenario, residual
    mode with the PPC, 64 formations x 3 followers, PPO n_steps 256, batch 4096, 5 epochs;
    --quick: n_steps 64)."""
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        return {"available": False, "note": "stable-baselines3/torch not installed (train extra)"}
    from formation_env.adapters.sb3 import FormationSB3VecEnv
    from training.learning.ppo import resolve_run_config

    cfg = dict(resolve_run_config({}))
    env_cfg = cfg["env"]
    controller = env_cfg["controller"] if ppc_available() else None
    num_envs = int(env_cfg["num_envs"])
    ppo_kwargs = dict(cfg["ppo"])
    if quick:
        ppo_kwargs["n_steps"] = 64
    rows = []
    for label, fast in paths():
        venv = FormationSB3VecEnv(
            env_cfg["scenario"],
            num_envs=num_envs,
            controller=controller,
            seed=int(env_cfg["seed"]),
            **{"action.mode": env_cfg["action_mode"]},
        )
        with_engine(venv, fast, controller)
        row = _env_rates(venv, label, num_envs, quick)
        row.update(_ppo_share(venv, cfg, ppo_kwargs))
        rows.append(row)
        log(
            f"  sb3 {label}: {row['env_steps_per_s']:.0f} env steps/s, env share "
            f"{row['env_share_of_training']:.2f}"
        )
        del venv
    return {
        "available": True,
        "controller": controller,
        "scenario": env_cfg["scenario"],
        "action_mode": env_cfg["action_mode"],
        "n_steps": ppo_kwargs["n_steps"],
        "batch_size": ppo_kwargs["batch_size"],
        "n_epochs": ppo_kwargs["n_epochs"],
        "torch_threads": int(cfg["train"]["torch_threads"]),
        "rows": rows,
    }


def markdown(res: dict[str, Any]) -> str:
    if not res.get("available"):
        return f"SB3: {res.get('note')}"
    return "\n".join(
        [
            f"### SB3 vec env and PPO (scenario {res['scenario']}, {res['action_mode']} "
            f"mode, controller {res['controller']}, PPO n_steps {res['n_steps']}, "
            f"batch {res['batch_size']}, {res['n_epochs']} epochs, torch threads "
            f"{res['torch_threads']})",
            "",
            table(
                [
                    "path",
                    "formations",
                    "env steps/s",
                    "SB3 timesteps/s",
                    "PPO timesteps/s",
                    "env share of PPO wall time",
                ],
                [
                    [
                        r["path"],
                        r["num_envs"],
                        *[
                            cell(r, k)
                            for k in (
                                "env_steps_per_s",
                                "timesteps_per_s",
                                "ppo_timesteps_per_s",
                                "env_share_of_training",
                            )
                        ],
                    ]
                    for r in res["rows"]
                ],
            ),
        ]
    )
