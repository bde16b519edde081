"""A small antialiased raster renderer in numpy, drawn in matplotlib's default style.

The pictures of an environment (``render_mode="rgb_array"``) and of a recorded episode
(the GIF of ``formation demo``) are a few discs, circles and polylines in one plot area
with axes around it. Drawing them through matplotlib's artists costs 40-150 ms a frame
on a small machine, most of it laying out the axes and tick labels again; this module
draws the same picture directly into a pixel array in a few milliseconds:

- :class:`Frame` is a figure of ``size`` pixels at ``dpi`` with one plot area: the
  largest rectangle of height/width ``aspect`` centred in the subplot box of
  matplotlib's defaults (figure fractions 0.125-0.9 by 0.11-0.88). ``set_view`` maps a
  data window onto it.
- Drawing into the plot area (clipped to it): filled discs (:meth:`Frame.disc`), circles
  (:meth:`Frame.circle`), polylines and segments (:meth:`Frame.polyline`,
  :meth:`Frame.segments`) and text, with line widths in points, matplotlib's dash
  patterns (``"--"``, ``":"``, butt caps) and alpha. Discs and circles are covered by
  their exact distance to each pixel, polylines through samples every half pixel along
  them (each pixel takes the largest coverage, so a stroke never darkens where it
  overlaps itself, as in matplotlib).
- :meth:`Frame.image` returns the (H, W, 3) uint8 picture: the plot area inside a black
  frame with outward ticks and labels where matplotlib's ``MaxNLocator`` and
  ``ScalarFormatter`` put them, axis labels and a title. Text is rasterised by
  matplotlib's FreeType font (DejaVu Sans by default) and cached per string.

The coverage computations (strokes, dashes, rings) are :mod:`formation_env.raster_coverage`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from formation_env.raster_coverage import (
    DASHES,
    SAMPLE,
    arc_samples,
    blend,
    rgb,
    ring_pixels,
    stroke_coverage,
    stroke_entries,
)

__all__ = ["Frame", "GrowingPaths", "rgb", "text_bitmap"]

_TICK_PT, _PAD_PT, _LABEL_PAD_PT, _TITLE_PAD_PT = 3.5, 3.5, 4.0, 6.0


@lru_cache(maxsize=1024)
def text_bitmap(text: str, size_pt: float, dpi: float) -> tuple[np.ndarray, int]:
    """(alpha (h, w) float32 in [0, 1], descent in px) of ``text`` in matplotlib's
    default font, rendered by the FreeType rasteriser that matplotlib's Agg backend uses."""
    from matplotlib import font_manager, rcParams
    from matplotlib.backends.backend_agg import get_hinting_flag

    font = font_manager.get_font(
        font_manager.findfont(font_manager.FontProperties(family=rcParams["font.family"]))
    )
    font.clear()
    font.set_size(size_pt, dpi)
    font.set_text(text, 0.0, flags=get_hinting_flag())
    font.draw_glyphs_to_bitmap(antialiased=True)
    alpha = np.asarray(font.get_image(), dtype=np.float32) / 255.0
    alpha.setflags(write=False)
    return alpha, int(round(font.get_descent() / 64.0))


