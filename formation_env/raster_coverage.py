"""Pixel coverage for :mod:`formation_env.raster`: which pixels a stroke, a dashed stroke
or a ring covers and by how much, and how a colour is laid over them.

A polyline is sampled every :data:`SAMPLE` px along its centre line (:func:`arc_samples`,
dashes with matplotlib's patterns :data:`DASHES` and butt caps); each sample covers the
pixels of the strip around its piece of centre line (a 1-D box filter,
:func:`strip_coverage`), and a pixel takes the largest coverage of any sample
(:func:`stroke_coverage`), so a stroke never darkens where it overlaps itself. A circle is
covered by each pixel's exact distance to it (:func:`ring_pixels`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

DASHES = {"-": None, "--": (3.7, 1.6), ":": (1.0, 1.65)}  # matplotlib's, in units of lw
SAMPLE = 0.5  # px between samples along a stroke


@lru_cache(maxsize=256)
def rgb(color) -> np.ndarray:
    """A matplotlib colour spec (hashable) as float32 RGB in [0, 1]."""
    from matplotlib.colors import to_rgb

    out = np.asarray(to_rgb(color), dtype=np.float32)
    out.setflags(write=False)
    return out


def strip_coverage(d: np.ndarray, half_width: float) -> np.ndarray:
    """Share of a pixel covered by a strip of half-width w/2 whose centre line passes at
    distance d from the pixel's centre (1-D box filter)."""
    return np.clip(np.minimum(d + half_width, 0.5) - np.maximum(d - half_width, -0.5), 0.0, 1.0)


