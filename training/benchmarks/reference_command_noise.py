"""Why the suite's reference policies use ``action.reference_command = "increment"``
(docs/paper_mapping.md, "Reference shaping").

    python -m training.benchmarks.reference_command_noise [--episodes 8]

Runs the PPC on ``faults-heavy`` (8 episodes, seeds 3000.., termination on collision off)
in reference mode with a zero action, and under iid Gaussian actions of std exp(-2) (the
initial exploration noise of the suite's reference configs) read as target offsets
(``offset``) or as changes of the target (``increment``), and prints the torque variation
(N m/s, mean/min/max over the episodes). Not part of the test run.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--episodes", type=int, default=8, help="episodes per command (default 8)")
    args = p.parse_args(argv)

    from formation_env import get_preset
    from formation_env.core import FormationSim
    from formation_env.metrics import episode_metrics

    n = args.episodes
    for command in ("zero", "offset", "increment"):
        over: dict[str, Any] = {"termination.on_collision": False, "action.mode": "reference"}
        if command != "zero":
            over.update(
                {
                    "action.reference_command": command,
                    "action.reference_distance": 0.2,
                    "action.reference_bearing": 0.1,
                }
            )
        cfg = get_preset("faults-heavy", **over)
        sim = FormationSim(cfg, n, "ppc")
        sim.reset(np.arange(n) + 3000)
        rng = np.random.default_rng(0)
        f = cfg.num_followers
        for _ in range(cfg.sim.max_steps):
            a = np.zeros((n, f, 2))
            if command != "zero":
                a = np.clip(rng.normal(0.0, np.exp(-2.0), (n, f, 2)), -1.0, 1.0)
            out = sim.step(a)
            if (out.terminated | out.truncated).all():
                break
        st = sim.state
        assert st is not None
        tv = [
            episode_metrics(st.stats, st.time, st.followers, b)["torque_variation"]
            for b in range(n)
        ]
        print(
            command, f"TV mean {np.mean(tv):.2f} N m/s  min {np.min(tv):.2f} max {np.max(tv):.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
