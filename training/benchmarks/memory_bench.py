"""``memory``: peak RSS over a long batched run (10^6 env steps; 10^5 with --quick), in a
subprocess (``python -m training.benchmarks.memory_bench N``) so that earlier sections do
not count."""

from __future__ import annotations

import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from training.benchmarks.common import make_sim, ppc_or_none, run_steps


def _rss_mb(field: str = "VmRSS") -> float:
    """Current RSS (``VmHWM``: this process's peak since it started) [MB], Linux."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def child(total_env_steps: int) -> dict[str, Any]:
    """The long run (executed in a subprocess): default scenario, PPC, B = 256."""
    from formation_env.presets import get_preset

    controller = ppc_or_none()
    b = 256
    sim = make_sim(get_preset("default"), b, controller, None)
    sim.reset(np.arange(b))
    steps = int(math.ceil(total_env_steps / b))
    samples = []
    chunk = max(1, steps // 20)
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        run_steps(sim, n, seed0=1_000_000 + done * b)
        done += n
        samples.append((done * b, _rss_mb()))
    wall = time.perf_counter() - t0
    peak = _rss_mb("VmHWM")  # ru_maxrss would include the parent's RSS at fork
    if math.isnan(peak):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    first = samples[0][1]
    return {
        "env_steps": steps * b,
        "batch": b,
        "wall_s": wall,
        "peak_rss_mb": peak,
        "rss_first_mb": first,
        "rss_last_mb": samples[-1][1],
        "rss_growth_mb": samples[-1][1] - first,
        "samples": samples,
        "fast": bool(getattr(sim, "fast", False)),
        "controller": controller,
    }


def run(quick: bool = False) -> dict[str, Any]:
    import training

    n = 100_000 if quick else 1_000_000
    res = subprocess.run(
        [sys.executable, "-m", "training.benchmarks.memory_bench", str(n)],
        capture_output=True,
        text=True,
        timeout=7200,
        cwd=str(Path(training.__file__).resolve().parent.parent),
    )
    if res.returncode != 0:
        return {"error": res.stderr[-2000:]}
    return dict(json.loads(res.stdout.strip().splitlines()[-1]))


def markdown(res: dict[str, Any]) -> str:
    if "peak_rss_mb" not in res:
        return f"Memory: error {res.get('error')}"
    return (
        f"Memory: {res['env_steps']:,} env steps (B = {res['batch']}, PPC, "
        f"fast = {res['fast']}) in {res['wall_s']:.0f} s; peak RSS "
        f"{res['peak_rss_mb']:.0f} MB; RSS {res['rss_first_mb']:.0f} MB after the "
        f"first 5 % and {res['rss_last_mb']:.0f} MB at the end."
    )


if __name__ == "__main__":
    print(json.dumps(child(int(sys.argv[1]))))
