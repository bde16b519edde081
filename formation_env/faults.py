"""Intermittent actuator faults, eq. (3)-(4), and the unknown disturbance tau_d(t).

Fault schedules are arrays over (B, F, 2 wheels, M intervals); intervals of one wheel
never overlap, so at most one is active. Faults are evaluated at the start of each
physics sub-step (a switching edge is late by at most one sub-step). None of this is ever given
to a controller or a policy: it is reported in ``info`` for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from formation_env.config import DisturbanceConfig, EnvConfig, FaultInterval


@dataclass(frozen=True)
class FaultSchedule:
    """Arrays (B, F, 2, M): interval [start, end), effectiveness rho, bias
    zeta(t) = bias + bias_amplitude sin(bias_frequency t) [N m]."""

    start: np.ndarray
    end: np.ndarray
    effectiveness: np.ndarray
    bias: np.ndarray
    bias_amplitude: np.ndarray
    bias_frequency: np.ndarray

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(effectiveness, bias) each (B, F, 2) at times t (B,); healthy = (1, 0)."""
        tt = t[:, None, None, None]
        active = (tt >= self.start) & (tt < self.end)
        loss = np.where(active, 1.0 - self.effectiveness, 0.0).sum(axis=-1)
        zeta = self.bias + self.bias_amplitude * np.sin(self.bias_frequency * tt)
        return 1.0 - loss, np.where(active, zeta, 0.0).sum(axis=-1)


def _empty(num_followers: int, m: int) -> dict[str, np.ndarray]:
    shape = (num_followers, 2, m)
    return {
        "start": np.full(shape, np.inf),
        "end": np.full(shape, np.inf),
        "effectiveness": np.ones(shape),
        "bias": np.zeros(shape),
        "bias_amplitude": np.zeros(shape),
        "bias_frequency": np.zeros(shape),
    }


def paper_intervals(config: EnvConfig) -> tuple[FaultInterval, ...]:
    """The fixed 'paper-like' schedule (docs/paper_mapping.md, (3)-(4)), rescaled from its
    80 s scenario to the episode duration and mapped onto followers 0-2 (cycled for more)."""
    s = config.sim.duration / 80.0
    base = [
        (0, 0, 25, 35, 0.6, 1.0, 0.0, 0.0),
        (0, 0, 55, 65, 0.6, 1.0, 0.0, 0.0),
        (1, 1, 10, 20, 0.5, -1.0, 0.0, 0.0),
        (1, 1, 42, 50, 0.5, -1.0, 0.0, 0.0),
        (2, 0, 60, 70, 0.7, 0.0, 0.5, 0.5),
        (2, 1, 60, 70, 0.7, 0.0, 0.5, 0.5),
    ]
    out = []
    n = config.num_followers
    for k in range(n):
        for f, wheel, t0, t1, rho, bias, amp, freq in base:
            if f == k % 3:
                out.append(FaultInterval(k, wheel, t0 * s, t1 * s, rho, bias, amp, freq))
    return tuple(out)


def _fill(arr: dict[str, np.ndarray], intervals: tuple[FaultInterval, ...]) -> None:
    count = np.zeros(arr["start"].shape[:2], dtype=int)
    for iv in sorted(intervals, key=lambda i: (i.follower, i.wheel, i.start)):
        j = count[iv.follower, iv.wheel]
        if j > 0 and iv.start < arr["end"][iv.follower, iv.wheel, j - 1]:
            raise ValueError(
                f"faults.intervals: intervals of follower {iv.follower} wheel "
                f"{iv.wheel} overlap at t = {iv.start}; they must be disjoint"
            )
        for name in ("start", "end", "effectiveness", "bias", "bias_amplitude", "bias_frequency"):
            arr[name][iv.follower, iv.wheel, j] = getattr(iv, name)
        count[iv.follower, iv.wheel] += 1


def schedule_width(config: EnvConfig) -> int:
    """M: interval slots per wheel, the same for every seed of a config (so episodes stack)."""
    fc = config.faults
    if fc.kind == "random":
        return max(1, fc.max_intervals)
    if fc.kind == "dead_wheel":
        return 1
    intervals = paper_intervals(config) if fc.kind == "paper" else fc.intervals
    counts: dict[tuple[int, int], int] = {}
    for iv in intervals:
        counts[(iv.follower, iv.wheel)] = counts.get((iv.follower, iv.wheel), 0) + 1
    return max([1, *counts.values()])


def sample_faults(config: EnvConfig, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """One episode's schedule as arrays (F, 2, M)."""
    fc, n, T = config.faults, config.num_followers, config.sim.duration
    m = schedule_width(config)
    arr = _empty(n, m)
    if fc.kind == "paper":
        _fill(arr, paper_intervals(config))
    elif fc.kind == "custom":
        _fill(arr, fc.intervals)
    elif fc.kind == "dead_wheel":
        # follower 0, right wheel dead over the middle third of the episode
        _fill(arr, (FaultInterval(0, 0, T / 3, 2 * T / 3, 0.0, 0.0),))
    elif fc.kind == "random":
        slot = T / m  # each interval lives in its own slot of the episode: never overlaps
        u = rng.uniform(size=(n, 2, m, 5))
        present = u[..., 0] < fc.probability
        dur = np.minimum(fc.min_duration + (fc.max_duration - fc.min_duration) * u[..., 1], slot)
        start = np.arange(m) * slot + (slot - dur) * u[..., 2]
        arr["start"] = np.where(present, start, np.inf)
        arr["end"] = np.where(present, start + dur, np.inf)
        arr["effectiveness"] = (
            fc.effectiveness_floor + (fc.effectiveness_ceiling - fc.effectiveness_floor) * u[..., 3]
        )
        arr["bias"] = fc.max_bias * (2.0 * u[..., 4] - 1.0)
    return arr


@dataclass(frozen=True)
class Disturbance:
    """w(t) = sum_c amplitude sin(frequency t + phase), arrays (B, F, 2, C) [N m]."""

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """(B, F, 2) wheel-torque-equivalent disturbance at times t (B,)."""
        arg = self.frequency * t[:, None, None, None] + self.phase
        return np.sum(self.amplitude * np.sin(arg), axis=-1)


def disturbance_width(config: DisturbanceConfig) -> int:
    return config.components if config.kind == "random" else 1


def sample_disturbance(
    config: DisturbanceConfig, num_followers: int, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """One episode's disturbance parameters, arrays (F, 2, C)."""
    c = disturbance_width(config)
    shape = (num_followers, 2, c)
    amp = np.asarray(config.amplitude, dtype=float)[None, :, None]
    phase = rng.uniform(-np.pi, np.pi, shape)
    if config.kind == "none":
        return {"amplitude": np.zeros(shape), "frequency": np.zeros(shape), "phase": phase}
    if config.kind == "sinusoid":
        freq = np.broadcast_to(np.asarray(config.frequency, dtype=float)[None, :, None], shape)
        return {
            "amplitude": np.broadcast_to(amp, shape).copy(),
            "frequency": freq.copy(),
            "phase": phase,
        }
    weights = rng.uniform(0.2, 1.0, shape)
    weights = weights / weights.sum(axis=-1, keepdims=True)
    freq = rng.uniform(0.05, 1.0, shape) * config.max_frequency
    return {"amplitude": amp * weights, "frequency": freq, "phase": phase}


def stack_fields(cls, items: list[dict[str, np.ndarray]]):
    """Build a dataclass of batched arrays from per-episode dicts."""
    return cls(**{f.name: np.stack([it[f.name] for it in items]) for f in fields(cls)})
