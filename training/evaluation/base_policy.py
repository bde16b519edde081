"""A learned residual on top of a calibrated baseline: the action the env receives is
``clip(base(obs) + a, -1, 1)``.

A run config may name a policy file of ``formation calibrate`` (a constant offset or an
integral loop on the reference, :data:`training.evaluation.policies.POLICY_FILE_KINDS`) as
``env.base_policy``. The learned policy's action ``a`` (in [-1, 1], per follower) is then
added to that baseline's action on the same observation, and the sum is clipped to the
action range. With ``policy.zero_init_action_mean`` the fresh policy *is* the baseline,
bit for bit, so training starts on the strongest rung of the ladder instead of at the
bare PPC, and a learned policy that does not beat its base is visibly no better than it.

The base runs on the observation only (both kinds are stateless obs -> action maps), so
the composition is again a function of what a follower senses. The policy file's content
is embedded in the run config when the config is read (:func:`resolve`), then in the
saved model's sidecar (:func:`training.learning.ppo.sidecar`), so a model carries its base and
evaluates the same wherever it is copied. The base's interface (its ``action.*``
scenario overrides: the offset band, the rate limits, the command) is the run's: a run
``action.*`` override that differs from it is an error naming the key.

Arrays: observations (N, n) or (B, F, n) float, actions of the same leading shape with a
last axis of 2.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]


def resolve(value: Any, where: str = "env.base_policy") -> dict[str, Any] | None:
    """A run config's ``env.base_policy`` -> the checked policy-file content (None stays
    None). A string is a path to the policy file (relative paths are tried from the
    current directory, then from the repository root); a mapping is content embedded
    earlier. ValueError naming ``where`` otherwise."""
    if value is None:
        return None
    if isinstance(value, (str, Path)):
        path = Path(value)
        if not path.is_absolute() and not path.is_file() and (REPO_ROOT / path).is_file():
            path = REPO_ROOT / path
        if not path.is_file():
            raise ValueError(f"{where}: policy file {str(value)!r} not found")
        from training.evaluation.policies import read_policy_file

        data, _ = read_policy_file(path)
        return check({k: v for k, v in data.items() if k != "calibration"}, where)
    if isinstance(value, Mapping):
        return check(value, where)
    raise ValueError(
        f"{where} must be null, a policy file path or its content; got {type(value).__name__}"
    )


def check(data: Mapping[str, Any], where: str = "base_policy") -> dict[str, Any]:
    """Embedded policy-file content, checked by its kind's own reader (ValueError naming
    ``where``)."""
    import importlib

    from training.evaluation.policies import POLICY_FILE_KINDS

    kind = data.get("kind")
    if kind not in POLICY_FILE_KINDS:
        raise ValueError(f"{where}: kind must be one of {sorted(POLICY_FILE_KINDS)}; got {kind!r}")
    module = importlib.import_module(POLICY_FILE_KINDS[str(kind)])
    return dict(module.check_policy_data(dict(data), where))


def actions(data: Mapping[str, Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The base's obs -> action map of checked content."""
    import importlib

    from training.evaluation.policies import POLICY_FILE_KINDS

    return importlib.import_module(POLICY_FILE_KINDS[str(data["kind"])]).policy_actions(data)


def interface_overrides(
    data: Mapping[str, Any] | None, run_overrides: Mapping[str, Any]
) -> dict[str, Any]:
    """The base's ``action.*`` interface (its file's overrides; the command defaults to
    ``offset``), which the run must share exactly: the base's actions are in units of the
    band and rates it was calibrated with. ValueError naming the key when ``run_overrides``
    sets an ``action.*`` field to anything else, or one the base left at the scenario's
    value."""
    if data is None:
        return {}
    base = {"action.reference_command": "offset", **dict(data.get("scenario_overrides") or {})}
    for key, val in run_overrides.items():
        if not str(key).startswith("action."):
            continue
        if key not in base:
            raise ValueError(
                f"env.scenario_overrides.{key}: the base policy was calibrated "
                "with the scenario's value; drop the override or recalibrate"
            )
        if json.dumps(val) != json.dumps(base[key]):
            raise ValueError(
                f"env.scenario_overrides.{key} = {val!r} contradicts the base "
                f"policy's interface ({key} = {base[key]!r})"
            )
    return base


def composed(
    learned: Callable[[np.ndarray], np.ndarray], data: Mapping[str, Any]
) -> Callable[[np.ndarray], np.ndarray]:
    """obs -> clip(base(obs) + learned(obs), -1, 1)."""
    base = actions(data)

    def act(obs: np.ndarray) -> np.ndarray:
        return np.clip(base(obs) + learned(obs), -1.0, 1.0)

    return act


def wrap(venv: Any, data: Mapping[str, Any] | None) -> Any:
    """``venv`` (a per-follower SB3 VecEnv, observations (N, n)) with the base's action
    added to every action; ``venv`` itself when there is no base."""
    if data is None:
        return venv
    from stable_baselines3.common.vec_env import VecEnvWrapper

    base = actions(data)

    class BaseActionVecEnv(VecEnvWrapper):
        """Adds the base policy's action on the latest observation to each action."""

        def __init__(self, inner: Any) -> None:
            super().__init__(inner)
            self.last_obs: np.ndarray | None = None

        def reset(self) -> np.ndarray:
            self.last_obs = np.asarray(self.venv.reset())
            return self.last_obs

        def step_async(self, acts: np.ndarray) -> None:
            if self.last_obs is None:  # resumed from a checkpoint: SB3 kept its own
                from training.learning.ppo import base_env  # observation, not ours

                sim = base_env(self.venv).sim
                self.last_obs = sim.observation().reshape(self.num_envs, -1)
            a = np.asarray(acts, dtype=np.float64)
            self.venv.step_async(np.clip(base(self.last_obs) + a, -1.0, 1.0).astype(acts.dtype))

        def step_wait(self):  # type: ignore[no-untyped-def]
            obs, rewards, dones, infos = self.venv.step_wait()
            self.last_obs = np.asarray(obs)
            return obs, rewards, dones, infos

    return BaseActionVecEnv(venv)


__all__ = ["actions", "check", "composed", "interface_overrides", "resolve", "wrap"]
