"""``compile``: cold start of the numba kernels up to a first PPC env step (empty cache,
in a subprocess) and warm load (cache filled)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from typing import Any

_CHILD = """
import json, time
import numpy as np
t0 = time.perf_counter()
from formation_env.compiled import jit
from formation_env.core import FormationSim
from formation_env.presets import get_preset
from formation_env.warmup import warm_up
t1 = time.perf_counter()
w = warm_up(None)  # the physics alone
t2 = time.perf_counter()
sim = FormationSim(get_preset("obstacles"), batch_size=1, controller="ppc")
sim.reset(0)  # compiled sensing and observation
sim.step(np.zeros((1, sim.num_followers, 2)))  # compiled PPC and the fused env step
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "warm_up_s": w, "first_step_s": t3 - t2,
                  "available": jit.AVAILABLE}))
"""


def run(quick: bool = False) -> dict[str, Any]:
    """Cold start (empty numba cache) and warm start (cache filled) up to the first env
    step with the PPC (every compiled piece: physics, sensing, observation, PPC, fused
    step), each in a fresh interpreter with ``NUMBA_CACHE_DIR`` pointing to a temporary
    directory; ``*_physics_s`` is the physics kernel alone. ``quick`` changes nothing."""
    from formation_env.compiled import jit

    if not jit.AVAILABLE:
        return {"available": False, "note": "numba not installed: numpy path only"}
    out: dict[str, Any] = {"available": True}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            res = subprocess.run(
                [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, timeout=600
            )
            if res.returncode != 0:
                return {"available": True, "error": res.stderr[-2000:]}
            data = json.loads(res.stdout.strip().splitlines()[-1])
            out[f"{label}_physics_s"] = data["warm_up_s"]
            out[f"{label}_s"] = data["warm_up_s"] + data["first_step_s"]  # to a first PPC step
            out[f"{label}_import_s"] = data["import_s"]
    out.update(demo_times())
    return out


_DEMO = (
    "from training.cli import main; raise SystemExit(main(['demo', '--out', {out!r}, "
    "'--no-progress']))"
)


def demo_times() -> dict[str, Any]:
    """Wall time of ``formation demo`` (a fresh interpreter: imports, kernels, 8 episodes of
    the default scenario, figures and GIF) with an empty numba cache (``demo_cold_s``: the
    first demo after an install) and again with it filled (``demo_warm_s``)."""
    import time

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as folder:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            t0 = time.perf_counter()
            res = subprocess.run(
                [sys.executable, "-c", _DEMO.format(out=folder)],
                env=env,
                capture_output=True,
                text=True,
                timeout=900,
            )
            if res.returncode != 0:
                return {"demo_error": res.stderr[-2000:]}
            out[f"demo_{label}_s"] = time.perf_counter() - t0
    return out


def markdown(res: dict[str, Any]) -> str:
    if "cold_s" in res:
        from training.benchmarks.repeats import spread

        return (
            f"Compile, up to the first PPC env step: cold start (empty cache) "
            f"{spread(res, 'cold_s', '.1f')} s (the physics kernel alone "
            f"{spread(res, 'cold_physics_s', '.1f')} s), warm start (cache "
            f"filled) {spread(res, 'warm_s', '.2f')} s. `formation demo` in a fresh "
            f"interpreter (8 episodes, figures, GIF): {spread(res, 'demo_cold_s', '.1f')} s "
            f"with an empty cache (the first demo after an install), "
            f"{spread(res, 'demo_warm_s', '.1f')} s with it filled."
        )
    return f"Compile: {res.get('note') or res.get('error')}"
