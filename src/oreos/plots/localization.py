"""Pictures of localization results (``oreos localize --plot DIR``), matplotlib's Agg backend.

- :func:`scan_figure`: a bird's-eye view of one query aligned on its map
  place's cloud (world frame, metres): the place's cloud in orange, the query
  in blue where it was localized (or ICP's best try, marked *not verified*,
  where it was not), the first candidate places by rank (``1: place 3``, the
  map's place numbers, as in the table and the reasons), the pose as an
  arrow; pose, fitness and verdict in the title. With ground truth, the true
  pose (a black arrow), the error as a line from it, and the error in the title.
- :func:`trajectory_figure`: a batch's localized poses on the map's
  trajectory (place positions), failures' best tries as red crosses, every
  scan named (labels placed apart, :mod:`oreos.plots.labels`); with ground
  truth, the true positions and each error.

Each returns PNG bytes (``*_plot`` the matplotlib figure, for tests); the caller writes them (atomically, in
an oreos output folder).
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
NAMED_SCANS = 40
"""A trajectory picture names every scan up to this many; beyond, only those not localized right."""
TRUTH_COLOUR = "black"


@dataclass(frozen=True)
class PlacePicture:
    """What a scan's picture shows of the map: the place's cloud and pose, and the candidates' positions."""

    cloud_world: np.ndarray
    """(n, 3) float32 points of the place the query was aligned on, in the world frame (empty if none)."""
    candidates_xy: np.ndarray
    """(k, 2) world positions of the first candidate places, by rank."""
    candidate_places: tuple[int, ...]
    """Their place numbers in the map (``place N`` of the table and the reasons)."""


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


def _arrow(ax, T: np.ndarray, colour: str, length_m: float, label: str, hollow: bool = False) -> None:
    """A pose: a dot and an arrow along its heading; ``hollow`` (the truth): a ring and a dashed arrow, drawn
    under the answer so that both show where they agree."""
    x, y = float(T[0, 3]), float(T[1, 3])
    yaw = math.atan2(T[1, 0], T[0, 0])
    ax.annotate("", xy=(x + length_m * math.cos(yaw), y + length_m * math.sin(yaw)), xytext=(x, y),
                arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.3 if hollow else 2.0,
                            "linestyle": "--" if hollow else "-"}, zorder=4 if hollow else 5)
    ax.plot([x], [y], "o", color=colour, mfc="none" if hollow else colour, ms=11 if hollow else 6,
            mew=1.5, label=label, zorder=4 if hollow else 5)


@dataclass(frozen=True)
class TruthPicture:
    """What a picture shows of a scan's ground truth."""

    T_world_lidar: np.ndarray
    """The true (turned) pose."""
    error_m: float = float("nan")
    """The localized pose's error (NaN: not localized)."""
    error_yaw_deg: float = float("nan")
    right: bool | None = None
    """Within the thresholds (None: not localized)."""
    thresholds: str = ""
    """``1 m, 5 deg``: what right means."""


def scan_figure(name: str, res: LocalizationResult, points: np.ndarray | None, place: PlacePicture | None,
                view_m: float = 60.0, truth: TruthPicture | None = None, turn_deg: float | None = None) -> bytes:
    """The bird's-eye PNG of one localized (or not) scan; see the module docstring."""
    return _png(scan_plot(name, res, points, place, view_m, truth, turn_deg)[0])


def _truth_line(truth: TruthPicture | None, localized: bool) -> str:
    if truth is None:
        return ""
    if not localized or truth.right is None:
        x, y = truth.T_world_lidar[0, 3], truth.T_world_lidar[1, 3]
        return f"\ntruth x {x:.2f} m, y {y:.2f} m, yaw {_yaw(truth.T_world_lidar):.1f} deg"
    verdict_ = "right" if truth.right else "WRONG"
    return f"\nerror {truth.error_m:.2f} m, {truth.error_yaw_deg:.2f} deg: {verdict_} ({truth.thresholds})"


def _yaw(T: np.ndarray) -> float:
    return math.degrees(math.atan2(T[1, 0], T[0, 0]))


