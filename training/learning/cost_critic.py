"""A separate cost critic for PPO-Lagrangian: the usual form, beside the penalty form of
:mod:`training.learning.lagrangian`.

``constraint.cost_critic: true`` (with ``constraint.lagrangian: true``) leaves the
training reward alone (the critic of PPO learns the plain reward) and learns a second
value function ``V_c`` of the constraint cost (the info's ``cost``: violation-steps per
follower-step). After each rollout:

1. the multiplier ``lambda`` takes its dual-ascent step
   (:class:`training.learning.lagrangian.CostPrice`);
2. the cost advantages ``A_c`` come from ``V_c`` by GAE with PPO's ``gamma`` and
   ``gae_lambda`` (a truncated episode bootstraps ``V_c`` of its last observation, as SB3
   does for the reward);
3. the policy's advantages become ``(A_r - lambda * s * A_c) / (1 + lambda * s)``, with
   ``s`` the reward scale of VecNormalize (1 without it), so ``lambda`` keeps its unit,
   reward units per violation-step, in both forms;
4. ``V_c`` is fitted to the cost returns ``A_c + V_c`` (``cost_critic_epochs`` passes of
   mean-squared error over minibatches of ``ppo.batch_size``, Adam at ``cost_critic_lr``).

PPO then updates the policy on those advantages as usual. Separating the critics keeps
rare, large penalties out of the reward critic's targets and out of VecNormalize's return
statistics (Ray, Achiam and Amodei 2019; OmniSafe's PPOLag uses the same combination).

The critic (an MLP of ``policy.net_arch.vf`` with the policy's activation) and its
optimiser state belong to the run's :class:`~training.learning.lagrangian.CostPrice`, so a
checkpoint saves them with the multiplier and a resumed run continues bit for bit.
Shapes: observations (n_steps, n_envs, obs_dim) as in SB3's rollout buffer; costs and
values (n_steps, n_envs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from training.learning.lagrangian import CostPrice, MultiplierUpdate


def gae(
    costs: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    last_dones: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """Generalised advantage estimates (n_steps, n_envs) of per-step ``costs`` under
    ``values``, with SB3's conventions: ``episode_starts[t]`` marks a step that begins an
    episode; ``last_values``/``last_dones`` (n_envs,) are those of the observation after
    the last step."""
    n = costs.shape[0]
    adv = np.zeros_like(costs, dtype=np.float64)
    running = np.zeros(costs.shape[1])
    for t in reversed(range(n)):
        if t == n - 1:
            nonterminal, nxt = 1.0 - last_dones, last_values
        else:
            nonterminal, nxt = 1.0 - episode_starts[t + 1], values[t + 1]
        delta = costs[t] + gamma * nxt * nonterminal - values[t]
        running = delta + gamma * lam * nonterminal * running
        adv[t] = running
    return adv


def mix_advantages(
    reward_adv: np.ndarray, cost_adv: np.ndarray, multiplier: float, scale: float
) -> np.ndarray:
    """``(A_r - lambda * s * A_c) / (1 + lambda * s)`` (float32, the shape of the inputs)."""
    price = multiplier * scale
    return ((reward_adv - price * cost_adv) / (1.0 + price)).astype(np.float32)


def layers_of(obs_dim: int, hidden: Sequence[int], act: Any) -> list[Any]:
    """Linear layers of widths ``hidden`` with activation ``act`` and one output."""
    import torch

    layers: list[Any] = []
    width = obs_dim
    for h in hidden:
        layers += [torch.nn.Linear(width, int(h)), act()]
        width = int(h)
    return [*layers, torch.nn.Linear(width, 1)]


class CostCritic:
    """``V_c``: an MLP from observations (obs_dim,) to the expected discounted cost.

    Args:
        obs_dim: length of the flat observation.
        hidden: hidden layer widths (the run's ``policy.net_arch.vf``).
        activation: ``tanh`` or ``relu``.
        lr: Adam step size.
        epochs: passes over each rollout per fit.
        batch_size: minibatch size of a fit.
        seed: seeds the initial weights and the minibatch order (with the fit count).
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: Sequence[int],
        activation: str,
        lr: float,
        epochs: int,
        batch_size: int,
        seed: int,
    ) -> None:
        import torch

        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[activation]
        with torch.random.fork_rng():  # seeded weights; the global stream is untouched
            torch.manual_seed(int(seed))
            self.net = torch.nn.Sequential(*layers_of(obs_dim, hidden, act))
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=float(lr))
        self.epochs, self.batch_size, self.seed = int(epochs), int(batch_size), int(seed)
        self.fits = 0
        self.obs_dim = obs_dim

    def values(self, obs: np.ndarray) -> np.ndarray:
        """``V_c`` of observations (..., obs_dim) -> (...)."""
        import torch

        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
            return self.net(x).squeeze(-1).numpy().astype(np.float64)

    def fit(self, obs: np.ndarray, returns: np.ndarray) -> float:
        """Regress ``V_c`` on ``returns``: ``epochs`` shuffled passes; returns the mean
        minibatch loss of the last pass."""
        import torch

        x = torch.as_tensor(obs.reshape(-1, self.obs_dim).astype(np.float32))
        y = torch.as_tensor(returns.reshape(-1).astype(np.float32))
        rng = np.random.default_rng([self.seed, self.fits])
        self.fits += 1
        losses: list[float] = []
        for _ in range(self.epochs):
            order = torch.as_tensor(rng.permutation(len(y)))
            losses = []
            for start in range(0, len(y), self.batch_size):
                idx = order[start : start + self.batch_size]
                loss = torch.nn.functional.mse_loss(self.net(x[idx]).squeeze(-1), y[idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                losses.append(float(loss.detach()))
        return float(np.mean(losses))

    def get_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Plain data and arrays (weights, Adam moments and step counts) for a checkpoint."""
        arrays = {
            f"cost_critic_param_{i}": p.detach().numpy().copy()
            for i, p in enumerate(self.net.parameters())
        }
        opt = self.optimizer.state_dict()["state"]
        for i, s in opt.items():
            arrays[f"cost_critic_adam_{i}_exp_avg"] = s["exp_avg"].numpy().copy()
            arrays[f"cost_critic_adam_{i}_exp_avg_sq"] = s["exp_avg_sq"].numpy().copy()
            arrays[f"cost_critic_adam_{i}_step"] = np.asarray(float(s["step"]))
        return {"fits": self.fits, "adam_slots": len(opt)}, arrays

    def set_state(self, meta: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> None:
        """Restore :meth:`get_state`'s output; ValueError naming the array when one is
        missing, has another shape or is not finite, with the critic unchanged."""
        import torch

        params = list(self.net.parameters())
        fits, slots = meta.get("fits"), meta.get("adam_slots")
        for name, v in (("fits", fits), ("adam_slots", slots)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"cost critic: {name} must be an integer >= 0; got {v!r}")
        if slots not in (0, len(params)):
            raise ValueError(f"cost critic: adam_slots must be 0 or {len(params)}; got {slots}")

        def take(key: str, shape: tuple[int, ...]) -> np.ndarray:
            if key not in arrays:
                raise ValueError(f"cost critic: the checkpoint has no {key}")
            a = np.asarray(arrays[key], dtype=np.float32)
            if a.shape != shape or not np.isfinite(a).all():
                raise ValueError(f"cost critic: {key} must be finite with shape {shape}")
            return a

        weights = [take(f"cost_critic_param_{i}", tuple(p.shape)) for i, p in enumerate(params)]
        adam = {}
        for i in range(slots):
            shape = tuple(params[i].shape)
            adam[i] = {
                "step": torch.tensor(float(take(f"cost_critic_adam_{i}_step", ()))),
                "exp_avg": torch.as_tensor(take(f"cost_critic_adam_{i}_exp_avg", shape)),
                "exp_avg_sq": torch.as_tensor(take(f"cost_critic_adam_{i}_exp_avg_sq", shape)),
            }
        with torch.no_grad():
            for p, w in zip(params, weights, strict=True):
                p.copy_(torch.as_tensor(w))
        state = self.optimizer.state_dict()
        state["state"] = adam
        self.optimizer.load_state_dict(state)
        self.fits = int(fits)  # type: ignore[arg-type]  # checked above


def reward_scale(vec_normalize: Any) -> float:
    """The factor a VecNormalize multiplies rewards by (``1/sqrt(var + eps)`` of its return
    statistics; SB3's ``model.get_vec_normalize_env()``), or 1 for None or one that leaves
    rewards alone."""
    if vec_normalize is None or not vec_normalize.norm_reward:
        return 1.0
    return float(1.0 / np.sqrt(vec_normalize.ret_rms.var + vec_normalize.epsilon))


class CostCriticUpdate(MultiplierUpdate):
    """:class:`~training.learning.lagrangian.MultiplierUpdate` plus the cost critic's part
    (module docstring): it records each step's cost from the infos, and at the end of a
    rollout replaces the rollout buffer's advantages with the mixed ones and fits ``V_c``.
    Logs ``constraint/cost_value_loss`` and ``constraint/cost_value_mean``."""

    @property
    def ppo(self) -> Any:
        """The model, as the on-policy algorithm it is (rollout buffer, gamma, gae_lambda)."""
        return self.model

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.price.critic is None:
            raise ValueError("constraint.cost_critic: the training env's price has no critic")
        buf = self.ppo.rollout_buffer
        self.costs = np.zeros((buf.buffer_size, buf.n_envs))

    def _on_step(self) -> bool:
        buf, infos = self.ppo.rollout_buffer, self.locals["infos"]
        cost = np.fromiter((i["cost"] for i in infos), dtype=float, count=len(infos))
        truncated = [
            k
            for k, i in enumerate(infos)
            if self.locals["dones"][k]
            and i.get("TimeLimit.truncated", False)
            and i.get("terminal_observation") is not None
        ]
        if truncated:  # bootstrap the cut-off tail, as SB3 does for the reward
            last = np.stack([infos[k]["terminal_observation"] for k in truncated])
            cost[truncated] += self.ppo.gamma * self.critic.values(last)
        self.costs[buf.pos] = cost
        return True

    @property
    def critic(self):
        return self.price.critic

    def _on_rollout_end(self) -> None:
        super()._on_rollout_end()  # the multiplier first: the mix uses the new price
        buf = self.ppo.rollout_buffer
        values = self.critic.values(buf.observations)
        last = self.critic.values(np.asarray(self.locals["new_obs"]))
        adv = gae(
            self.costs,
            values,
            buf.episode_starts,
            last,
            np.asarray(self.locals["dones"], dtype=float),
            self.ppo.gamma,
            self.ppo.gae_lambda,
        )
        scale = reward_scale(self.model.get_vec_normalize_env())
        buf.advantages = mix_advantages(buf.advantages, adv, self.price.multiplier, scale)
        loss = self.critic.fit(buf.observations, adv + values)
        self.logger.record("constraint/cost_value_loss", loss)
        self.logger.record("constraint/cost_value_mean", float(values.mean()))


def attach(price: CostPrice, obs_dim: int, cfg: Mapping[str, Any]) -> None:
    """Give ``price`` its cost critic, sized for ``obs_dim`` and set up from the run
    config ``cfg`` (``constraint``, ``policy``, ``ppo.batch_size`` and ``seed``)."""
    c, pol = cfg["constraint"], cfg["policy"]
    arch = pol["net_arch"]
    price.critic = CostCritic(
        obs_dim,
        list(arch["vf"] if isinstance(arch, Mapping) else arch),
        pol["activation_fn"],
        lr=float(c["cost_critic_lr"]),
        epochs=int(c["cost_critic_epochs"]),
        batch_size=int(cfg["ppo"]["batch_size"]),
        seed=int(cfg["seed"]),
    )


__all__ = ["CostCritic", "CostCriticUpdate", "attach", "gae", "mix_advantages", "reward_scale"]
