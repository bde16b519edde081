"""Rendering is bounded by the image, not by the scene: a sensing range of 1e6 m draws
only the arcs that meet the image (it once grew to 24 GB and was killed)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from formation_env.raster_coverage import ring_pixels


@pytest.mark.parametrize("dash", [None, (3.7, 1.6)])
def test_a_windowed_ring_is_the_ring_cut_to_the_window(dash):
    cx, cy, r, w = 150.3, -40.8, 180.0, 2.5
    rows, cols, cover = ring_pixels(cx, cy, r, w, dash)
    window = (0, 200, 0, 240)
    inside = (rows >= 0) & (rows < 200) & (cols >= 0) & (cols < 240)
    wr, wc, wcov = ring_pixels(cx, cy, r, w, dash, window=window)
    assert inside.sum() > 100
    want = sorted(
        zip(rows[inside].tolist(), cols[inside].tolist(), cover[inside].tolist(), strict=True)
    )
    got = sorted(zip(wr.tolist(), wc.tolist(), wcov.tolist(), strict=True))
    assert got == want


LIMITED = textwrap.dedent("""
    import resource, sys
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # 3 GiB of address space
    import numpy as np
    import formation_env
    for comm_range in (1e3, 1e6, 1e12):
        env = formation_env.make("default", render_mode="rgb_array",
                                 **{"sensing.comm_range": comm_range})
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    print("ok")
""")


def test_huge_sensing_ranges_render_in_bounded_memory():
    run = subprocess.run(
        [sys.executable, "-c", LIMITED], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0 and run.stdout.strip() == "ok", run.stderr[-2000:]


def test_the_huge_range_circle_is_still_drawn_where_it_meets_the_image():
    """The arc of a huge ring that crosses the image is drawn (not just skipped)."""
    import formation_env.raster as raster

    frame = raster.Frame(size=(320, 240))
    frame.set_view([-10.0, 10.0], [-10.0, 10.0])
    blank = frame.snapshot().copy()
    # centre far left of the view, radius reaching just into it: a nearly straight arc
    frame.circle([-1e6, 0.0], 1e6 + 5.0, 1.0, "k")
    drawn = np.any(frame.snapshot() != blank, axis=-1)
    assert drawn.sum() > 100
