"""The numpy rasteriser behind ``rgb_array`` rendering and the episode GIF, and the
environment frames drawn with it (what they show, ``human`` mode)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import formation_env
from formation_env.raster import Frame, rgb, text_bitmap
from formation_env.render import Renderer


def ink(frame: Frame) -> float:
    """Darkness of the plot area: sum over pixels of (1 - grey level) [px]."""
    return float((1.0 - frame.plot.astype(float).mean(axis=-1) / 255.0).sum())


def fresh(size=(640, 480)) -> Frame:
    fr = Frame(size, dpi=80)
    fr.set_view((0.0, 16.0), (0.0, 12.0))  # ~30.8 px per m
    return fr


def test_disc_covers_its_area_and_is_clipped_to_the_plot_area():
    fr = fresh()
    scale = fr.width / 16.0
    fr.disc((8.0, 6.0), 1.0, "k")
    assert ink(fr) == pytest.approx(math.pi * scale**2, rel=0.01)
    centre = fr.to_px(np.array([8.0, 6.0])).astype(int)
    assert tuple(fr.plot[centre[1], centre[0]]) == (0, 0, 0)
    half = fresh()
    half.disc((0.0, 6.0), 1.0, "k", alpha=0.5)  # centred on the left edge: half of it shows
    assert ink(half) == pytest.approx(0.25 * math.pi * scale**2, rel=0.03)
    away = fresh()
    away.disc((-50.0, 6.0), 1.0, "k")
    away.circle((-50.0, 6.0), 1.0, 2.0, "k")
    assert ink(away) == 0.0


def test_strokes_have_the_ink_of_their_width_and_dashes_less():
    rates = {}
    for ls in ("-", "--", ":"):
        fr = fresh()
        fr.polyline(np.array([[2.0, 6.0], [14.0, 6.0]]), 2.0, "k", ls=ls)
        rates[ls] = ink(fr)
    length, w = 12.0 * fresh().width / 16.0, 2.0 * 80 / 72
    assert rates["-"] == pytest.approx(length * w, rel=0.03)
    assert rates["--"] == pytest.approx(length * w * 3.7 / 5.3, rel=0.08)
    assert rates[":"] < rates["--"] < rates["-"]
    # a closed circle: its circumference times its width, whatever the sampling
    fr = fresh()
    fr.circle((8.0, 6.0), 4.0, 1.0, "k")
    assert ink(fr) == pytest.approx(2 * math.pi * 4.0 * fr.width / 16.0 * 80 / 72, rel=0.05)


def test_overlapping_strokes_of_one_path_do_not_darken_twice():
    fr = fresh()
    fr.polyline(np.array([[2.0, 6.0], [14.0, 6.0], [2.0, 6.0]]), 1.0, "k", alpha=0.5)
    once = fresh()
    once.polyline(np.array([[2.0, 6.0], [14.0, 6.0]]), 1.0, "k", alpha=0.5)
    end = int(fr.to_px(np.array([14.0, 6.0]))[0])  # the turn: samples fall elsewhere there
    diff = np.abs(fr.plot.astype(int) - once.plot.astype(int))
    assert diff[:, : end - 2].max() <= 1 and diff.max() <= 8
    assert fr.plot.min() >= 127  # alpha 0.5 black on white, never darker


def test_colours_alpha_and_snapshot():
    fr = fresh()
    bg = fr.snapshot()
    fr.disc((8.0, 6.0), 2.0, "tab:red", alpha=0.5)
    c = fr.to_px(np.array([8.0, 6.0])).astype(int)
    want = 0.5 * 255 * rgb("tab:red") + 0.5 * 255
    assert np.abs(fr.plot[c[1], c[0]].astype(float) - want).max() <= 1.0
    fr.restore(bg)
    assert ink(fr) == 0.0


def test_image_has_frame_ticks_labels_and_title():
    fr = fresh()
    img = fr.image("title t = 1.00 s", "x [m]", "y [m]")
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    L, T, W, H = fr.left, fr.top, fr.width, fr.height
    dark = img.mean(axis=-1) < 128
    assert dark[T - 1, L : L + W].all() and dark[T + H, L : L + W].all()  # the frame
    assert dark[T + H + 5 : T + H + 30, L : L + W].sum() > 100  # x tick labels
    assert dark[T : T + H, : L - 8].sum() > 100  # y tick labels and label
    assert dark[: T - 2, L : L + W].sum() > 50  # title
    assert not dark[T + 2 : T + H - 2, L + 2 : L + W - 2].any()  # empty plot area
    # the same axes again: the chrome is reused, the result identical
    assert np.array_equal(fr.image("title t = 1.00 s", "x [m]", "y [m]"), img)
    alpha, descent = text_bitmap("x [m]", 10.0, 80.0)
    assert alpha.max() > 0.9 and descent > 0


def test_bad_arguments_name_what_is_wrong():
    fr = fresh()
    with pytest.raises(ValueError, match="view"):
        fr.set_view((1.0, 1.0), (0.0, 1.0))
    with pytest.raises(ValueError, match="view"):
        fr.set_view((0.0, float("nan")), (0.0, 1.0))
    with pytest.raises(ValueError, match="ls"):
        fr.polyline(np.zeros((2, 2)), 1.0, "k", ls="-.")
    with pytest.raises(ValueError, match="size"):
        Frame((10, 10))
    before = fr.snapshot()
    fr.polyline(np.array([[np.nan, 1.0], [np.inf, 2.0]]), 1.0, "k")  # nothing finite to draw
    assert np.array_equal(fr.snapshot(), before)


def _frame_of(env) -> tuple[np.ndarray, Renderer]:
    img = env.render()
    return img, env._renderer


def test_env_frame_shows_robots_obstacles_faults_and_broken_links():
    # no inner controller: the followers stand still, the leader drives out of range;
    # faults-heavy has actuator faults and obstacles
    env = formation_env.parallel_env("faults-heavy", controller=None, render_mode="rgb_array")
    env.reset(seed=1)
    for _ in range(200):
        env.step({a: np.zeros(2) for a in env.agents})
    img, renderer = _frame_of(env)
    fr = renderer.frame
    poses, _ = env.sim.robot_arrays()
    L, T = fr.left, fr.top
    for i, colour in enumerate(("tab:red", "tab:blue", "tab:green", "tab:purple")):
        c, r = fr.to_px(poses[0, i, :2] + np.array([0.35, 0.35])).astype(int)
        want = 0.5 * 255 * rgb(colour) + 0.5 * 255
        assert np.abs(img[T + r, L + c].astype(float) - want).max() <= 2.0, i
    px = img.reshape(-1, 3).astype(int)
    red = (px[:, 0] > 200) & (px[:, 1] < 60) & (px[:, 2] < 60)  # dashed red link
    orange = (px[:, 0] > 230) & (px[:, 1] > 140) & (px[:, 1] < 190) & (px[:, 2] < 40)
    grey_obstacle = np.all(np.abs(px - 77) <= 2, axis=1)  # "0.3" filled disc
    assert not env.sim.last_sensing.connected[0].all()
    assert red.sum() > 20 and orange.sum() > 20 and grey_obstacle.sum() > 100
    eff, bias = env.sim.state.episode.faults.evaluate(env.sim.state.time)
    assert ((eff[0] < 1.0) | (bias[0] != 0.0)).any()
    # a new episode starts a new trail
    env.reset(seed=2)
    env.render()
    assert len(env._renderer.trail) == 1
    env.close()


@pytest.mark.filterwarnings("ignore:.*non-interactive")
def test_human_mode_shows_the_rgb_frame(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.setenv("DISPLAY", ":0")  # human mode needs a display; Agg draws off-screen
    env = formation_env.parallel_env("default", controller=None, render_mode="human")
    env.reset(seed=0)  # human mode renders on reset and step
    env.step({a: np.zeros(2) for a in env.agents})
    shown = np.asarray(env._renderer.screen.get_array())
    twin = formation_env.parallel_env("default", controller=None, render_mode="rgb_array")
    twin.reset(seed=0)
    twin.render()
    twin.step({a: np.zeros(2) for a in twin.agents})
    assert np.array_equal(shown, twin.render())
    env.close()
    twin.close()


def test_growing_paths_reveal_incrementally_what_a_full_draw_shows():
    from formation_env.raster import GrowingPaths

    t = np.linspace(0.0, 2.0 * np.pi, 120)
    paths = np.stack(
        [
            np.stack([8 + 5 * np.cos(t), 6 + 4 * np.sin(2 * t)], -1),  # crosses itself
            np.stack([2 + 0.1 * np.arange(120), 6 + 0 * t], -1),
        ]
    )
    paths[1, 40:60] = paths[1, 40]  # standing still for a while
    colors = ("tab:blue", "tab:orange")

    def grown(steps):
        fr = fresh()
        fr.disc((8.0, 6.0), 1.0, "0.35")  # a static background
        g = GrowingPaths(fr, paths, 0.9, colors, alpha=0.7)
        for k in steps:
            g.reveal(k)
        return fr, g

    fr, g = grown(range(0, 120, 7))
    direct, _ = grown([119])
    assert np.array_equal(fr.snapshot(), direct.snapshot())  # incremental == at once
    full = fresh()
    full.disc((8.0, 6.0), 1.0, "0.35")
    for path, c in zip(paths, colors, strict=True):
        full.polyline(path[:120], 0.9, c, alpha=0.7)
    diff = np.abs(fr.snapshot().astype(int) - full.snapshot().astype(int))
    assert diff.max() <= 40 and diff.mean() < 0.2  # the same strokes, sampled differently
    half, _ = grown([59])
    bg = fresh()
    bg.disc((8.0, 6.0), 1.0, "0.35")
    assert 0.3 < (ink(half) - ink(bg)) / (ink(fr) - ink(bg)) < 0.7
    with pytest.raises(ValueError, match="t must not decrease"):
        g.reveal(10)
