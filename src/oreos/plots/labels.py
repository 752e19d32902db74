"""Text labels of points that do not cover each other, nor the points: each label goes to the first free
spot around its point (nearest first, on rings of growing radius), joined to the point by a thin line once it
stands off it. Deterministic and fast (the same figure gives the same picture); used by the pictures of
:mod:`oreos.plots.localization`.

(adjustText was tried first: on ten names half a metre apart it left overlaps after 400 iterations and took
seconds a figure.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

RINGS_PX: tuple[float, ...] = (4, 10, 18, 28, 40, 55, 75, 100, 130, 170, 220, 290, 380)
"""Distances (pixels) from its point at which a label is tried, nearest first."""
DIRECTIONS = 16
"""Directions tried on each ring, from up-right round."""
MARGIN_PX = 2.0
"""Free space kept between two labels, and between a label and a point."""
POINT_PX = 4.0
"""Half the size of the square around each point that labels keep off."""
LEADER_PX = 12.0
"""A label farther than this from its point gets a line to it."""


def _free(box: np.ndarray, placed: np.ndarray, points: np.ndarray, frame: np.ndarray, point_px: float) -> bool:
    """Whether ``box`` (x0, y0, x1, y1) lies in ``frame`` and off every placed box and point square."""
    if box[0] < frame[0] or box[1] < frame[1] or box[2] > frame[2] or box[3] > frame[3]:
        return False
    if len(placed):
        hit = ((placed[:, 0] < box[2] + MARGIN_PX) & (placed[:, 2] > box[0] - MARGIN_PX)
               & (placed[:, 1] < box[3] + MARGIN_PX) & (placed[:, 3] > box[1] - MARGIN_PX))
        if hit.any():
            return False
    if len(points):
        r = point_px + MARGIN_PX
        hit = ((points[:, 0] > box[0] - r) & (points[:, 0] < box[2] + r)
               & (points[:, 1] > box[1] - r) & (points[:, 1] < box[3] + r))
        if hit.any():
            return False
    return True


def _spot(p: np.ndarray, w: float, h: float, placed: np.ndarray, points: np.ndarray, frame: np.ndarray,
          point_px: float) -> np.ndarray | None:
    """The first free box of size ``w`` x ``h`` around ``p`` (pixels), or None."""
    for r in RINGS_PX:
        for k in range(DIRECTIONS):
            a = math.pi / 4 + 2 * math.pi * k / DIRECTIONS
            dx, dy = math.cos(a), math.sin(a)
            cx = p[0] + dx * r + math.copysign(w / 2, dx) * (abs(dx) > 1e-9)
            cy = p[1] + dy * r + math.copysign(h / 2, dy) * (abs(dy) > 1e-9)
            box = np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
            if _free(box, placed, points, frame, point_px):
                return box
    return None


def place_labels(ax, xy: np.ndarray, texts: Sequence[str], *, colour: str = "black", fontsize: float = 8.0,
                 avoid: np.ndarray | None = None, point_px: float = POINT_PX) -> list:
    """Write ``texts[i]`` near ``xy[i]`` (data coordinates) so that no two labels overlap and none covers a
    point; returns the matplotlib ``Text`` objects. ``avoid``: more (n, 2) points the labels keep off;
    ``point_px``: half the size of a point's marker (pixels). Call it
    once the axes' limits and aspect are final (it draws the figure once to measure)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    labels = [ax.text(x, y, t, fontsize=fontsize, color=colour, zorder=8, ha="left", va="bottom",
                      bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8})
              for (x, y), t in zip(xy, texts)]
    if not labels:
        return labels
    fig = ax.figure
    fig.canvas.draw()  # the final limits (an equal aspect moves them) before measuring the texts
    renderer = fig.canvas.get_renderer()
    to_px, to_data = ax.transData, ax.transData.inverted()
    targets = to_px.transform(xy)
    others = to_px.transform(np.asarray(avoid, np.float64).reshape(-1, 2)) if avoid is not None else np.zeros((0, 2))
    points = np.vstack([targets, others])
    frame = np.asarray(ax.get_window_extent(renderer).extents, dtype=np.float64)
    placed = np.zeros((0, 4))
    for label, p in zip(labels, targets):
        ext = label.get_window_extent(renderer)
        w, h = ext.width + 2, ext.height + 2
        box = _spot(p, w, h, placed, points, frame, point_px)
        if box is None:  # nowhere free: at its point, as before
            box = np.array([p[0] + 4, p[1] + 4, p[0] + 4 + w, p[1] + 4 + h])
        placed = np.vstack([placed, box])
        label.set_position(tuple(to_data.transform((box[0] + 1, box[1] + 1))))
        near = np.clip(p, box[:2], box[2:])
        if np.hypot(*(near - p)) > LEADER_PX:
            a, b = to_data.transform(p), to_data.transform(near)
            ax.plot([a[0], b[0]], [a[1], b[1]], "-", color=colour if colour != "black" else "0.3", lw=0.8, zorder=7)
    return labels


def overlapping(fig, labels: Sequence) -> list[tuple[int, int]]:
    """The pairs of ``labels`` whose drawn texts overlap (for tests: none should)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in labels]
    return [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes)) if boxes[i].overlaps(boxes[j])]
