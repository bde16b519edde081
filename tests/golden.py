"""Golden digests: a fixed set of episodes per preset, hashed bit for bit.

A refactoring that must not change results (moving code, splitting modules) is checked by
recomputing these digests and comparing them with the recorded ones
(``tests/test_golden.py``). After a deliberate change of results, record them anew::

    python tests/golden.py --write

Each case runs a small batch from fixed seeds with fixed actions (zero, or uniform random
from a fixed generator) and hashes, at every env step, the observations, rewards, costs,
termination flags, distance/bearing errors, clearances and funnel flags, and at the end
the episode statistics (sha256 of the raw bytes, in order). Bit-for-bit results depend on
the machine and the numerical libraries, so the file records the versions it was made
with; the test compares only under the same ones.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

PATH = Path(__file__).with_name("golden_digests.json")
STEPS = 40
FIELDS = ("observation", "reward", "cost", "terminated", "truncated", "distance_error",
          "bearing_error", "obstacle_clearance", "funnel_violation", "connected", "collision")
STATS = ("substeps", "torque_sq_sum", "torque_variation", "steady_distance_sq",
         "steady_bearing_sq", "min_clearance", "peak_torque", "ever_disconnected",
         "ever_collided", "ever_obstacle_hit")


def versions() -> dict[str, str]:
    """What bit-for-bit results depend on."""
    import numba

    return {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "machine": platform.machine()}


def cases() -> list[tuple[str, str, dict[str, Any], Any, str, bool]]:
    """(label, preset, overrides, controller, actions, fast) of every case."""
    from formation_env.presets import list_presets

    out = []
    for preset in list_presets():
        out.append((f"{preset}/residual-ppc", preset, {}, "ppc", "zero", True))
        out.append((f"{preset}/reference-ppc", preset, {"action.mode": "reference"}, "ppc",
                    "random", True))
    for preset in ("default", "faults-heavy"):
        out.append((f"{preset}/torque", preset, {"action.mode": "torque"}, None, "random",
                    True))
        out.append((f"{preset}/residual-ppc-random", preset, {}, "ppc", "random", True))
    for ctrl in ("classical", "ppc-safe", "potential-field"):
        out.append((f"faults-heavy/reference-{ctrl}", "faults-heavy",
                    {"action.mode": "reference"}, ctrl, "random", True))
    out.append(("faults-heavy/features-relative", "faults-heavy",
                {"action.mode": "reference", "observation.neighbors": True,
                 "observation.controller_state": True, "reward.relative": True,
                 "reward.w_cost": 1.0}, "ppc", "random", True))
    out.append(("faults-heavy/residual-linear", "faults-heavy",
                {"action.residual_hold": "linear"}, "ppc", "random", True))
    out.append(("default/residual-ppc-numpy", "default", {}, "ppc", "random", False))
    out.append(("obstacles/reference-ppc-numpy", "obstacles", {"action.mode": "reference"},
                "ppc", "random", False))
    return out


def digest(preset: str, overrides: dict[str, Any], controller: Any, actions: str,
           fast: bool) -> str:
    """sha256 (16 hex digits) of one case (module docstring)."""
    from formation_env.core import FormationSim
    from formation_env.presets import get_preset

    cfg = get_preset(preset, **{"sim.duration": 4.0, **overrides})
    b, f = 2, cfg.num_followers
    sim = FormationSim(cfg, b, controller, fast=fast)
    h = hashlib.sha256()

    def add(x: Any) -> None:
        a = np.ascontiguousarray(np.asarray(x))
        h.update(str(a.dtype).encode())
        h.update(a.tobytes())

    add(sim.reset([11, 12]))
    rng = np.random.default_rng(2024)
    for _ in range(STEPS):
        a = np.zeros((b, f, 2)) if actions == "zero" else rng.uniform(-1.0, 1.0, (b, f, 2))
        out = sim.step(a)
        for name in FIELDS:
            add(getattr(out, name))
        done = out.terminated | out.truncated
        if done.any():
            add(sim.reset(np.flatnonzero(done) + 100, mask=done))
    assert sim.state is not None
    for name in STATS:
        add(getattr(sim.state.stats, name))
    return h.hexdigest()[:16]


def compute() -> dict[str, str]:
    return {label: digest(p, o, c, a, fast) for label, p, o, c, a, fast in cases()}


def main(argv: list[str]) -> int:
    if argv != ["--write"]:
        print(__doc__)
        return 2
    PATH.write_text(json.dumps({"versions": versions(), "digests": compute()}, indent=1) + "\n")
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main(sys.argv[1:]))
