"""Why the suite's reference policies use ``action.reference_command = "increment"``
(docs/paper_mapping.md, "Reference shaping").

    python benchmarks/reference_command_noise.py

Runs the PPC on ``faults-heavy`` (8 episodes, seeds 3000.., termination on collision off)
in reference mode with a zero action, and under iid Gaussian actions of std exp(-2) (the
initial exploration noise of the suite's reference configs) read as target offsets
(``offset``) or as changes of the target (``increment``), and prints the torque variation
(N m/s, mean/min/max over the episodes).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a source tree

import numpy as np  # noqa: E402

from formation_env import get_preset  # noqa: E402
from formation_env.core import FormationSim  # noqa: E402
from formation_env.metrics import episode_metrics  # noqa: E402


def main() -> None:
    for command in ("zero", "offset", "increment"):
        over = {"termination.on_collision": False}
        if command != "zero":
            over.update(
                {
                    "action.mode": "reference",
                    "action.reference_command": command,
                    "action.reference_distance": 0.2,
                    "action.reference_bearing": 0.1,
                }
            )
        else:
            over["action.mode"] = "reference"
        cfg = get_preset("faults-heavy", **over)
        n = 8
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
        tv = [
            episode_metrics(st.stats, st.time, st.followers, b)["torque_variation"]
            for b in range(n)
        ]
        print(
            command, f"TV mean {np.mean(tv):.2f} N m/s  min {np.min(tv):.2f} max {np.max(tv):.2f}"
        )


if __name__ == "__main__":
    main()
