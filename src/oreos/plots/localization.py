"""Pictures of localization results (``oreos localize --plot DIR``), matplotlib's Agg backend.

- :func:`scan_figure`: a bird's-eye view of one query aligned on its map
  place's cloud (world frame, metres): the place's cloud in grey, the query
  in colour where it was localized (or ICP's best try, marked *not verified*,
  where it was not), the first candidate places numbered by rank, the pose
  as an arrow; pose, fitness and verdict in the title.
- :func:`trajectory_figure`: a batch's localized poses on the map's
  trajectory (place positions), failures' best tries as red crosses.

Each returns PNG bytes; the caller writes them (atomically, in an oreos output folder).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from oreos.localization.result import LocalizationResult

MAX_DRAWN_POINTS = 60_000
"""A query is thinned to this many points for drawing (every n-th point)."""
CANDIDATES_DRAWN = 5


@dataclass(frozen=True)
class PlacePicture:
    """What a scan's picture shows of the map: the place's cloud and pose, and the candidates' positions."""

    cloud_world: np.ndarray
    """(n, 3) float32 points of the place the query was aligned on, in the world frame (empty if none)."""
    candidates_xy: np.ndarray
    """(k, 2) world positions of the first candidate places, by rank."""
    candidate_ids: tuple[int, ...]
    """Their frame ids (the numbers of their map scans)."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    _pyplot().close(fig)
    return buf.getvalue()


def verdict(res: LocalizationResult) -> str:
    """The result in a few words: ``localized`` or ``not localized (status)``."""
    return "localized" if res.success else f"not localized ({res.status.replace('_', ' ')})"


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``points[:, :3]`` moved by the 4x4 ``T``, float32."""
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    return (xyz @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def _thin(points: np.ndarray, n: int = MAX_DRAWN_POINTS) -> np.ndarray:
    return points[:: max(1, math.ceil(len(points) / n))]


def _legend(ax, where: str) -> None:
    """A legend whose point clouds show as visible dots (their markers are drawn a pixel wide)."""
    from matplotlib.collections import PathCollection

    if not ax.get_legend_handles_labels()[0]:
        ax.text(0.5, 0.5, "nothing to draw: the scan was not read or not aligned", ha="center", va="center",
                transform=ax.transAxes, fontsize=10, color="0.4")
        return
    leg = ax.legend(loc=where, fontsize=8, framealpha=0.85)
    for handle in leg.legend_handles:
        if isinstance(handle, PathCollection):
            handle.set_sizes([25.0])
            handle.set_alpha(1.0)


def _arrow(ax, T: np.ndarray, colour: str, length_m: float, label: str) -> None:
    x, y = float(T[0, 3]), float(T[1, 3])
    yaw = math.atan2(T[1, 0], T[0, 0])
    ax.annotate("", xy=(x + length_m * math.cos(yaw), y + length_m * math.sin(yaw)), xytext=(x, y),
                arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 2.0})
    ax.plot([x], [y], "o", color=colour, ms=6, label=label, zorder=5)