class Frame:
    """One figure with one plot area (see the module doc)."""

    PAD = 8  # px of margin around the plot area that strokes may spill into

    def __init__(
        self,
        size: tuple[int, int] = (640, 480),
        dpi: float = 80.0,
        aspect: float = 0.75,
        font_pt: float = 10.0,
        tick_pt: float | None = None,
    ) -> None:
        w, h = int(size[0]), int(size[1])
        if w < 64 or h < 48:
            raise ValueError(f"size must be at least (64, 48) pixels; got {size!r}")
        if not (math.isfinite(dpi) and dpi > 0 and math.isfinite(aspect) and aspect > 0):
            raise ValueError(f"dpi and aspect must be finite and > 0; got {dpi!r}, {aspect!r}")
        self.size, self.dpi, self.font_pt = (w, h), float(dpi), float(font_pt)
        self.tick_pt = float(tick_pt) if tick_pt is not None else self.font_pt
        bw, bh = 0.775 * w, 0.77 * h  # matplotlib's default subplot box
        if bh / bw > aspect:
            bh = bw * aspect
        else:
            bw = bh / aspect
        self.left = int(round(0.125 * w + (0.775 * w - bw) / 2))
        self.top = int(round((1.0 - 0.88) * h + (0.77 * h - bh) / 2))
        self.width, self.height = int(round(bw)), int(round(bh))
        P = self.PAD
        self._canvas = np.full((self.height + 2 * P, self.width + 2 * P, 3), 255, np.uint8)
        self.view = (0.0, 1.0, 0.0, 1.0)
        self._scale = (float(self.width), float(self.height))
        self._chrome: tuple[tuple, np.ndarray] | None = None
        self._rings: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._ticks = _Ticks()

    @property
    def plot(self) -> np.ndarray:
        """The plot area (height, width, 3) uint8 (a view)."""
        P = self.PAD
        return self._canvas[P : P + self.height, P : P + self.width]

    # ----------------------------------------------------------------- plot area
    def px(self, points_pt: float) -> float:
        return points_pt * self.dpi / 72.0

    def set_view(self, xlim: Sequence[float], ylim: Sequence[float]) -> None:
        """Data window of the plot area; clears it to white."""
        x0, x1, y0, y1 = float(xlim[0]), float(xlim[1]), float(ylim[0]), float(ylim[1])
        if not (x1 > x0 and y1 > y0 and all(map(math.isfinite, (x0, x1, y0, y1)))):
            raise ValueError(
                f"view must be finite with xlim[0] < xlim[1], ylim[0] < ylim[1]; "
                f"got {xlim!r}, {ylim!r}"
            )
        self.view = (x0, x1, y0, y1)
        self._scale = (self.width / (x1 - x0), self.height / (y1 - y0))
        self._canvas.fill(255)

    def snapshot(self) -> np.ndarray:
        """A copy of the plot area as drawn so far (see :meth:`restore`)."""
        return self._canvas.copy()

    def restore(self, snapshot: np.ndarray) -> None:
        """Back to a :meth:`snapshot` of the same view (a static background)."""
        self._canvas[...] = snapshot

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Data (..., 2) -> plot-area pixel coordinates (..., 2): column, row (down)."""
        xy = np.asarray(xy, dtype=np.float64)
        x0, _, _, y1 = self.view
        return np.stack(
            [(xy[..., 0] - x0) * self._scale[0], (y1 - xy[..., 1]) * self._scale[1]], axis=-1
        )

    def disc(self, centre: ArrayLike, radius: float, color, alpha: float = 1.0) -> None:
        """Filled disc of ``radius`` [data units] (the x scale) around ``centre``."""
        cx, cy = self.to_px(np.asarray(centre, dtype=float)) + self.PAD
        r = radius * self._scale[0]
        H, W = self._canvas.shape[:2]
        c0, c1 = max(int(cx - r - 1), 0), min(int(cx + r + 2), W)
        r0, r1 = max(int(cy - r - 1), 0), min(int(cy + r + 2), H)
        if c0 >= c1 or r0 >= r1:
            return
        dx = (np.arange(c0, c1, dtype=np.float32) + np.float32(0.5 - cx))[None, :]
        dy = (np.arange(r0, r1, dtype=np.float32) + np.float32(0.5 - cy))[:, None]
        cover = np.clip(np.float32(r + 0.5) - np.sqrt(dx * dx + dy * dy), 0.0, 1.0)
        region = self._canvas[r0:r1, c0:c1]
        region[...] = blend(region, cover, color, alpha)

    def circle(
        self, centre: ArrayLike, radius: float, lw: float, color, alpha: float = 1.0, ls: str = "-"
    ) -> None:
        """Circle outline, line width ``lw`` [pt], line style ``ls`` ("-", "--", ":").

        A ring's pixels depend only on its radius, width, style and where its centre
        falls inside a pixel; they are kept for centres on a quarter-pixel grid (moving a
        ring by at most 1/8 px) and reused while the scale stays the same."""
        if ls not in DASHES:
            raise ValueError(f"ls must be one of {sorted(DASHES)}; got {ls!r}")
        c = self.to_px(np.asarray(centre, dtype=float)) + self.PAD
        r, w = radius * self._scale[0], self.px(lw)
        H, W = self._canvas.shape[:2]
        m = r + w / 2.0 + 2.0
        if (
            not (np.all(np.isfinite(c)) and math.isfinite(r))
            or c[0] + m < 0
            or c[0] - m > W
            or c[1] + m < 0
            or c[1] - m > H
        ):
            return
        if m > 2.0 * max(H, W):  # much larger than the image: only the part that meets it
            rows, cols, cover = ring_pixels(
                float(c[0]), float(c[1]), r, w, DASHES[ls], window=(0, H, 0, W)
            )
            self._lay(rows, cols, cover, color, alpha)
            return
        q = np.round(c * 4.0) / 4.0
        whole = np.floor(q)
        key = (r, w, ls, float(q[0] - whole[0]), float(q[1] - whole[1]))
        ring = self._rings.get(key)
        if ring is None:
            ring = ring_pixels(key[3], key[4], r, w, DASHES[ls])
            if len(self._rings) >= 64:
                self._rings.clear()
            self._rings[key] = ring
        rows, cols, cover = ring
        self._lay(rows + int(whole[1]), cols + int(whole[0]), cover, color, alpha)

    def segments(
        self, starts: np.ndarray, ends: np.ndarray, lw: float, color, alpha: float = 1.0
    ) -> None:
        """Separate solid straight segments (n, 2) -> (n, 2) in one style, one stroke."""
        a, b = (
            self.to_px(np.asarray(starts, dtype=float)),
            self.to_px(np.asarray(ends, dtype=float)),
        )
        length = np.hypot(*(b - a).T)
        ok = np.isfinite(length) & (length > 0.0)
        a, b, length = a[ok], b[ok], length[ok]
        if len(a) == 0:
            return
        n = int(np.ceil(length.max() / SAMPLE)) + 1
        u = np.linspace(0.0, 1.0, n)[None, :, None]
        pts = (a[:, None, :] + u * (b - a)[:, None, :]).reshape(-1, 2)
        tangent = np.repeat((b - a) / np.maximum(length, 1e-12)[:, None], n, axis=0)
        self._stroke(pts, tangent, self.px(lw), color, alpha)

    def polyline(self, xy: np.ndarray, lw: float, color, alpha: float = 1.0, ls: str = "-") -> None:
        """Polyline through the data points ``xy`` (m, 2), ``lw`` [pt]."""
        if ls not in DASHES:
            raise ValueError(f"ls must be one of {sorted(DASHES)}; got {ls!r}")
        pts = self.to_px(np.asarray(xy, dtype=float).reshape(-1, 2))
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) == 0:
            return
        step = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
        keep = np.concatenate([[True], step > 0.0])
        pts, step = pts[keep], step[keep[1:]]
        arc = np.concatenate([[0.0], np.cumsum(step)])
        w = self.px(lw)
        s = arc_samples(float(arc[-1]), w, DASHES[ls])
        samples = np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], -1)
        if len(step):  # the direction of the piece each sample lies on
            piece = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(step) - 1)
            tangent = (np.diff(pts, axis=0) / step[:, None])[piece]
        else:
            tangent = np.tile([1.0, 0.0], (len(s), 1))
        self._stroke(samples, tangent, w, color, alpha)

    def _stroke(
        self, samples: np.ndarray, tangent: np.ndarray, w: float, color, alpha: float
    ) -> None:
        """Lay a stroke of width w [px] given by samples (n, 2) (plot-area px) and unit
        tangents (n, 2) over the canvas (see
        :func:`formation_env.raster_coverage.stroke_coverage`)."""
        reach = min(int(math.ceil(w / 2.0 + 0.5)), self.PAD)
        sx, sy = samples[:, 0], samples[:, 1]
        inside = (
            (sx > -reach) & (sx < self.width + reach) & (sy > -reach) & (sy < self.height + reach)
        )
        if inside.any():
            rows, cols, cover = stroke_coverage(samples[inside] + self.PAD, tangent[inside], w)
            self._lay(rows, cols, cover, color, alpha)

    def _lay(
        self, rows: np.ndarray, cols: np.ndarray, cover: np.ndarray, color, alpha: float
    ) -> None:
        """Blend ``color`` over canvas pixels (each at most once) with opacity alpha * cover."""
        H, W = self._canvas.shape[:2]
        ok = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
        flat = rows[ok] * W + cols[ok]
        pix = self._canvas.reshape(-1, 3)
        pix[flat] = blend(pix[flat], cover[ok], color, alpha)

    def text(
        self,
        text: str,
        x: float,
        y: float,
        size_pt: float | None = None,
        color="k",
        ha: str = "left",
        va: str = "baseline",
        box=None,
        tail: str = "",
    ) -> None:
        """Text in the plot area at pixel (x, y) of the plot area; ``box``: (colour,
        opacity) of a background behind it (2-3 pixels of margin). ``tail`` follows
        ``text`` after a space; pass the part that does not change from frame to frame
        there (it is rasterised once)."""
        size = size_pt or self.font_pt
        alpha, descent = text_bitmap(text, size, self.dpi)
        if tail:
            rest, d_rest = text_bitmap(tail, size, self.dpi)
            gap = _space(size, self.dpi)
            up = max(alpha.shape[0] - descent, rest.shape[0] - d_rest)  # above the baseline
            joined = np.zeros(
                (up + max(descent, d_rest), alpha.shape[1] + gap + rest.shape[1]), np.float32
            )
            for bmp, d, c0 in ((alpha, descent, 0), (rest, d_rest, alpha.shape[1] + gap)):
                top = up - (bmp.shape[0] - d)
                joined[top : top + bmp.shape[0], c0 : c0 + bmp.shape[1]] = bmp
            alpha, descent = joined, max(descent, d_rest)
        r0, c0 = _anchor(alpha.shape, descent, x + self.PAD, y + self.PAD, ha, va)
        if box is not None:
            self._paste(
                self._canvas,
                r0 - 2,
                c0 - 3,
                np.ones((alpha.shape[0] + 4, alpha.shape[1] + 6), np.float32),
                box[0],
                box[1],
            )
        self._paste(self._canvas, r0, c0, alpha, color, 1.0)

    @staticmethod
    def _paste(
        canvas: np.ndarray, r0: int, c0: int, alpha: np.ndarray, color, opacity: float
    ) -> None:
        h, w = canvas.shape[:2]
        rr0, cc0 = max(r0, 0), max(c0, 0)
        rr1, cc1 = min(r0 + alpha.shape[0], h), min(c0 + alpha.shape[1], w)
        if rr0 >= rr1 or cc0 >= cc1:
            return
        region = canvas[rr0:rr1, cc0:cc1]
        region[...] = blend(region, alpha[rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0], color, opacity)

    def grid(self, lw: float = 0.8, color="#b0b0b0", alpha: float = 1.0) -> None:
        """Grid lines at the ticks of the current view (matplotlib's ``axes.grid``)."""
        x0, x1, y0, y1 = self.view
        xt, yt = self._ticks(x0, x1)[0], self._ticks(y0, y1)[0]
        starts = np.concatenate(
            [np.stack([xt, np.full_like(xt, y0)], -1), np.stack([np.full_like(yt, x0), yt], -1)]
        )
        ends = np.concatenate(
            [np.stack([xt, np.full_like(xt, y1)], -1), np.stack([np.full_like(yt, x1), yt], -1)]
        )
        self.segments(starts, ends, lw, color, alpha)

    # ----------------------------------------------------------------- the frame
    def image(
        self, title: str = "", xlabel: str = "", ylabel: str = "", title_pt: float | None = None
    ) -> np.ndarray:
        """(H, W, 3) uint8: the plot area in its frame with ticks, labels and title."""
        w, h = self.size
        L, T, W, H = self.left, self.top, self.width, self.height
        key = (self.view, title, xlabel, ylabel, title_pt)
        if self._chrome is not None and self._chrome[0] == key:  # same axes: reuse them
            fig = self._chrome[1].copy()
            fig[T : T + H, L : L + W] = self.plot
            return fig
        fig = np.full((h, w, 3), 255, dtype=np.uint8)
        spine = self.px(0.8)
        for r0, c0, hh, ww in (
            (T - 1, L - 1, H + 2, 1),
            (T - 1, L + W, H + 2, 1),
            (T - 1, L - 1, 1, W + 2),
            (T + H, L - 1, 1, W + 2),
        ):
            self._paste(fig, r0, c0, np.ones((hh, ww), np.float32), "k", min(spine, 1.0))
        tick, pad = int(round(self.px(_TICK_PT))), self.px(_PAD_PT)
        x0, x1, y0, y1 = self.view
        bottom = float(T + H + tick + pad)
        left_edge = float(L - tick - pad)
        tp = self.tick_pt
        ascent = _ascent(tp, self.dpi)
        xt, xlab, xoff = self._ticks(x0, x1)
        for v, s in zip(xt, xlab, strict=True):
            c = int(L + (v - x0) * self._scale[0])
            self._paste(fig, T + H, c, np.ones((tick, 1), np.float32), "k", min(spine, 1.0))
            self._text(fig, s, c + 0.5, bottom + ascent, "center", tp)
        yt, ylab, yoff = self._ticks(y0, y1)
        widest = 0
        for v, s in zip(yt, ylab, strict=True):
            r = int(T + (y1 - v) * self._scale[1])
            self._paste(fig, r, L - tick, np.ones((1, tick), np.float32), "k", min(spine, 1.0))
            widest = max(widest, self._text(fig, s, left_edge, r + 0.5 + ascent / 2.0, "right", tp))
        line = ascent + _descent(tp, self.dpi)
        if xoff:
            self._text(fig, xoff, L + W, bottom + line + ascent, "right", tp)
        if yoff:
            self._text(fig, yoff, L, T - self.px(_TITLE_PAD_PT) / 2.0, "left", tp)
        if xlabel:
            self._text(
                fig,
                xlabel,
                L + W / 2.0,
                bottom + line + self.px(_LABEL_PAD_PT) + _ascent(self.font_pt, self.dpi),
                "center",
            )
        if ylabel:
            alpha, _ = text_bitmap(ylabel, self.font_pt, self.dpi)
            rot = np.rot90(alpha)
            c0 = int(round(left_edge - widest - self.px(_LABEL_PAD_PT) - rot.shape[1]))
            self._paste(fig, int(round(T + H / 2.0 - rot.shape[0] / 2.0)), c0, rot, "k", 1.0)
        if title:
            self._text(
                fig,
                title,
                L + W / 2.0,
                T - self.px(_TITLE_PAD_PT),
                "center",
                title_pt or self.font_pt,
            )
        self._chrome = (key, fig.copy())
        fig[T : T + H, L : L + W] = self.plot
        return fig

    def _text(
        self,
        canvas: np.ndarray,
        text: str,
        x: float,
        baseline: float,
        ha: str,
        size_pt: float | None = None,
    ) -> int:
        alpha, descent = text_bitmap(text, size_pt or self.font_pt, self.dpi)
        r0, c0 = _anchor(alpha.shape, descent, x, baseline, ha, "baseline")
        self._paste(canvas, r0, c0, alpha, "k", 1.0)
        return int(alpha.shape[1])


def _anchor(
    shape: tuple[int, ...], descent: int, x: float, y: float, ha: str, va: str
) -> tuple[int, int]:
    """Top-left pixel of a text bitmap anchored at (x, y)."""
    h, w = shape[0], shape[1]
    c0 = {"left": x, "center": x - w / 2.0, "right": x - w}[ha]
    r0 = {"baseline": y - (h - descent), "top": y, "center": y - h / 2.0, "bottom": y - h}[va]
    return int(round(r0)), int(round(c0))


@lru_cache(maxsize=16)
def _ascent(size_pt: float, dpi: float) -> float:
    alpha, descent = text_bitmap("0", size_pt, dpi)
    return float(alpha.shape[0] - descent)


@lru_cache(maxsize=16)
def _space(size_pt: float, dpi: float) -> int:
    """Advance of a space [px]: the gap it opens between two letters."""
    return (
        text_bitmap("x x", size_pt, dpi)[0].shape[1] - text_bitmap("xx", size_pt, dpi)[0].shape[1]
    )


@lru_cache(maxsize=16)
def _descent(size_pt: float, dpi: float) -> float:
    return float(text_bitmap("[p", size_pt, dpi)[1])


class _Ticks:
    """Tick values inside [v0, v1], their labels and the offset text, as matplotlib's
    default locator and formatter (``MaxNLocator`` with nbins 9, ``ScalarFormatter``)
    give them for an axis of that view."""

    def __init__(self) -> None:
        from matplotlib.ticker import MaxNLocator, ScalarFormatter

        self.locator = MaxNLocator(nbins=9, steps=[1, 2, 2.5, 5, 10])
        self.formatter = ScalarFormatter()
        self.formatter.create_dummy_axis()

    def __call__(self, v0: float, v1: float) -> tuple[np.ndarray, list[str], str]:
        ticks = np.asarray(self.locator.tick_values(v0, v1), dtype=float)
        eps = 1e-10 * (v1 - v0)
        ticks = ticks[(ticks >= v0 - eps) & (ticks <= v1 + eps)]
        fmt = self.formatter
        fmt.axis.set_view_interval(v0, v1)  # type: ignore[union-attr]
        return ticks, list(fmt.format_ticks(list(ticks))), fmt.get_offset()


class GrowingPaths:
    """Polylines revealed vertex by vertex over a static background: the trails of an
    animation. ``reveal(t)`` puts the frame's canvas back to the background with every
    path drawn up to its vertex t, the same picture as drawing each path in full, in
    order, over the background (the coverage of a path's pixels is the largest over its
    samples so far); only the pixels whose coverage grew since the last call are
    computed again.

    Args:
        frame: the frame, its view set and its static background drawn.
        paths: (R, T, 2) data points of R paths (T vertices each).
        lw: line width [pt]; colors: R colour specs; alpha: opacity.
    """

    def __init__(
        self, frame: Frame, paths: np.ndarray, lw: float, colors: Sequence, alpha: float = 1.0
    ) -> None:
        self.frame, self.colors, self.alpha = frame, list(colors), float(alpha)
        self.background = frame.snapshot()
        self.canvas = self.background.copy()
        H, W = self.background.shape[:2]
        w = frame.px(lw)
        self._paths = []
        for path in np.asarray(paths, dtype=float):
            pts = frame.to_px(path) + frame.PAD
            step = np.hypot(*np.diff(pts, axis=0).T)
            arc = np.concatenate([[0.0], np.cumsum(step)])
            s = arc_samples(float(arc[-1]), w, None)
            moving = np.flatnonzero(step > 0.0)
            xy = np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], -1)
            if len(moving):  # the direction of the piece each sample lies on
                piece = moving[
                    np.clip(np.searchsorted(arc[moving], s, side="right") - 1, 0, len(moving) - 1)
                ]
                tangent = np.diff(pts, axis=0)[piece] / step[piece, None]
            else:
                tangent = np.tile([1.0, 0.0], (len(s), 1))
            rows, cols, cover, counts = stroke_entries(xy, tangent, w)
            inside = (rows >= 0) & (rows < H) & (cols >= 0) & (cols < W)
            flat = np.where(inside, rows * W + cols, 0)
            first = np.concatenate([[0], np.cumsum(counts)])  # entries of samples < k
            upto = first[np.searchsorted(s, arc, side="right")]  # ... of vertices <= t
            self._paths.append((flat, np.where(inside, cover, 0.0).astype(np.float32), upto))
        self._best = np.zeros((len(self._paths), H * W), np.float32)
        self._shown = [0] * len(self._paths)
        self._t = -1

    def reveal(self, t: int) -> None:
        """Canvas of the frame := background + every path up to vertex t (t never
        decreases)."""
        if t < self._t:
            raise ValueError(f"t must not decrease: got {t} after {self._t}")
        self._t = t
        grown = []
        for r, (flat, cover, upto) in enumerate(self._paths):
            a, b = self._shown[r], int(upto[min(t, len(upto) - 1)])
            if b > a:
                idx, cov = flat[a:b], cover[a:b]
                before = self._best[r, idx]
                np.maximum.at(self._best[r], idx, cov)
                grown.append(idx[self._best[r, idx] > before])
                self._shown[r] = b
        if grown:
            pix = np.unique(np.concatenate(grown))
            if len(pix):
                canvas = self.canvas.reshape(-1, 3)
                value = self.background.reshape(-1, 3)[pix]
                for r, color in enumerate(self.colors):
                    value = blend(value, self._best[r, pix], color, self.alpha)
                canvas[pix] = value
        self.frame.restore(self.canvas)