def arc_samples(length: float, w: float, dash: tuple[float, float] | None) -> np.ndarray:
    """Arc-length positions [px] of the samples of a stroke of ``length`` and width w:
    every half pixel, or, dashed (on, off in units of w, butt caps as in matplotlib), the
    centre lines of the dashes shortened by w/2 at each end (a sample reaches w/2 around
    itself), at least one sample per dash."""
    if dash is None:
        return np.linspace(0.0, length, max(int(math.ceil(length / SAMPLE)), 0) + 1)
    on, period = dash[0] * w, (dash[0] + dash[1]) * w
    if on > w:
        pattern = np.linspace(w / 2.0, on - w / 2.0, int(math.ceil((on - w) / SAMPLE)) + 1)
    else:
        pattern = np.array([on / 2.0])
    s = (np.arange(int(length // period) + 1)[:, None] * period + pattern[None, :]).ravel()
    return s[s <= length]


def blend(pixels: np.ndarray, cover: np.ndarray, color, alpha: float) -> np.ndarray:
    """uint8 pixels (..., 3) with ``color`` laid over them at opacity alpha * cover."""
    a = (alpha * cover)[..., None]
    return (pixels * (1.0 - a) + a * (255.0 * rgb(color)) + 0.5).astype(np.uint8)


def stroke_entries(
    samples: np.ndarray, tangent: np.ndarray, w: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every (row, col, coverage > 0) that the samples (n, 2) (column, row in px; unit
    tangents (n, 2)) of a stroke of width w [px] give, in sample order, and the number of
    entries of each sample. A sample stands for the piece of centre line within half a
    sample spacing of it; a pixel is covered by the strip around that piece (1-D box
    filter)."""
    reach = int(math.ceil(w / 2.0 + 0.5))
    sx, sy = samples[:, 0], samples[:, 1]
    ix, iy = np.floor(sx), np.floor(sy)
    off = np.arange(-reach, reach + 1)
    dx = ((off + 0.5)[None, :] - (sx - ix)[:, None]).astype(np.float32)[:, None, :]
    dy = ((off + 0.5)[None, :] - (sy - iy)[:, None]).astype(np.float32)[:, :, None]
    tx = tangent[:, 0, None, None].astype(np.float32)
    ty = tangent[:, 1, None, None].astype(np.float32)
    along = np.maximum(np.abs(dx * tx + dy * ty) - np.float32(SAMPLE / 2.0), 0.0)
    cover = strip_coverage(np.sqrt((dy * tx - dx * ty) ** 2 + along**2), w / 2.0)
    hit = cover > 0.0
    rows = (iy.astype(np.int64)[:, None, None] + off[None, :, None]).repeat(len(off), 2)[hit]
    cols = (ix.astype(np.int64)[:, None, None] + off[None, None, :]).repeat(len(off), 1)[hit]
    return rows, cols, cover[hit].astype(np.float32), hit.reshape(len(sx), -1).sum(axis=1)


def stroke_coverage(
    samples: np.ndarray, tangent: np.ndarray, w: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, coverage) of the pixels a stroke covers (see :func:`stroke_entries`), each
    pixel once with the largest coverage of any sample (so a stroke never darkens twice
    where it overlaps itself)."""
    rows, cols, cover, _ = stroke_entries(samples, tangent, w)
    if len(rows) == 0:
        return rows, cols, cover
    r0, c0 = int(rows.min()), int(cols.min())
    bw = int(cols.max()) + 1 - c0
    local = (rows - r0) * bw + (cols - c0)
    best = np.zeros((int(rows.max()) + 1 - r0) * bw, np.float32)
    np.maximum.at(best, local, cover)
    order = np.arange(len(local))
    owner = np.empty(best.shape, np.int64)
    owner[local] = order  # one entry per pixel keeps its own position, whichever
    local = local[owner[local] == order]
    return local // bw + r0, local % bw + c0, best[local]


def ring_pixels(
    cx: float,
    cy: float,
    r: float,
    w: float,
    dash: tuple[float, float] | None,
    window: tuple[int, int, int, int] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, cols, coverage) of a circle of radius r and width w [px] centred at
    (cx, cy) px: the pixels of the annulus around it, row by row, covered by their exact
    distance to the circle; dashed along the arc (butt caps, 1-D box filter). With
    ``window`` = (row0, row1, col0, col1) only the pixels inside it: the work and memory
    are then bounded by the window, whatever the radius."""
    m = w / 2.0 + 1.0
    r_out, r_in = r + m, max(r - m, 0.0)
    lo, hi = math.floor(cy - r_out), math.ceil(cy + r_out) + 1
    if window is not None:
        lo, hi = max(lo, window[0]), min(hi, window[1])
    row = np.arange(lo, max(hi, lo))
    dy = row + 0.5 - cy
    xo = np.sqrt(np.maximum(r_out * r_out - dy * dy, 0.0))
    xi = np.sqrt(np.maximum(r_in * r_in - dy * dy, 0.0))
    l0, l1 = np.floor(cx - xo), np.ceil(cx - xi)  # the left and right runs of each row
    r1 = np.ceil(cx + xo)
    r0 = np.maximum(np.floor(cx + xi), l1)
    if window is not None:
        l0, r0 = np.maximum(l0, window[2]), np.maximum(r0, window[2])
        l1, r1 = np.minimum(l1, window[3]), np.minimum(r1, window[3])
    starts = np.concatenate([l0, r0]).astype(np.int64)
    counts = np.maximum(np.concatenate([l1, r1]).astype(np.int64) - starts, 0)
    rows = np.repeat(np.concatenate([row, row]), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    cols = np.repeat(starts, counts) + (np.arange(int(counts.sum())) - first)
    ddx, ddy = cols + 0.5 - cx, rows + 0.5 - cy
    cover = strip_coverage(np.abs(np.hypot(ddx, ddy) - r), w / 2.0)
    if dash is not None:
        on, period = dash[0] * w, (dash[0] + dash[1]) * w
        arc = np.mod(np.arctan2(-ddy, ddx), 2.0 * math.pi) * r
        phase = np.mod(arc, period)
        cover = cover * (
            np.clip(np.minimum(phase + 0.5, on) - np.maximum(phase - 0.5, 0.0), 0, 1)
            + np.clip(np.minimum(phase + 0.5, period + on) - np.maximum(phase - 0.5, period), 0, 1)
        )
    hit = cover > 0.0
    return rows[hit], cols[hit], cover[hit].astype(np.float32)