def scan_figure(name: str, res: LocalizationResult, points: np.ndarray | None, place: PlacePicture | None,
                view_m: float = 60.0) -> bytes:
    """The bird's-eye PNG of one localized (or not) scan; see the module docstring."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 8.0), dpi=100)
    T = res.T_world_scan if res.success else (res.best_guess.T_world_scan if res.best_guess is not None else None)
    centre = np.zeros(2)
    if points is not None and len(points):
        frame = "query (aligned)" if res.success else "query at ICP's best try (not verified)"
        if T is None:
            T, frame = np.eye(4), "query in its own frame (no alignment)"
        qw = transform(_thin(points), T)
        ax.scatter(qw[:, 0], qw[:, 1], s=0.6, c="tab:blue", alpha=0.5, linewidths=0, label=frame, rasterized=True)
        _arrow(ax, T, "tab:green" if res.success else "tab:red", 4.0,
               "scan pose" if res.success else "best try (not verified)")
        centre = T[:2, 3]
    elif place is not None and len(place.candidates_xy):
        centre = place.candidates_xy[0]
    if place is not None and len(place.cloud_world):  # on top: where it covers the query, the two agree
        c = _thin(place.cloud_world)
        ax.scatter(c[:, 0], c[:, 1], s=2.5, c="tab:orange", linewidths=0, label="map place's cloud", rasterized=True)
    if place is not None:
        for rank, ((x, y), fid) in enumerate(zip(place.candidates_xy[:CANDIDATES_DRAWN], place.candidate_ids), 1):
            ax.plot([x], [y], "s", mfc="none", mec="tab:blue", ms=9, mew=1.5,
                    label="candidate places (rank)" if rank == 1 else None, zorder=6)
            ax.annotate(f"{rank}: #{fid}", (x, y), xytext=(5, 5), textcoords="offset points", fontsize=8,
                        color="tab:blue")
    half = 0.5 * view_m
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (map's world frame)")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    _legend(ax, "upper right")
    if res.success:
        pose = f"x {res.x_m:.2f} m, y {res.y_m:.2f} m, yaw {res.yaw_deg:.1f} deg"
    else:
        pose = "no pose"
    fit = f"fitness {res.fitness:.2f}" if res.icp_tries else "no ICP"
    ax.set_title(f"{name}: {verdict(res)}\n{pose}; {fit}" + ("" if res.success else f"\n{res.reason[:110]}"),
                 fontsize=10, color="black" if res.success else "darkred")
    fig.tight_layout()
    return _png(fig)


def trajectory_figure(title: str, map_xy: np.ndarray, names: Sequence[str], results: Sequence[LocalizationResult]
                      ) -> bytes:
    """The localized poses of a batch (arrows) on the map's place positions (grey line and dots)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9.0, 8.0), dpi=100)
    ax.plot(map_xy[:, 0], map_xy[:, 1], "-", color="0.7", lw=1.0, zorder=1)
    ax.scatter(map_xy[:, 0], map_xy[:, 1], s=12, c="0.45", label=f"map places ({len(map_xy)})", zorder=2)
    ok = [r for r in results if r.success and r.T_world_scan is not None]
    guesses = [r.best_guess for r in results if not r.success and r.best_guess is not None]
    span = float(np.ptp(map_xy, axis=0).max()) if len(map_xy) > 1 else 10.0
    length = max(1.0, 0.03 * span)
    for i, r in enumerate(ok):
        T = r.T_world_scan
        yaw = math.atan2(T[1, 0], T[0, 0])
        ax.arrow(T[0, 3], T[1, 3], length * math.cos(yaw), length * math.sin(yaw), width=0.15 * length,
                 color="tab:green", length_includes_head=True, zorder=4, label="localized scans" if i == 0 else None)
    if guesses:
        g = np.array([[b.x_m, b.y_m] for b in guesses])
        ax.plot(g[:, 0], g[:, 1], "x", color="tab:red", ms=8, mew=2, zorder=5,
                label="not localized: ICP's best try (not verified)")
    if len(ok) <= 12:
        for name, r in zip(names, results):
            if r.success and r.T_world_scan is not None:
                ax.annotate(name, (r.x_m, r.y_m), xytext=(4, -10), textcoords="offset points", fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (map's world frame)")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    _legend(ax, "best")
    n_fail = len(results) - len(ok)
    ax.set_title(f"{title}\n{len(ok)} of {len(results)} scans localized, {n_fail} not", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def place_picture(place_map, res: LocalizationResult) -> PlacePicture | None:
    """The map's side of a scan's picture: the cloud of the place it was aligned on (its verified place, or
    its best try's) in the world frame, and its first candidates; None where no place was tried."""
    if not res.candidates and res.candidate < 0:
        return None
    cands = res.candidates[:CANDIDATES_DRAWN]
    xy = np.array([place_map.poses[c.index][:2, 3] for c in cands], dtype=np.float64).reshape(-1, 2)
    cloud = np.zeros((0, 3), np.float32)
    if res.candidate >= 0:
        cloud = transform(place_map.cloud(res.candidate), place_map.poses[res.candidate])
    return PlacePicture(cloud, xy, tuple(int(c.frame_id) for c in cands))


def picture_name(i: int, name: str) -> str:
    """The PNG file name of the ``i``-th scan of a run (0-based), from its name: ``0003_000720.png``."""
    import re

    stem = re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("._") or "scan"
    return f"{i:04d}_{stem[:60]}.png"


TRAJECTORY_PNG = "trajectory.png"
