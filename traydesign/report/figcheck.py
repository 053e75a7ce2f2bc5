"""Checks of a figure at save time: no legend over plotted data, no text too small to read.

Both are measured from matplotlib's artists on the drawn figure, in display coordinates (px of
the Agg canvas at the figure's dpi):

* a legend box overlaps data when a segment of a plotted line (``Line2D``, including reference
  lines such as ``axvline``), a line collection (error bars), a scatter point or a bar inside the
  same axes crosses the box; :func:`place_legends` moves a legend that does to the first free
  corner or side of its axes, else outside it, to the right;
* text is measured at the size it shows in the report: a PNG ``width_px`` wide is shown at most
  :data:`COLUMN_PX` wide, so a font of ``p`` pt shows as ``p / 72 * dpi * min(1, COLUMN_PX /
  width_px)`` CSS px; every visible text must show at least :data:`MIN_TEXT_PX`.
"""

from __future__ import annotations

import struct
from typing import Iterable

import numpy as np
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.legend import Legend
from matplotlib.patches import Rectangle
from matplotlib.text import Text
from matplotlib.transforms import Bbox

#: width (CSS px) of the report's column, the widest a figure is ever shown (its 1 px border inside)
COLUMN_PX = 1098
#: smallest text a figure may show at its embedded size (CSS px)
MIN_TEXT_PX = 9.0
#: in-axes positions tried, in order, for a legend that covers data
_LOCS = ("upper right", "upper left", "lower right", "lower left", "center right", "center left",
         "upper center", "lower center", "center")


def _segments(ax) -> list[np.ndarray]:
    """The data drawn in ``ax`` as arrays of display-coordinate segments, shape (n, 2, 2)."""
    out = []
    for ln in ax.get_lines():
        if not ln.get_visible() or len(ln.get_xydata()) == 0:
            continue
        xy = ln.get_transform().transform(np.asarray(ln.get_xydata(), float))
        if len(xy) == 1 or ln.get_linestyle() in ("None", "none", "", " "):
            seg = np.stack([xy, xy], axis=1)  # markers only: each point a zero-length segment
        else:
            seg = np.stack([xy[:-1], xy[1:]], axis=1)
        out.append(seg)
    for c in ax.collections:
        if not c.get_visible():
            continue
        if isinstance(c, LineCollection):
            for path in c.get_paths():
                xy = c.get_transform().transform(path.vertices)
                if len(xy) > 1:
                    out.append(np.stack([xy[:-1], xy[1:]], axis=1))
        elif isinstance(c, PathCollection):
            offs = c.get_offsets()
            if len(offs):
                xy = c.get_offset_transform().transform(np.asarray(offs, float))
                out.append(np.stack([xy, xy], axis=1))
    for p in ax.patches:
        if isinstance(p, Rectangle) and p.get_visible() and p.get_width() and p.get_height():
            bb = p.get_window_extent()
            corners = np.array([[bb.x0, bb.y0], [bb.x1, bb.y0], [bb.x1, bb.y1], [bb.x0, bb.y1], [bb.x0, bb.y0]])
            out.append(np.stack([corners[:-1], corners[1:]], axis=1))
            # a bar is filled: its centre line counts too, so a box inside a bar overlaps it
            out.append(np.array([[[bb.x0, 0.5 * (bb.y0 + bb.y1)], [bb.x1, 0.5 * (bb.y0 + bb.y1)]],
                                 [[0.5 * (bb.x0 + bb.x1), bb.y0], [0.5 * (bb.x0 + bb.x1), bb.y1]]]))
    return out


def _hits(seg: np.ndarray, box: Bbox) -> bool:
    """Whether any segment crosses ``box`` (Liang-Barsky clipping, vectorised over segments)."""
    seg = seg[np.all(np.isfinite(seg), axis=(1, 2))]
    if not len(seg):
        return False
    p0, d = seg[:, 0], seg[:, 1] - seg[:, 0]
    t0, t1 = np.zeros(len(seg)), np.ones(len(seg))
    ok = np.ones(len(seg), bool)
    for k, lo, hi in ((0, box.x0, box.x1), (1, box.y0, box.y1)):
        dk, pk = d[:, k], p0[:, k]
        flat = np.abs(dk) < 1e-12
        ok &= ~flat | ((pk >= lo) & (pk <= hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - pk) / dk, (hi - pk) / dk
        tmin, tmax = np.where(flat, -np.inf, np.minimum(ta, tb)), np.where(flat, np.inf, np.maximum(ta, tb))
        t0, t1 = np.maximum(t0, tmin), np.minimum(t1, tmax)
    return bool(np.any(ok & (t0 <= t1)))


def _legends(fig) -> list[tuple[Legend, list]]:
    """Every legend with the axes whose data it may cover (its own axes; all axes for a figure legend)."""
    out = [(ax.get_legend(), [ax]) for ax in fig.axes if ax.get_legend() is not None]
    return out + [(leg, list(fig.axes)) for leg in fig.legends]


def _covers(leg: Legend, axes: Iterable, renderer) -> list[str]:
    """Labels of the artists' axes whose data ``leg`` covers (empty: none)."""
    box = leg.get_window_extent(renderer).padded(-1.0)
    hit = []
    for ax in axes:
        inter = Bbox.intersection(box, ax.get_window_extent(renderer))
        if inter is None or inter.width <= 0 or inter.height <= 0:
            continue
        if any(_hits(s, inter) for s in _segments(ax)):
            hit.append(ax.get_title() or ax.get_ylabel() or "axes")
    return hit


def legend_overlaps(fig) -> list[str]:
    """One message per legend that covers plotted data (after drawing ``fig``)."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    return [f"legend over the data of {', '.join(repr(a) for a in axes)}"
            for leg, ax_list in _legends(fig) for axes in [_covers(leg, ax_list, renderer)] if axes]


def place_legends(fig) -> None:
    """Move every axes legend that covers data to the first position in its axes where it covers
    none, else just outside the axes on the right (figure legends are laid out by their figure)."""
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is None or not _covers(leg, [ax], renderer):
            continue
        for loc in _LOCS:
            leg.set_loc(loc)
            fig.draw_without_rendering()
            if not _covers(leg, [ax], renderer):
                break
        else:
            leg.set_bbox_to_anchor((1.01, 1.0), transform=ax.transAxes)
            leg.set_loc("upper left")
            fig.draw_without_rendering()


def png_width(png: bytes) -> int:
    """Width in px from a PNG's IHDR chunk."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return struct.unpack(">I", png[16:20])[0]


def shown_scale(width_px: int) -> float:
    """Factor by which the report's column shrinks an image ``width_px`` wide."""
    return min(1.0, COLUMN_PX / float(width_px))


def smallest_text_px(fig, dpi: float, width_px: int) -> tuple[float, str]:
    """``(size in CSS px, the text)`` of the smallest visible text of ``fig`` when its PNG,
    ``width_px`` wide at ``dpi``, is shown in the report."""
    scale = shown_scale(width_px)
    best = (float("inf"), "")
    for t in fig.findobj(Text):
        if not t.get_visible() or not t.get_text().strip():
            continue
        px = t.get_fontsize() / 72.0 * dpi * scale
        if px < best[0]:
            best = (px, t.get_text())
    return best