def scan_plot(name: str, res: LocalizationResult, points: np.ndarray | None, place: PlacePicture | None,
              view_m: float = 60.0, truth: TruthPicture | None = None, turn_deg: float | None = None
              ) -> tuple[object, list]:
    """The figure of :func:`scan_figure` and its candidate labels."""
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
    elif truth is not None:
        centre = truth.T_world_lidar[:2, 3]
    elif place is not None and len(place.candidates_xy):
        centre = place.candidates_xy[0]
    if place is not None and len(place.cloud_world):  # on top: where it covers the query, the two agree
        c = _thin(place.cloud_world)
        ax.scatter(c[:, 0], c[:, 1], s=2.5, c="tab:orange", linewidths=0, label="map place's cloud", rasterized=True)
    if truth is not None:
        Tt = truth.T_world_lidar
        if T is not None and points is not None and len(points):
            ax.plot([T[0, 3], Tt[0, 3]], [T[1, 3], Tt[1, 3]], "--", color=TRUTH_COLOUR, lw=1.0, zorder=6)
        _arrow(ax, Tt, TRUTH_COLOUR, 4.0, "ground truth", hollow=True)
    if place is not None:
        xy = place.candidates_xy[:CANDIDATES_DRAWN]
        for rank, (x, y) in enumerate(xy, 1):
            ax.plot([x], [y], "s", mfc="none", mec="tab:blue", ms=9, mew=1.5,
                    label="candidate places (rank: place)" if rank == 1 else None, zorder=6)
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
    turned = "" if turn_deg is None else f" (turned {turn_deg:.1f} deg)"
    wrong = truth is not None and truth.right is False
    ax.set_title(f"{name}{turned}: {verdict(res)}\n{pose}; {fit}" + _truth_line(truth, res.success)
                 + ("" if res.success else f"\n{res.reason[:110]}"),
                 fontsize=10, color="darkred" if wrong or not res.success else "black")
    fig.tight_layout()
    labels: list = []
    if place is not None and len(place.candidates_xy):
        from oreos.plots.labels import place_labels

        xy = place.candidates_xy[:CANDIDATES_DRAWN]
        inside = (np.abs(xy - centre).max(axis=1) < half) if len(xy) else np.zeros(0, bool)
        texts = [f"{rank}: place {p}" for rank, p in enumerate(place.candidate_places[:CANDIDATES_DRAWN], 1)]
        labels = place_labels(ax, xy[inside], [t for t, k in zip(texts, inside) if k], colour="tab:blue",
                              point_px=7.0)
    return fig, labels


def trajectory_figure(title: str, map_xy: np.ndarray, names: Sequence[str], results: Sequence[LocalizationResult],
                      truths: Sequence[TruthPicture] | None = None) -> bytes:
    """The localized poses of a batch (arrows) on the map's place positions (grey line and dots)."""
    return _png(trajectory_plot(title, map_xy, names, results, truths)[0])


def _arrows(ax, poses: Sequence[np.ndarray], length: float, colour: str, label: str, zorder: int = 4) -> None:
    for i, T in enumerate(poses):
        yaw = math.atan2(T[1, 0], T[0, 0])
        ax.arrow(T[0, 3], T[1, 3], length * math.cos(yaw), length * math.sin(yaw), width=0.15 * length,
                 color=colour, length_includes_head=True, zorder=zorder, label=label if i == 0 else None)


