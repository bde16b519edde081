"""``float32``: the bare kernel in float32 against float64: speed and trajectory error."""

from __future__ import annotations

from typing import Any

import numpy as np

from training.benchmarks.batched_bench import bare_kernel_rate
from training.benchmarks.common import table
from training.benchmarks.repeats import cell


def run(quick: bool = False) -> dict[str, Any]:
    """Bare kernel speed in float32 vs float64, and the float32 trajectory error over a
    30 s episode (6000 RK4 steps) with a time-varying torque."""
    from formation_env.config import RobotParams
    from formation_env.dynamics import PlantCoefficients, plant_coefficients, rk4_followers

    b, f = (256, 16) if quick else (1024, 16)
    speed = {
        str(np.dtype(dt)): bare_kernel_rate(b, f, dt, 0.2 if quick else 0.5)
        for dt in (np.float64, np.float32, np.float64, np.float32)
    }  # interleaved, last wins
    nominal = plant_coefficients("printed", RobotParams())
    rng = np.random.default_rng(1)
    n, h, steps = 64, 0.005, 6000
    amp = rng.uniform(1.0, 10.0, (n, 2))
    freq = rng.uniform(0.2, 2.0, (n, 2))
    finals = {}
    for dt in (np.float64, np.float32):
        k = PlantCoefficients(
            **{
                name: np.full(n, float(getattr(nominal, name)), dtype=dt)
                for name in nominal.__dataclass_fields__
            }
        )
        state = np.zeros((n, 5), dtype=dt)
        traj = []
        for s in range(steps):
            t = s * h  # time kept in float64 (a float32 clock drifts by ~1e-3 s over 30 s)
            torque = (amp * np.sin(freq * t)).astype(dt)
            state = rk4_followers(
                state,
                torque,
                lambda _t, dt=dt: np.zeros((n, 2), dt),
                np.full(n, t, dtype=dt),
                h,
                k,
                0.3,
            )
            if s % 100 == 99:
                traj.append(state.astype(np.float64))
        finals[str(np.dtype(dt))] = np.array(traj)
    err = finals["float32"] - finals["float64"]
    pos_err = float(np.max(np.hypot(err[..., 0], err[..., 1])))
    head_err = float(np.max(np.abs(err[..., 2])))
    travel = float(np.max(np.hypot(finals["float64"][-1, :, 0], finals["float64"][-1, :, 1])))
    return {
        "batch": b,
        "followers": f,
        "float64_robot_steps_per_s": speed["float64"],
        "float32_robot_steps_per_s": speed["float32"],
        "speedup": speed["float32"] / speed["float64"],
        "max_position_error_m": pos_err,
        "max_heading_error_rad": head_err,
        "max_distance_travelled_m": travel,
    }


def markdown(res: dict[str, Any]) -> str:
    return "\n".join(
        [
            "### float32 vs float64 (bare numpy kernel)",
            "",
            table(
                [
                    "B x F",
                    "float64 robot-steps/s",
                    "float32 robot-steps/s",
                    "speed-up",
                    "max position error after 30 s [m]",
                    "max heading error [rad]",
                ],
                [
                    [
                        f"{res['batch']} x {res['followers']}",
                        *[
                            cell(res, k)
                            for k in (
                                "float64_robot_steps_per_s",
                                "float32_robot_steps_per_s",
                                "speedup",
                                "max_position_error_m",
                                "max_heading_error_rad",
                            )
                        ],
                    ]
                ],
            ),
        ]
    )
