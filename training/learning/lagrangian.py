"""PPO-Lagrangian on the environment's constraint cost: a learned price per violation.

A run config's ``constraint`` section turns it on::

    constraint:
      lagrangian: true
      cost_limit: 0.0        # allowed violation-steps per follower-episode (d)
      multiplier_init: 10.0  # lambda_0, reward units per violation-step
      multiplier_lr: 2.0     # eta
      multiplier_max: 500.0

The follower's training reward becomes ``r - lambda * c`` per step, with ``c`` the step's
constraint count (the info's ``cost``: robot collision, obstacle contact, lost tree edge;
``reward.w_cost`` of the scenario must then be 0, so the cost is priced once). After every
rollout in which follower-episodes ended, the multiplier takes one step of dual ascent on
their mean episode cost ``J`` (violation-steps per follower-episode)::

    lambda <- clip(lambda + eta * (J - d), 0, multiplier_max)

This is the penalty form of PPO-Lagrangian (Ray, Achiam and Amodei 2019, "Benchmarking
Safe Exploration in Deep RL"): one critic on the penalised reward, the multiplier updated
from measured episode costs. With ``d = 0`` the price rises for as long as any episode
violates a constraint, so a policy cannot buy tracking accuracy with a graze at a fixed
price, which a constant ``reward.w_cost`` allows.

Units: ``J`` and ``d`` in violation-steps per follower-episode; ``lambda`` in reward units
per violation-step (before the reward normalisation of ``normalize.reward``).
The multiplier and the costs of the running episodes are part of the training env's
state, so a resumed run continues them (:class:`training.learning.ppo.TrainingVecEnv`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

DEFAULTS: dict[str, Any] = {
    "lagrangian": False,
    "cost_limit": 0.0,
    "multiplier_init": 10.0,
    "multiplier_lr": 2.0,
    "multiplier_max": 500.0,
    "cost_critic": False,  # True: a separate cost critic (training.learning.cost_critic)
    "cost_critic_lr": 1.0e-3,
    "cost_critic_epochs": 5,
}


class CostPrice:
    """The multiplier and the episode costs it is updated from, for ``B * F``
    sub-environments (one per follower).

    Args:
        num_envs: number of SB3 sub-environments (B * F).
        settings: the run config's ``constraint`` section (keys of :data:`DEFAULTS`).

    With ``cost_critic`` on, :meth:`penalise` leaves the rewards alone (the cost enters
    through the advantages, :mod:`training.learning.cost_critic`) and ``critic`` holds the
    :class:`training.learning.cost_critic.CostCritic`, saved and restored with the price.
    """

    critic: Any = None

    def __init__(self, num_envs: int, settings: Mapping[str, Any]) -> None:
        self.limit = float(settings["cost_limit"])
        self.lr = float(settings["multiplier_lr"])
        self.max = float(settings["multiplier_max"])
        self.multiplier = float(settings["multiplier_init"])
        self.episode_cost = np.zeros(num_envs)
        self.finished: list[float] = []
        self.in_reward = not bool(settings.get("cost_critic", False))

    def penalise(self, rewards: np.ndarray, cost: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """``rewards - multiplier * cost`` (float32, shape (B * F,); ``rewards`` as they are
        with a cost critic); accumulates ``cost`` and files the cost of every
        follower-episode that ends (``dones``)."""
        self.episode_cost += cost
        if dones.any():
            self.finished.extend(self.episode_cost[dones].tolist())
            self.episode_cost[dones] = 0.0
        if not self.in_reward:
            return np.asarray(rewards, dtype=np.float32)
        return (rewards - self.multiplier * cost).astype(np.float32)

    def update(self) -> float | None:
        """One dual-ascent step on the mean cost of the follower-episodes ended since the
        last update; returns that mean (None when none ended: the multiplier stays)."""
        if not self.finished:
            return None
        mean_cost = float(np.mean(self.finished))
        self.finished = []
        self.multiplier = float(
            np.clip(self.multiplier + self.lr * (mean_cost - self.limit), 0.0, self.max)
        )
        return mean_cost

    def get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"multiplier": self.multiplier}
        arrays = {
            "lagrangian_episode_cost": self.episode_cost.copy(),
            "lagrangian_finished": np.asarray(self.finished, dtype=float),
        }
        if self.critic is not None:
            meta["critic"], critic_arrays = self.critic.get_state()
            arrays.update(critic_arrays)
        return meta, arrays

    def set_state(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`get_state`'s output; ValueError naming the value when it does not
        fit this run (a multiplier outside [0, multiplier_max], another number of
        sub-environments, negative or non-finite costs, a missing or misshapen critic
        array), with the state unchanged."""
        multiplier = meta.get("multiplier") if isinstance(meta, Mapping) else None
        if not isinstance(multiplier, (int, float)) or not 0.0 <= multiplier <= self.max:
            raise ValueError(
                f"cost price: multiplier must be a number in [0, {self.max:g}]; got {multiplier!r}"
            )
        episode_cost = np.array(arrays["lagrangian_episode_cost"], dtype=float)
        finished = np.array(arrays["lagrangian_finished"], dtype=float)
        if episode_cost.shape != self.episode_cost.shape or finished.ndim != 1:
            raise ValueError(
                f"cost price: lagrangian_episode_cost has shape {episode_cost.shape}, "
                f"the run's is {self.episode_cost.shape}"
            )
        for name, value in (("episode_cost", episode_cost), ("finished", finished)):
            if not (np.isfinite(value).all() and (value >= 0).all()):
                raise ValueError(f"cost price: lagrangian_{name} must be finite and >= 0")
        if self.critic is not None:
            critic_meta = meta.get("critic")
            if not isinstance(critic_meta, Mapping):
                raise ValueError("cost price: the checkpoint has no cost critic")
            self.critic.set_state(critic_meta, arrays)  # checks everything before it writes
        self.multiplier = float(multiplier)
        self.episode_cost = episode_cost
        self.finished = finished.tolist()


class MultiplierUpdate(BaseCallback):
    """Updates the training env's :class:`CostPrice` (the ``price`` of the env under the
    model's VecEnv wrappers) at the end of every rollout and logs
    ``constraint/multiplier`` and ``constraint/episode_cost``."""

    price: CostPrice

    def _init_callback(self) -> None:
        from training.learning.ppo import (
            base_env,  # here: training.learning.ppo imports this module
        )

        price = getattr(base_env(self.model.get_env()), "price", None)
        if not isinstance(price, CostPrice):
            raise ValueError("constraint.lagrangian: the training env has no cost price")
        self.price = price

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        mean_cost = self.price.update()
        if mean_cost is not None:
            self.logger.record("constraint/episode_cost", mean_cost)
        self.logger.record("constraint/multiplier", self.price.multiplier)


__all__ = ["DEFAULTS", "CostPrice", "MultiplierUpdate"]
