"""A map's places drawn from above: one colour a session (``oreos map show``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oreos.storage.atomic import atomic_write_bytes
from oreos.map.place_map import PlaceMap

MAX_POINTS_DRAWN = 200_000
"""Larger maps are drawn from an even subsample of their places."""


def trajectory_png(pm: PlaceMap, out: Path | str, *, dpi: int = 120) -> Path:
    """Write the places' x-y positions (world frame, metres) to the PNG ``out``, atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(pm)
    sel = np.arange(n) if n <= MAX_POINTS_DRAWN else np.linspace(0, n - 1, MAX_POINTS_DRAWN).astype(np.int64)
    xy = np.asarray(pm.poses[sel])[:, :2, 3]
    sessions = pm.session_ids()[sel]
    fig, ax = plt.subplots(figsize=(7, 7))
    for s in pm.sessions:
        m = sessions == int(s["id"])
        if m.any():
            ax.plot(xy[m, 0], xy[m, 1], ".", ms=2, label=f"{s['id']}: {s['name']} ({s['num_places']:,})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    shown = "" if n <= MAX_POINTS_DRAWN else f", {len(sel):,} drawn"
    ax.set_title(f"{pm.path.name if pm.path else 'map'}: {n:,} places{shown}")
    if len(pm.sessions) <= 12:
        ax.legend(loc="best", fontsize=7, markerscale=4)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    return Path(out)
