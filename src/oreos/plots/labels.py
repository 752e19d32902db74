"""Text labels of points that do not cover each other: placed by adjustText, each joined to its point by a
thin line once it has moved off it. Used by the pictures of :mod:`oreos.plots.localization`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

LABEL_ITERATIONS = 400
"""adjustText's iteration limit (no time limit: the same figure gives the same picture)."""


def place_labels(ax, xy: np.ndarray, texts: Sequence[str], *, colour: str = "black", fontsize: float = 8.0,
                 avoid: np.ndarray | None = None) -> list:
    """Write ``texts[i]`` near ``xy[i]`` (data coordinates) so that no two labels overlap; returns the
    matplotlib ``Text`` objects. ``avoid``: more (n, 2) points the labels keep off. Call it once the axes'
    limits and aspect are final."""
    from adjustText import adjust_text

    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    labels = [ax.text(x, y, t, fontsize=fontsize, color=colour, zorder=8,
                      bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
              for (x, y), t in zip(xy, texts)]
    if not labels:
        return labels
    points = xy if avoid is None or not len(avoid) else np.vstack([xy, np.asarray(avoid, np.float64).reshape(-1, 2)])
    ax.figure.canvas.draw()  # the final limits (an equal aspect moves them) before measuring the texts
    adjust_text(labels, x=points[:, 0], y=points[:, 1], target_x=xy[:, 0], target_y=xy[:, 1], ax=ax,
                iter_lim=LABEL_ITERATIONS, expand=(1.15, 1.35), force_text=(0.3, 0.5), force_static=(0.2, 0.4),
                min_arrow_len=4, arrowprops={"arrowstyle": "-", "color": "0.35", "lw": 0.6})
    return labels


def overlapping(fig, labels: Sequence) -> list[tuple[int, int]]:
    """The pairs of ``labels`` whose drawn boxes overlap (for tests: none should)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in labels]
    return [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes)) if boxes[i].overlaps(boxes[j])]
