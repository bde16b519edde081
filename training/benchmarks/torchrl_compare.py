"""Env steps per second of the TorchRL routes, measured in one process, interleaved, best of
N: the native batched env (``api="torchrl"``), the Gymnasium vector env (``api="vector"``)
it is built beside, and TorchRL's ``PettingZooWrapper`` of the parallel env (one
environment per step). Needs the ``integrations`` extra. Not part of the test run.

    python -m training.benchmarks.torchrl_compare [--preset faults-heavy] [--num-envs 64]
        [--steps 300] [--repeats 3] [--info-level full] [--pz-steps N] [--no-pz]

Every route takes uniform random actions in [-1, 1] (drawn before the clock starts) and
resets ended episodes as it would in training: the vector env by its own autoreset, the
TorchRL routes through ``step_and_maybe_reset`` (what TorchRL's collectors call). The
PettingZoo route takes the same number of agent steps as the batched ones
(``steps * num_envs``) unless ``--pz-steps`` says otherwise. Rates are env steps (one
formation of F followers advanced by one env step) per second of wall time and of
process CPU time; the machine's other load shows in the gap between the two.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import formation_env


def _clock(run: Callable[[], None]) -> tuple[float, float]:
    """(wall, CPU) seconds of ``run()``."""
    w, c = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - w, time.process_time() - c


def vector_route(preset: str, b: int, steps: int, level: str, seed: int) -> Callable[[], Any]:
    env = formation_env.make(preset, api="vector", num_envs=b, info_level=level)
    env.reset(seed=seed)
    shape = env.action_space.shape
    assert shape is not None  # a Box
    acts = np.random.default_rng(seed).uniform(-1, 1, (steps, *shape)).astype(np.float32)

    def run() -> None:
        for a in acts:
            env.step(a)

    return run


def torchrl_route(preset: str, b: int, steps: int, level: str, seed: int) -> Callable[[], Any]:
    import torch

    env = formation_env.make(preset, api="torchrl", num_envs=b, info_level=level, seed=seed)
    td = env.reset()
    f = env.num_followers
    gen = torch.Generator().manual_seed(seed)
    acts = torch.rand((steps, b, f, 2), generator=gen) * 2.0 - 1.0

    return _stepper(env, td, acts)


def _stepper(env: Any, td: Any, acts: Any) -> Callable[[], None]:
    """A timed run: step ``env`` (from ``td``) through the actions ``acts``, resetting
    ended episodes (TorchRL's ``step_and_maybe_reset``)."""

    def run() -> None:
        nonlocal td
        for a in acts:
            td.set(("follower", "action"), a)
            _, td = env.step_and_maybe_reset(td)

    return run


def pettingzoo_route(preset: str, steps: int, level: str, seed: int) -> Callable[[], Any]:
    import warnings

    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(
            env=formation_env.make(
                preset, api="parallel", info_level=level, episode_statistics=False
            ),
            use_mask=False,
            seed=seed,
        )
    td = env.reset()
    f = env.full_action_spec["follower", "action"].shape[0]
    gen = torch.Generator().manual_seed(seed)
    acts = torch.rand((steps, f, 2), generator=gen) * 2.0 - 1.0

    return _stepper(env, td, acts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="faults-heavy")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=300, help="batched steps per repeat")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--info-level", default="full", choices=("full", "minimal"))
    p.add_argument(
        "--pz-steps",
        type=int,
        default=None,
        help="PettingZoo steps per repeat (default steps * num-envs)",
    )
    p.add_argument("--no-pz", action="store_true", help="skip the PettingZooWrapper route")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    b, steps, level = args.num_envs, args.steps, args.info_level
    pz_steps = steps * b if args.pz_steps is None else args.pz_steps
    routes: dict[str, tuple[Callable[[], Callable[[], Any]], int]] = {
        "torchrl": (lambda: torchrl_route(args.preset, b, steps, level, args.seed), steps * b),
        "vector": (lambda: vector_route(args.preset, b, steps, level, args.seed), steps * b),
    }
    if not args.no_pz:
        routes["pettingzoo"] = (
            lambda: pettingzoo_route(args.preset, pz_steps, level, args.seed),
            pz_steps,
        )
    best: dict[str, tuple[float, float]] = {}
    for rep in range(args.repeats):
        for name, (build, env_steps) in routes.items():
            wall, cpu = _clock(build())  # a fresh env per repeat: same seeds, same work
            rate = (env_steps / wall, env_steps / cpu)
            old = best.get(name, (0.0, 0.0))
            best[name] = (max(old[0], rate[0]), max(old[1], rate[1]))
            print(
                f"repeat {rep + 1}: {name:10s} {env_steps:6d} env steps in {wall:7.2f} s "
                f"wall ({rate[0]:9.0f}/s), {cpu:7.2f} s CPU ({rate[1]:9.0f}/s)",
                flush=True,
            )
    import torch
    import torchrl

    print(
        f"\n{args.preset}, B = {b}, info_level={level}, best of {args.repeats}; "
        f"torchrl {torchrl.__version__}, torch {torch.__version__}"
    )
    print(
        f"{'route':12s} {'env steps/s wall':>17s} {'CPU':>9s} {'vs vector':>10s} "
        f"{'vs pettingzoo':>14s}"
    )
    for name, (wall, cpu) in best.items():
        vs_vec = wall / best["vector"][0]
        vs_pz = f"{wall / best['pettingzoo'][0]:13.1f}x" if "pettingzoo" in best else ""
        print(f"{name:12s} {wall:17.0f} {cpu:9.0f} {vs_vec:9.2f}x {vs_pz}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
