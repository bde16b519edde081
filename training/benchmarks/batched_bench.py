"""``batched``: the batched core: robot-sub-steps/s (physics + controller) against batch
size and followers (3, 16), the compiled and the numpy path, the physics alone, beside a
bare numpy RK4 kernel of the same 5-state model (:func:`bare_kernel_rate`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from training.benchmarks.common import (
    gc_off,
    load_average,
    log,
    measure_new,
    paths,
    ppc_or_none,
    table,
)
from training.benchmarks.repeats import cell


def bare_kernel_rate(
    batch: int, followers: int, dtype: Any = np.float64, min_time: float = 0.3
) -> float:
    """Robot-steps/s of a bare batched RK4 step of the 5-state model in plain numpy:
    :func:`formation_env.dynamics.rk4_followers` with a held torque and a constant
    disturbance (no faults, leader, events, controller or accumulators)."""
    from formation_env.config import RobotParams
    from formation_env.dynamics import PlantCoefficients, plant_coefficients, rk4_followers

    nominal = plant_coefficients("printed", RobotParams())
    shape = (batch, followers)
    k = PlantCoefficients(
        **{
            name: np.full(shape, float(getattr(nominal, name)), dtype=dtype)
            for name in nominal.__dataclass_fields__
        }
    )
    rng = np.random.default_rng(0)
    state = rng.uniform(-1.0, 1.0, shape + (5,)).astype(dtype)
    torque = rng.uniform(-5.0, 5.0, shape + (2,)).astype(dtype)
    dist = np.full(shape + (2,), 0.3, dtype=dtype)
    t = np.zeros(batch, dtype=dtype)
    step = lambda s: rk4_followers(s, torque, lambda _t: dist, t, 0.005, k, 0.3)  # noqa: E731
    state = step(state)
    reps, wall = 0, 0.0
    with gc_off():
        t0 = time.perf_counter()
        while wall < min_time or reps < 3:
            state = step(state)
            reps += 1
            wall = time.perf_counter() - t0
    return reps * batch * followers / wall


def run(quick: bool = False) -> dict[str, Any]:
    """Robot-sub-steps/s of FormationSim.step (physics + controller) against batch size."""
    from formation_env.presets import get_preset

    controller = ppc_or_none()
    batches = (1, 16, 256, 1024) if quick else (1, 4, 16, 64, 256, 1024, 4096)
    min_time = 0.3 if quick else 1.0  # seconds per measurement
    rows = []
    for preset in ("default", "large"):
        cfg = get_preset(preset)
        torque_cfg = cfg.replace(**{"action.mode": "torque"})
        f, n_sub = cfg.num_followers, cfg.sim.substeps
        for b in batches:
            robots = b * f
            row: dict[str, Any] = {"preset": preset, "followers": f, "batch": b, "robots": robots}
            for label, fast in paths():
                for kind, c, ctrl in (("ppc", cfg, controller), ("physics", torque_cfg, None)):
                    steps, wall = measure_new(c, b, ctrl, fast, min_time)
                    row[f"{label}_{kind}"] = robots * n_sub * steps / wall
            row["bare_numpy"] = bare_kernel_rate(b, f, min_time=0.15 if quick else 0.4)
            row["load"] = load_average()
            rows.append(row)
            log(
                f"  batched {preset} B={b}: "
                + ", ".join(
                    f"{k}={v:.3g}" for k, v in row.items() if isinstance(v, float) and k != "load"
                )
            )
    return {"controller": controller, "rows": rows}


def markdown(res: dict[str, Any]) -> str:
    cols = [
        c
        for c in ("fast_ppc", "numpy_ppc", "fast_physics", "numpy_physics", "bare_numpy")
        if any(c in r for r in res["rows"])
    ]
    return "\n".join(
        [
            f"### Batched core: robot-sub-steps/s (controller: {res['controller']})",
            "",
            "`*_ppc`: FormationSim.step with the PPC inner loop (sensing, controller, "
            "physics, events, statistics); `*_physics`: torque mode, no inner loop; "
            "`bare_numpy`: `dynamics.rk4_followers` alone (robot-steps/s).",
            "",
            table(
                ["F", "B", *cols],
                [[r["followers"], r["batch"], *[cell(r, c) for c in cols]] for r in res["rows"]],
            ),
        ]
    )
