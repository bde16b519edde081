"""How fast may a reference-shaping policy move the PPC's reference? (docs/paper_mapping.md)

    python -m training.benchmarks.reference_rates [--rates 0.05,0.1 0.1,0.1 ...] [--quick]

For each pair of rate limits (distance m/s, bearing rad/s) it runs the PPC in reference
mode (termination on collision off) under two kinds of actions and counts the episodes in
which any funnel was left (|z| >= 1):

- full steps: a = +-1 on both channels (four sign patterns), from 0 to the pattern at 8 s
  and to its negative at 20 s, on ``default`` and ``faults-heavy``, seeds 500.. (8 each);
- random: a uniform in [-1, 1]^2 and a bang-bang sign(uniform) drawn anew at every policy
  step, on ``default``, ``faults-heavy`` and ``obstacle-behind``, seeds 2000.. (16 each).

Prints one line per (rates, case) with the violations and the largest |z| per channel.
Not part of the test run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from formation_env import get_preset
from formation_env.core import FormationSim

PATTERNS = ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))


Actions = Callable[[int, tuple[int, ...]], np.ndarray]
"""An action rule: (policy step, action shape) -> the actions of that step."""


def run(
    preset: str, rates: tuple[float, ...], episodes: int, seed: int, actions: Actions
) -> tuple[int, Any]:
    """(episodes in which a funnel was left, the largest |z| per channel) of ``episodes``
    PPC episodes of ``preset`` (seeds ``seed``..) under the reference rate limits ``rates``
    (distance m/s, bearing rad/s) and the action rule ``actions``."""
    cfg = get_preset(
        preset,
        **{
            "action.mode": "reference",
            "termination.on_collision": False,
            "action.reference_distance_rate": rates[0],
            "action.reference_bearing_rate": rates[1],
        },
    )
    sim = FormationSim(cfg, episodes, "ppc")
    sim.reset(np.arange(episodes) + seed)
    f = cfg.num_followers
    for t in range(cfg.sim.max_steps):
        sim.step(actions(t, (episodes, f, 2)))
    ppc: Any = sim.controller  # baselines.ppc's PPC: max_abs_z is its own, not the protocol's
    violated = int(ppc.funnel_violation.any(axis=1).sum())
    return violated, ppc.max_abs_z.max(axis=(0, 1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--rates", nargs="+", default=["0.05,0.1", "0.1,0.1", "0.15,0.15", "0.25,0.25", "0.5,0.5"]
    )
    p.add_argument("--quick", action="store_true", help="2 and 4 episodes instead of 8 and 16")
    args = p.parse_args(argv)
    n_step, n_rand = (2, 4) if args.quick else (8, 16)
    for text in args.rates:
        rates = tuple(float(x) for x in text.split(","))
        if len(rates) != 2:
            p.error(f"--rates: expected DISTANCE,BEARING; got {text!r}")
        for preset in ("default", "faults-heavy"):
            worst, total = np.zeros(5), 0
            for pattern in PATTERNS:
                pat = np.asarray(pattern)

                def step_actions(t, shape, pat=pat):
                    return np.broadcast_to(
                        0.0 if t < 160 else (pat if t < 400 else -pat), shape
                    ).astype(float)

                v, z = run(preset, rates, n_step, 500, step_actions)
                total += v
                worst = np.maximum(worst, z)
            print(
                f"rates {rates}  full steps  {preset:16s} violations {total}/"
                f"{n_step * len(PATTERNS)}  max|z| {np.round(worst, 2).tolist()}",
                flush=True,
            )
        for preset in ("default", "faults-heavy", "obstacle-behind"):
            for kind in ("uniform", "bang-bang"):
                rng = np.random.default_rng(1)

                def random_actions(t, shape, rng=rng, kind=kind):
                    a = rng.uniform(-1.0, 1.0, shape)
                    return a if kind == "uniform" else np.sign(a)

                v, z = run(preset, rates, n_rand, 2000, random_actions)
                print(
                    f"rates {rates}  random {kind:9s} {preset:16s} violations {v}/{n_rand}"
                    f"  max|z| {np.round(z, 2).tolist()}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
