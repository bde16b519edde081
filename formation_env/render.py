"""Rendering of one environment of the batch: ``rgb_array`` frames and ``human`` mode.

Draws robots (disc of radius R_m / 2 and heading), the leader's trail, obstacles (with
the R_m-inflated boundary, dotted), communication ranges, tree edges (grey when
connected, red dashed when not) and fault markers (orange ring on a follower whose
actuator is faulty), in axes that follow the formation. Frames are drawn by the numpy
rasteriser of :mod:`formation_env.raster` in matplotlib's style (~3-5 ms a frame at
640 x 480 instead of ~150 ms through matplotlib's artists); ``rgb_array`` returns
(H, W, 3) uint8, ``human`` shows the same frames in a matplotlib window.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

import numpy as np

from formation_env.config import EnvConfig
from formation_env.geometry import rear_axle_point
from formation_env.raster import Frame

_COLORS = (
    "tab:blue",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)
_DPI = 80


class Renderer:
    def __init__(self, config: EnvConfig, size: tuple[int, int] = (640, 480), human: bool = False):
        self.config = config
        self.human = human
        self.size = size
        self.frame = Frame(size, dpi=_DPI, aspect=0.75)
        self.trail: list[np.ndarray] = []
        if human:
            import matplotlib.pyplot as plt

            self._plt = plt
            self.fig = plt.figure(figsize=(size[0] / _DPI, size[1] / _DPI), dpi=_DPI)
            ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            # the image that human mode shows: each draw puts the new frame into it
            self.screen = ax.imshow(np.ones((size[1], size[0], 3)), interpolation="nearest")

    def reset(self) -> None:
        self.trail = []

    def draw(self, sim, index: int = 0) -> np.ndarray | None:
        """Draw environment ``index`` of the batch."""
        cfg = self.config
        st = sim.require_state()
        poses, _ = sim.robot_arrays()
        i0 = index
        p = poses[i0]
        self.trail.append(p[0, :2].copy())
        a = cfg.model.robot.axle_offset
        R, D = cfg.sensing.collision_radius, cfg.sensing.comm_range
        centre = p[:, :2].mean(axis=0)
        span = max(8.0, float(np.ptp(p[:, :2], axis=0).max()) * 0.75 + 4.0)
        fr = self.frame
        fr.set_view(
            (centre[0] - span, centre[0] + span), (centre[1] - span * 0.75, centre[1] + span * 0.75)
        )
        eff, bias = st.episode.faults.evaluate(st.time)
        connected = sim.last_sensing.connected[i0] if sim.last_sensing is not None else None
        # matplotlib's order: patches (in the order added), then lines
        for ob in st.episode.obstacles[i0]:
            fr.disc(ob[:2], ob[2], "0.3")
            fr.circle(ob[:2], ob[2], 1.0, "0.3")
            fr.circle(ob[:2], ob[2] + R, 1.0, "0.3", ls=":")
        for i in range(p.shape[0]):
            color = "tab:red" if i == 0 else _COLORS[(i - 1) % len(_COLORS)]
            fr.disc(p[i, :2], R / 2, color, alpha=0.5)
            fr.circle(p[i, :2], R / 2, 1.0, color, alpha=0.5)
            fr.circle(p[i, :2], D, 0.4, color, alpha=0.3)
            if i > 0 and (np.any(eff[i0, i - 1] < 1.0) or np.any(bias[i0, i - 1] != 0.0)):
                fr.circle(p[i, :2], R / 2 + 0.2, 2.0, "orange")
        fr.polyline(np.array(self.trail), 0.8, "k", alpha=0.5)
        for k, parent in enumerate(sim.parents):
            xb, yb = rear_axle_point(p[parent, 0], p[parent, 1], p[parent, 2], a)
            ok = True if connected is None else bool(connected[k])
            fr.polyline(
                np.array([[xb, yb], p[k + 1, :2]]),
                1.0,
                "0.5" if ok else "red",
                ls="-" if ok else "--",
            )
        heads = p[:, :2] + 0.8 * np.stack([np.cos(p[:, 2]), np.sin(p[:, 2])], axis=-1)
        fr.segments(p[:, :2], heads, 1.2, "k")
        img = fr.image(f"{cfg.name}  t = {st.time[i0]:.2f} s", "x [m]", "y [m]", title_pt=9)
        if self.human:
            self.screen.set_data(img)
            self._plt.pause(0.001)
            return None
        return img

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
        raise ValueError(
            "render_mode='human' needs a display, and neither DISPLAY nor "
            "WAYLAND_DISPLAY is set; use render_mode='rgb_array' to get frames"
        )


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
