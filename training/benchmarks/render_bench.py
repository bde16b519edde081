"""Frames per second of ``render_mode="rgb_array"`` (default scenario, 640 x 480).

    formation bench --only render      (in the report of a run)
    python -m training.benchmarks.render_bench [--quick] [--json FILE]

Not part of the test run. Measured on one PettingZoo env with the PPC (``formation_env``'s
renderer, ``formation_env/raster.py``): render alone, env step + render, and 60 steps
each followed by a frame (what ``gymnasium.wrappers.RecordVideo`` asks of an env, without
the video encoding). Beside it, in the same run on the same states, the previous
renderer: matplotlib artists cleared and redrawn on one Agg figure every frame (a copy of
it lives below, for this comparison only).
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from training.benchmarks.common import ppc_or_none, script_main
from training.benchmarks.repeats import spread

SIZE = (640, 480)
TARGET_FPS = 30.0


class MatplotlibRenderer:
    """The renderer before the numpy rasteriser: ``ax.clear()`` and new artists on one
    Agg figure per frame (same picture). Reference for this benchmark only."""

    def __init__(self, config: Any, size: tuple[int, int] = SIZE) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.config = config
        self.fig = Figure(figsize=(size[0] / 80, size[1] / 80), dpi=80)
        FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_subplot(1, 1, 1)
        self.trail: list[np.ndarray] = []

    def draw(self, sim: Any) -> np.ndarray:
        from matplotlib.patches import Circle

        from formation_env.geometry import rear_axle_point

        colors = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink")
        cfg, st = self.config, sim.state
        p = sim.robot_arrays()[0][0]
        self.trail.append(p[0, :2].copy())
        ax = self.ax
        ax.clear()
        a, R, D = cfg.model.robot.axle_offset, cfg.sensing.collision_radius, cfg.sensing.comm_range
        trail = np.array(self.trail)
        ax.plot(trail[:, 0], trail[:, 1], color="k", lw=0.8, alpha=0.5)
        for ob in st.episode.obstacles[0]:
            ax.add_patch(Circle(ob[:2], ob[2], color="0.3"))
            ax.add_patch(Circle(ob[:2], ob[2] + R, fill=False, ls=":", color="0.3"))
        eff, bias = st.episode.faults.evaluate(st.time)
        connected = sim.last_sensing.connected[0]
        for k, parent in enumerate(sim.parents):
            xb, yb = rear_axle_point(p[parent, 0], p[parent, 1], p[parent, 2], a)
            ok = bool(connected[k])
            ax.plot(
                [xb, p[k + 1, 0]],
                [yb, p[k + 1, 1]],
                color="0.5" if ok else "red",
                ls="-" if ok else "--",
                lw=1.0,
            )
        for i in range(p.shape[0]):
            color = "tab:red" if i == 0 else colors[(i - 1) % len(colors)]
            x, y, th = p[i]
            ax.add_patch(Circle((x, y), R / 2, color=color, alpha=0.5))
            ax.add_patch(Circle((x, y), D, fill=False, color=color, lw=0.4, alpha=0.3))
            ax.plot([x, x + 0.8 * np.cos(th)], [y, y + 0.8 * np.sin(th)], color="k", lw=1.2)
            if i > 0 and (np.any(eff[0, i - 1] < 1.0) or np.any(bias[0, i - 1] != 0.0)):
                ax.add_patch(Circle((x, y), R / 2 + 0.2, fill=False, color="orange", lw=2.0))
        centre = p[:, :2].mean(axis=0)
        span = max(8.0, float(np.ptp(p[:, :2], axis=0).max()) * 0.75 + 4.0)
        ax.set_xlim(centre[0] - span, centre[0] + span)
        ax.set_ylim(centre[1] - span * 0.75, centre[1] + span * 0.75)
        ax.set_aspect("equal")
        ax.set_title(f"{cfg.name}  t = {st.time[0]:.2f} s", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]


def _env(scenario: str = "default") -> Any:
    import formation_env

    env = formation_env.parallel_env(scenario, controller=ppc_or_none(), render_mode="rgb_array")
    env.reset(seed=0)
    env.render()  # the renderer, fonts and compiled kernels are ready
    return env


def _zero(env: Any) -> dict[str, np.ndarray]:
    return {a: np.zeros(2, dtype=np.float32) for a in env.agents}


def run(quick: bool = False) -> dict[str, Any]:
    """Frame rates (see the module doc); rounds alternate between the two renderers."""
    frames = 60 if quick else 200
    env = _env()
    ref = MatplotlibRenderer(env.config)
    ref.draw(env.sim)
    acts = _zero(env)
    step_s = render_s = ref_s = 0.0
    for _ in range(frames):  # the same states for both renderers
        t0 = time.perf_counter()
        env.step(acts)
        t1 = time.perf_counter()
        env.render()
        t2 = time.perf_counter()
        ref.draw(env.sim)
        t3 = time.perf_counter()
        step_s, render_s, ref_s = step_s + t1 - t0, render_s + t2 - t1, ref_s + t3 - t2
    env.close()
    # what RecordVideo asks for: 60 env steps, a frame after each (Gymnasium env)
    from formation_env.adapters.gymnasium_env import FormationTrackingEnv

    g = FormationTrackingEnv("default", render_mode="rgb_array")
    g.reset(seed=0)
    g.render()
    shape = g.action_space.shape
    assert shape is not None  # a Box
    zero = np.zeros(shape, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(60):
        g.step(zero)
        g.render()
    record_s = time.perf_counter() - t0
    g.close()
    return {
        "size": list(SIZE),
        "frames": frames,
        "scenario": "default",
        "render_fps": frames / render_s,
        "step_render_fps": frames / (step_s + render_s),
        "matplotlib_render_fps": frames / ref_s,
        "speedup_over_matplotlib": ref_s / render_s,
        "record_60_steps_s": record_s,
    }


def target_rows(res: dict[str, Any]) -> list[list[Any]]:
    return [
        [
            "rgb_array frames/s (default, 640x480, step + render)",
            res["step_render_fps"],
            ">= 30",
            res["step_render_fps"] >= TARGET_FPS,
        ]
    ]


def markdown(res: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"### Rendering (`rgb_array`, {res['scenario']}, {res['size'][0]}x{res['size'][1]}, "
            f"{res['frames']} frames)",
            "",
            "| renderer | frames/s (render alone) | frames/s (env step + render) |",
            "|---|---|---|",
            f"| numpy rasteriser (formation_env.raster) | {spread(res, 'render_fps', '.1f')} | "
            f"{spread(res, 'step_render_fps', '.1f')} |",
            f"| matplotlib artists (previous renderer, same states) | "
            f"{spread(res, 'matplotlib_render_fps', '.1f')} | - |",
            "",
            f"Speed-up of rendering in this run: {spread(res, 'speedup_over_matplotlib', '.1f')}x; "
            f"60 env steps with a frame after each (RecordVideo's work without encoding): "
            f"{spread(res, 'record_60_steps_s', '.2f')} s.",
            "",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    return script_main(__doc__, run, markdown, argv)


if __name__ == "__main__":
    sys.exit(main())
