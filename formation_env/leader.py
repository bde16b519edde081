"""Kinematic trajectory of the root leader (Assumption 1: bounded v and omega).

Per-episode parameters are arrays over the batch (B,); :func:`leader_velocity` evaluates
v(t) [m/s] and omega(t) [rad/s] for all environments at once.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from formation_env.config import LEADER_KINDS, LeaderConfig

_N_RANDOM = 3


@dataclass(frozen=True)
class LeaderParams:
    """Arrays (B,) except the random-mode components (B, 3)."""

    kind: np.ndarray  # int index into LEADER_KINDS
    speed: np.ndarray
    ramp_time: np.ndarray
    turn_rate: np.ndarray
    period: np.ndarray
    phase: np.ndarray
    turn_time: np.ndarray
    random_amplitude: np.ndarray
    random_frequency: np.ndarray
    random_phase: np.ndarray

    @staticmethod
    def stack(items: list[LeaderParams]) -> LeaderParams:
        return LeaderParams(
            **{f.name: np.stack([getattr(p, f.name) for p in items]) for f in fields(LeaderParams)}
        )


def sample_leader(config: LeaderConfig, rng: np.random.Generator) -> LeaderParams:
    """Draw one episode's leader parameters (0-d arrays; stack to batch)."""
    j = config.randomize
    speed = config.speed * (1.0 + j * rng.uniform(-1, 1))
    turn = config.turn_rate * (1.0 + j * rng.uniform(-1, 1))
    phase = rng.uniform(-np.pi, np.pi) if j > 0 else 0.0
    amp = rng.uniform(0.2, 1.0, _N_RANDOM)
    amp = amp / amp.sum() * abs(config.turn_rate)
    freq = 2.0 * np.pi / (config.period * rng.uniform(0.5, 2.0, _N_RANDOM))
    rphase = rng.uniform(-np.pi, np.pi, _N_RANDOM)
    return LeaderParams(
        kind=np.asarray(LEADER_KINDS.index(config.kind)),
        speed=np.asarray(speed),
        ramp_time=np.asarray(config.ramp_time),
        turn_rate=np.asarray(turn),
        period=np.asarray(config.period),
        phase=np.asarray(phase),
        turn_time=np.asarray(config.turn_time),
        random_amplitude=amp,
        random_frequency=freq,
        random_phase=rphase,
    )


def leader_velocity(p: LeaderParams, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, omega) at times t (B,). Every kind is evaluated and selected per environment,
    so one batch may mix kinds."""
    v = p.speed * (1.0 - np.exp(-np.maximum(t, 0.0) / p.ramp_time))
    k = p.kind
    two_pi_t = 2.0 * np.pi * t / p.period
    w = np.zeros_like(t)
    w = np.where(k == LEADER_KINDS.index("circle"), p.turn_rate, w)
    w = np.where(k == LEADER_KINDS.index("sinusoid"), p.turn_rate * np.sin(two_pi_t + p.phase), w)
    w = np.where(
        k == LEADER_KINDS.index("figure_eight"), (2.0 * np.pi**2 / p.period) * np.sin(two_pi_t), w
    )
    rand = np.sum(
        p.random_amplitude * np.sin(p.random_frequency * t[..., None] + p.random_phase), axis=-1
    )
    w = np.where(k == LEADER_KINDS.index("random"), rand, w)
    turn = p.turn_rate * (1.0 - np.exp(-np.maximum(t - p.turn_time, 0.0)))
    w = np.where(k == LEADER_KINDS.index("straight_turn"), turn, w)
    return v, w
