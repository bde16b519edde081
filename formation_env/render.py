"""Headless rendering of one environment (batch index 0) with matplotlib's Agg canvas.

Draws robots (footprint, heading), the leader's path, obstacles, communication ranges,
tree edges (solid when connected, red dashed when not) and fault markers (orange ring on
a follower whose actuator is faulty). ``rgb_array`` returns (H, W, 3) uint8.
"""

from __future__ import annotations

import os
import sys
from typing import Sequence

import numpy as np

from formation_env.config import EnvConfig
from formation_env.geometry import rear_axle_point

_COLORS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
           "tab:cyan", "tab:gray")


class Renderer:
    def __init__(self, config: EnvConfig, size: tuple[int, int] = (640, 480), human: bool = False):
        import matplotlib

        if not human:
            matplotlib.use("Agg", force=False)
        from matplotlib.figure import Figure

        self.config = config
        self.human = human
        self.size = size
        if human:
            import matplotlib.pyplot as plt

            self._plt = plt
            self.fig = plt.figure(figsize=(size[0] / 80, size[1] / 80), dpi=80)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            self.fig = Figure(figsize=(size[0] / 80, size[1] / 80), dpi=80)
            FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_subplot(1, 1, 1)
        self.trail: list[np.ndarray] = []

    def reset(self) -> None:
        self.trail = []

    def draw(self, sim, index: int = 0) -> np.ndarray | None:
        """Draw environment ``index`` of the batch."""
        from matplotlib.patches import Circle

        cfg = self.config
        st = sim.require_state()
        poses, _ = sim.robot_arrays()
        i0 = index
        p = poses[i0]
        self.trail.append(p[0, :2].copy())
        ax = self.ax
        ax.clear()
        a = cfg.model.robot.axle_offset
        R, D = cfg.sensing.collision_radius, cfg.sensing.comm_range
        trail = np.array(self.trail)
        ax.plot(trail[:, 0], trail[:, 1], color="k", lw=0.8, alpha=0.5)
        for ob in st.episode.obstacles[i0]:
            ax.add_patch(Circle(ob[:2], ob[2], color="0.3"))
            ax.add_patch(Circle(ob[:2], ob[2] + R, fill=False, ls=":", color="0.3"))
        eff, bias = st.episode.faults.evaluate(st.time)
        connected = sim.last_sensing.connected[i0] if sim.last_sensing is not None else None
        for k, parent in enumerate(sim.parents):
            xb, yb = rear_axle_point(p[parent, 0], p[parent, 1], p[parent, 2], a)
            ok = True if connected is None else bool(connected[k])
            ax.plot([xb, p[k + 1, 0]], [yb, p[k + 1, 1]], color="0.5" if ok else "red",
                    ls="-" if ok else "--", lw=1.0)
        for i in range(p.shape[0]):
            color = "tab:red" if i == 0 else _COLORS[(i - 1) % len(_COLORS)]
            x, y, th = p[i]
            ax.add_patch(Circle((x, y), R / 2, color=color, alpha=0.5))
            ax.add_patch(Circle((x, y), D, fill=False, color=color, lw=0.4, alpha=0.3))
            ax.plot([x, x + 0.8 * np.cos(th)], [y, y + 0.8 * np.sin(th)], color="k", lw=1.2)
            if i > 0 and (np.any(eff[i0, i - 1] < 1.0) or np.any(bias[i0, i - 1] != 0.0)):
                ax.add_patch(Circle((x, y), R / 2 + 0.2, fill=False, color="orange", lw=2.0))
        centre = p[:, :2].mean(axis=0)
        span = max(8.0, float(np.ptp(p[:, :2], axis=0).max()) * 0.75 + 4.0)
        ax.set_xlim(centre[0] - span, centre[0] + span)
        ax.set_ylim(centre[1] - span * 0.75, centre[1] + span * 0.75)
        ax.set_aspect("equal")
        ax.set_title(f"{cfg.name}  t = {st.time[i0]:.2f} s", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        if self.human:
            self._plt.pause(0.001)
            return None
        self.fig.canvas.draw()
        buf = np.asarray(self.fig.canvas.buffer_rgba())  # type: ignore[attr-defined]
        return buf[..., :3].copy()

    def close(self) -> None:
        if self.human:
            self._plt.close(self.fig)


def display_available() -> bool:
    """Whether a window can be opened: always on macOS and Windows, elsewhere only with an
    X11 or Wayland display."""
    if sys.platform == "darwin" or os.name == "nt":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def usable_render_modes(modes: Sequence[str]) -> list[str]:
    """``modes`` without ``"human"`` when there is no display (an env's
    ``metadata["render_modes"]`` lists what works on this machine)."""
    return [m for m in modes if m != "human" or display_available()]


def check_render_mode(mode: str | None, allowed: Sequence[str]) -> None:
    """ValueError unless ``mode`` is None or one of ``allowed``; ``"human"`` also needs a
    display (without one matplotlib would draw into nothing, silently)."""
    if mode is not None and mode not in allowed:
        raise ValueError(f"render_mode must be one of {tuple(allowed)} or None; got {mode!r}")
    if mode == "human" and not display_available():
        raise ValueError("render_mode='human' needs a display, and neither DISPLAY nor "
                         "WAYLAND_DISPLAY is set; use render_mode='rgb_array' to get frames")


def render_single(env) -> np.ndarray | None:
    """``render()`` of a single-environment adapter with attributes ``render_mode``,
    ``sim``, ``config`` and ``_renderer`` (created lazily)."""
    if env.render_mode is None:
        return None
    if env.sim.state is None:
        raise RuntimeError("call reset() before render()")
    if env._renderer is None:
        env._renderer = Renderer(env.config, human=env.render_mode == "human")
        env._renderer.reset()
    return env._renderer.draw(env.sim)


def close_renderer(env) -> None:
    if env._renderer is not None:
        env._renderer.close()
        env._renderer = None
