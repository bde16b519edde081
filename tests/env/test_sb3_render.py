"""Rendering of the SB3 VecEnv: ``make(api="sb3", render_mode="rgb_array")``, SB3's
``render_mode`` attribute contract, ``get_images()`` (one frame per sub-env, the
environment's), ``render()`` (one frame per environment, tiled as SB3 tiles a
DummyVecEnv's), and a short ``VecVideoRecorder`` run into tmp_path.

moviepy (which ``VecVideoRecorder`` needs to encode) is not a dependency of this package:
when it is missing, the recorder runs against a stand-in ``moviepy`` module whose clip
writes the frames it was given to ``<video>.npz`` (everything of the recorder runs but the
encoding); with moviepy installed the real mp4 is written."""

from __future__ import annotations

import importlib.util
import sys
import types
import warnings

import numpy as np
import pytest
from conftest import quiet, short

import formation_env

pytest.importorskip("stable_baselines3")

F = 3


def sb3(num_envs=4, render_mode="rgb_array", make_config=quiet):
    return formation_env.make(
        make_config(**{"sim.duration": 0.5}),
        api="sb3",
        num_envs=num_envs,
        controller=None,
        render_mode=render_mode,
    )


def test_render_mode_contract():
    env = sb3()
    assert env.render_mode == "rgb_array"
    assert env.get_attr("render_mode") == ["rgb_array"] * env.num_envs
    assert env.metadata["render_fps"] == 20  # 1 / env_dt
    assert "rgb_array" in env.metadata["render_modes"]
    plain = sb3(render_mode=None)
    assert plain.render_mode is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's "no render_mode" warning
        assert plain.render() is None
    assert plain.get_images() == [None] * plain.num_envs
    with pytest.raises(ValueError, match="render_mode"):
        sb3(render_mode="human")
    with pytest.raises(RuntimeError, match="reset"):
        env.render()


def test_get_images_and_render_draw_each_environment():
    from formation_env.render import Renderer

    env = sb3(num_envs=2, make_config=short)  # each environment its own draws
    env.reset()
    env.step(np.zeros((env.num_envs, 2), np.float32))
    images = env.get_images()
    assert len(images) == 2 * F
    for i, img in enumerate(images):
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        assert img is images[(i // F) * F]  # the followers of an environment share it
    assert not np.array_equal(images[0], images[F])  # two different formations
    # environment b's frame is what the renderer draws of environment b
    for b in range(2):
        ref = Renderer(env.config)
        ref.draw(env.sim, index=b)  # the trail: one point per earlier draw (one)
        np.testing.assert_array_equal(ref.draw(env.sim, index=b), images[b * F])
    tiled = env.render()
    h, w, _ = images[0].shape
    assert tiled.shape == (2 * h, w, 3)  # SB3's tile of two frames: one above the other
    np.testing.assert_array_equal(tiled[h:], env.get_images()[F])
    one = sb3(num_envs=1)
    one.reset()
    assert one.render().shape == (h, w, 3)  # environment 0 alone


def stand_in_moviepy(monkeypatch, written: list) -> None:
    """A ``moviepy`` whose ImageSequenceClip saves the frames (no encoder needed)."""

    class ImageSequenceClip:
        def __init__(self, frames, fps):
            self.frames, self.fps = [np.asarray(f) for f in frames], fps

        def write_videofile(self, path, **_):
            np.savez(path + ".npz", frames=np.stack(self.frames), fps=self.fps)
            written.append(path + ".npz")

    names = ["moviepy", "moviepy.video", "moviepy.video.io", "moviepy.video.io.ImageSequenceClip"]
    for name in names:
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    sys.modules[names[-1]].ImageSequenceClip = ImageSequenceClip  # type: ignore[attr-defined]


def test_vec_video_recorder_records_the_vec_env(tmp_path, monkeypatch):
    from stable_baselines3.common.vec_env import VecVideoRecorder

    written: list[str] = []
    real = importlib.util.find_spec("moviepy") is not None
    if not real:
        stand_in_moviepy(monkeypatch, written)
    venv = formation_env.make(
        "default",
        api="sb3",
        num_envs=4,
        render_mode="rgb_array",
        controller=None,
        **{"sim.duration": 1.0},
    )
    rec = VecVideoRecorder(venv, str(tmp_path / "vid"), lambda s: s == 0, 10)
    rec.reset()
    for _ in range(12):
        rec.step(np.zeros((rec.num_envs, 2), np.float32))
    rec.close()
    if real:
        videos = list((tmp_path / "vid").glob("*.mp4"))
        assert len(videos) == 1 and videos[0].stat().st_size > 0
        return
    assert len(written) == 1 and written[0].startswith(str(tmp_path / "vid"))
    data = np.load(written[0])
    frames = data["frames"]
    assert int(data["fps"]) == 20
    assert frames.shape[0] == 11  # the reset's frame and 10 steps
    h, w, _ = venv.get_images()[0].shape
    assert frames.shape[1:] == (2 * h, 2 * w, 3)  # 4 environments tiled 2 x 2
    assert frames.dtype == np.uint8 and not np.array_equal(frames[0], frames[-1])