def trajectory_plot(title: str, map_xy: np.ndarray, names: Sequence[str], results: Sequence[LocalizationResult],
                    truths: Sequence[TruthPicture] | None = None) -> tuple[object, list]:
    """The figure of :func:`trajectory_figure` and its scan labels."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9.0, 8.0), dpi=100)
    ax.plot(map_xy[:, 0], map_xy[:, 1], "-", color="0.7", lw=1.0, zorder=1)
    ax.scatter(map_xy[:, 0], map_xy[:, 1], s=12, c="0.45", label=f"map places ({len(map_xy)})", zorder=2)
    ok = [i for i, r in enumerate(results) if r.success and r.T_world_scan is not None]
    wrong = {i for i in ok if truths is not None and truths[i].right is False}
    guesses = [i for i, r in enumerate(results) if not r.success and r.best_guess is not None]
    drawn = [map_xy.reshape(-1, 2), np.array([[results[i].x_m, results[i].y_m] for i in ok]).reshape(-1, 2),
             np.array([[results[i].best_guess.x_m, results[i].best_guess.y_m] for i in guesses]).reshape(-1, 2)]
    if truths is not None:
        drawn.append(np.array([t.T_world_lidar[:2, 3] for t in truths]).reshape(-1, 2))
    every = np.vstack(drawn)
    span = float(np.ptp(every, axis=0).max()) if len(every) > 1 else 0.0
    length = max(0.3, 0.03 * span) if span > 0 else 1.0
    if truths is not None:
        t_xy = np.array([t.T_world_lidar[:2, 3] for t in truths]).reshape(-1, 2)
        ax.scatter(t_xy[:, 0], t_xy[:, 1], s=40, facecolors="none", edgecolors=TRUTH_COLOUR, linewidths=1.0,
                   zorder=3, label="ground truth")
        for i in ok:
            T = results[i].T_world_scan
            ax.plot([t_xy[i, 0], T[0, 3]], [t_xy[i, 1], T[1, 3]], "-", color=TRUTH_COLOUR, lw=0.8, zorder=3)
    _arrows(ax, [results[i].T_world_scan for i in ok if i not in wrong], length, "tab:green",
            "localized" + (" right" if truths is not None else "") + " (pose and heading)")
    _arrows(ax, [results[i].T_world_scan for i in sorted(wrong)], length, "tab:orange", "localized wrong", 5)
    if guesses:
        g = np.array([[results[i].best_guess.x_m, results[i].best_guess.y_m] for i in guesses])
        ax.plot(g[:, 0], g[:, 1], "x", color="tab:red", ms=8, mew=2, zorder=5,
                label="not localized: ICP's best try (not verified)")
    ax.margins(0.08)  # room for the names at the edges
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (map's world frame)")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3, alpha=0.5)
    _legend(ax, "best")
    n_fail = len(results) - len(ok)
    head = f"{title}\n{len(ok)} of {len(results)} scans localized, {n_fail} not"
    if truths:
        head += f"; {len(ok) - len(wrong)} right, {len(wrong)} wrong ({truths[0].thresholds})" + _errors(truths)
    fig.tight_layout()
    xy, texts, nowhere = _scan_labels(names, results, truths, ok, wrong)
    if nowhere:
        shown = ", ".join(nowhere[:8]) + (f" and {len(nowhere) - 8} more" if len(nowhere) > 8 else "")
        head += f"\nnot localized, no pose to draw: {shown}"
    ax.set_title(head, fontsize=10)
    fig.tight_layout()
    from oreos.plots.labels import place_labels

    labels = place_labels(ax, xy, texts, fontsize=7, avoid=map_xy)
    return fig, labels


def _errors(truths: Sequence[TruthPicture]) -> str:
    """``; error median 0.03 m, 0.02 deg, max 0.19 m, 0.24 deg`` of the localized scans (as the summary line
    says it), ``""`` where none was localized."""
    m = np.array([t.error_m for t in truths if t.right is not None], dtype=np.float64)
    d = np.array([t.error_yaw_deg for t in truths if t.right is not None], dtype=np.float64)
    if not len(m):
        return ""
    return (f"\nerror median {np.median(m):.2f} m, {np.median(d):.2f} deg, "
            f"max {m.max():.2f} m, {d.max():.2f} deg")


def _scan_labels(names: Sequence[str], results: Sequence[LocalizationResult], truths: Sequence[TruthPicture] | None,
                 ok: list[int], wrong: set[int]) -> tuple[np.ndarray, list[str], list[str]]:
    """Where each scan's name goes (its pose, a failure's best try, else its truth) and the names of the failures
    that have nowhere to go. Beyond :data:`NAMED_SCANS` scans, only those not localized right are named."""
    many = len(results) > NAMED_SCANS
    xy, texts, nowhere = [], [], []
    for i, (name, r) in enumerate(zip(names, results)):
        good = i in ok and i not in wrong
        if many and good:
            continue
        if i in ok:
            xy.append((r.x_m, r.y_m))
        elif r.best_guess is not None:
            xy.append((r.best_guess.x_m, r.best_guess.y_m))
        elif truths is not None:
            xy.append(tuple(truths[i].T_world_lidar[:2, 3]))
        else:
            nowhere.append(name)
            continue
        texts.append(name if good else f"{name} (wrong)" if i in ok else f"{name} (not localized)")
        if len(texts) >= NAMED_SCANS:
            break
    return np.array(xy, dtype=np.float64).reshape(-1, 2), texts, nowhere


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
    return PlacePicture(cloud, xy, tuple(int(c.index) for c in cands))


def picture_name(i: int, name: str) -> str:
    """The PNG file name of the ``i``-th scan of a run (0-based), from its name: ``0003_000720.png``."""
    import re

    stem = re.sub(r"[^A-Za-z0-9_.+-]+", "_", name).strip("._") or "scan"
    return f"{i:04d}_{stem[:60]}.png"


TRAJECTORY_PNG = "trajectory.png"
