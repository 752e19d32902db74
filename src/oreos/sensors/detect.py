"""Guess a LiDAR from one scan: its rings, vertical field of view, azimuth resolution and range.

Three ways to tell which ring a point belongs to, the first that applies:

1. the file says it (NCLT ``velodyne_sync``: each point's laser id), see :func:`ring_ids_of_file`;
2. the point ordering: a ring-major scan (KITTI ``.bin``: one full turn of
   azimuth per ring) turns once per ring, so the rings are its turns;
3. the elevation histogram: each ring is a sharp peak of the points'
   elevation angles. Where the points are not in the sensor's frame (NCLT's
   body frame, 1 m below the sensor) the peaks are blurred; the height of the
   beams' origin above the frame's origin is then searched (-1.5..1.5 m) for
   the sharpest rings.

Then each ring's elevation is its points' median (top ring first), the
azimuth step is the most common gap between neighbouring azimuths of one ring
(dropped returns only make some gaps wider), and the range is the scan's.

A scan whose elevation peaks are no rings (more than :data:`MAX_RINGS`, or a
field of view narrower than half a turn: the Livox Avia's rosette) is told as
a LiDAR without rings: its field of view, azimuth and elevation (the extent of
its returns), is what tells it. :func:`rank_presets` scores every preset of
:mod:`oreos.sensors` against the detection (ring count, then how far its
beams lie from the detected ones; for no rings, how far its field of view's
edges lie from the scan's), :func:`fitting_preset` takes the best that the
scan also fits as ``--sensor`` (:mod:`oreos.sensors.fit`, the decision
``project`` and the localizer make too), and :func:`detected_sensor` turns the
detection into a sensor for a YAML file (:func:`oreos.sensors.file.write_sensor_file`);
these live in :mod:`oreos.sensors.match`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from oreos.errors import SensorError
from oreos.sensors.detected import DetectedSensor
from oreos.sensors.match import (  # noqa: F401 (re-exported: first defined here)
    FOV_TOLERANCE_DEG,
    PresetFit,
    best_preset,
    detected_sensor,
    fitting_preset,
    rank_presets,
)

log = logging.getLogger(__name__)

MIN_RANGE_M = 0.5
"""Returns closer than this (invalid returns at the origin, the vehicle) are left out of every statistic."""
_BIN_DEG = 0.01
_MIN_RING_POINTS = 8
MAX_RINGS = 128
"""More elevation peaks than this (the most beams of a preset) are no rings: a non-repetitive pattern."""
MIN_RING_COVERAGE_DEG = 180.0
"""A scan whose returns span less azimuth than this is of a limited-field LiDAR, told by its field of view."""


def ring_ids_of_file(path: str | Path) -> np.ndarray | None:
    """The laser id of each point where the file stores one (NCLT ``velodyne_sync`` ``.bin``), else None.

    The ids are in the order of :func:`oreos.io.readers.read_scan`'s points (NCLT files hold no
    invalid points, so none are dropped).
    """
    from oreos.io.readers import guess_format

    path = Path(path)
    if path.is_file() and path.suffix.lower() == ".bin" and guess_format(path) == "nclt" and path.stat().st_size % 8 == 0:
        return np.fromfile(path, dtype=np.uint8).reshape(-1, 8)[:, 7].astype(np.int32)
    return None


def detect_sensor(points: np.ndarray, ring_ids: np.ndarray | None = None) -> DetectedSensor:
    """Guess the LiDAR of ``points`` (``(N, 3+)``, in file order); ``ring_ids``: each point's laser, if known."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise SensorError(f"a scan must be an (N, 3+) array of points, got shape {pts.shape}")
    xyz = pts[:, :3].astype(np.float64)
    rng = np.linalg.norm(xyz, axis=1)
    keep = np.isfinite(rng) & (rng > MIN_RANGE_M)
    if ring_ids is not None and len(ring_ids) != len(pts):
        raise SensorError(f"{len(ring_ids)} ring ids for {len(pts)} points")
    xyz, rng = xyz[keep], rng[keep]
    if len(xyz) < 100:
        raise SensorError(f"only {len(xyz)} points farther than {MIN_RANGE_M:g} m: too few to tell the sensor")
    az = np.degrees(np.arctan2(xyz[:, 1], xyz[:, 0]))
    az_min, az_max = _azimuth_span(az)
    if ring_ids is not None:
        ring, source = np.unique(np.asarray(ring_ids)[keep], return_inverse=True)[1], "laser ids"
    else:
        ring, source = _rings_from_ordering(az), "point ordering"
        if ring is None:
            ring, source = None, "elevation histogram"
    if ring is None and az_max - az_min < MIN_RING_COVERAGE_DEG:  # a limited field of view: no rings to tell
        return _without_rings(xyz, rng, az_min, az_max)
    if ring is not None:
        dz = _best_origin_height(xyz, ring)
        el = _elevations(xyz, dz)
    else:
        dz = _sharpest_origin_height(xyz)
        el = _elevations(xyz, dz)
        ring = _rings_from_histogram(el)
        if len(np.unique(ring)) > MAX_RINGS:
            return _without_rings(xyz, rng, az_min, az_max)
    elevations, counts = _ring_elevations(el, ring)
    order = np.argsort(-elevations, kind="stable")
    step = _azimuth_step(az, ring)
    det = DetectedSensor(
        rings=len(elevations), ring_elevations_deg=tuple(round(float(e), 3) for e in elevations[order]),
        ring_points=tuple(int(c) for c in counts[order]), azimuth_step_deg=round(step, 5),
        azimuth_samples=int(round(360.0 / step)), max_range_m=round(float(rng.max()), 2),
        min_range_m=round(float(rng.min()), 2), origin_height_m=round(dz, 2), ring_source=source, points=len(xyz),
        azimuth_min_deg=az_min, azimuth_max_deg=az_max, **_elevation_span(xyz))
    log.debug("detected %s", det.summary())
    return det


def _azimuth_span(az: np.ndarray) -> tuple[float, float]:
    """The azimuths the returns span: -180..180 unless their widest gap is wider than 20 deg and lies behind
    the sensor (a field ahead of it, the Livox Avia's); its edges then leave out 0.1 % of the points beyond
    each. A gap elsewhere (a blocked sector ahead, MulRan's radar) is of a LiDAR that still turns all round."""
    a = np.sort(az)
    gaps = np.diff(np.r_[a, a[0] + 360.0])
    i = int(gaps.argmax())
    if gaps[i] <= 20.0 or i != len(a) - 1:
        return -180.0, 180.0
    lo, hi = np.percentile(a, [0.1, 99.9])
    return round(float(lo), 2), round(float(hi), 2)


def _elevation_span(xyz: np.ndarray) -> dict[str, float]:
    el = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    lo, hi = np.percentile(el, [0.5, 99.5])
    return {"elevation_max_deg": round(float(hi), 2), "elevation_min_deg": round(float(lo), 2)}


def _without_rings(xyz: np.ndarray, rng: np.ndarray, az_min: float, az_max: float) -> DetectedSensor:
    """A scan of a LiDAR without rings: its field of view and ranges."""
    det = DetectedSensor(
        rings=0, ring_elevations_deg=(), ring_points=(), azimuth_step_deg=0.0, azimuth_samples=0,
        max_range_m=round(float(rng.max()), 2), min_range_m=round(float(rng.min()), 2), origin_height_m=0.0,
        ring_source="none", points=len(xyz), azimuth_min_deg=az_min, azimuth_max_deg=az_max, **_elevation_span(xyz))
    log.debug("detected %s", det.summary())
    return det


def _elevations(xyz: np.ndarray, dz: float) -> np.ndarray:
    return np.degrees(np.arctan2(xyz[:, 2] - dz, np.hypot(xyz[:, 0], xyz[:, 1])))


def _rings_from_ordering(az: np.ndarray) -> np.ndarray | None:
    """Ring of each point of a ring-major scan (each ring one steady turn of azimuth), else None."""
    d = (np.diff(az) + 180.0) % 360.0 - 180.0
    net, total = abs(float(d.sum())) / 360.0, float(np.abs(d).sum()) / 360.0
    if net < 3.5 or total > 1.05 * net:  # a column-major or shuffled scan turns about once, or back and forth
        return None
    turns = np.concatenate([[0.0], np.cumsum(d * math.copysign(1.0, float(d.sum())))])
    start = turns[0]
    ring = np.floor((turns - start) / 360.0 + 1e-9).astype(np.int64)
    # the seam of a turn jitters by a step or two: a point is in the ring most of its neighbours are in
    return np.minimum(ring, int(round(net)) - 1) if round(net) >= 1 else ring


def _search_height(cost: Callable[[float], float]) -> float:
    """The height in -1.5..1.5 m of least ``cost``: 10 cm steps, then 2 cm steps around the best (ties: nearer 0)."""
    def best_of(grid: np.ndarray) -> float:
        costs = np.array([cost(float(dz)) for dz in grid])
        near = np.flatnonzero(costs <= costs.min() + 1e-3 * abs(costs.min()) + 1e-12)
        return float(grid[near[np.argmin(np.abs(grid[near]))]])

    coarse = best_of(np.round(np.arange(-1.5, 1.5001, 0.1), 3))
    return best_of(np.round(np.arange(coarse - 0.1, coarse + 0.1001, 0.02), 3))


def _best_origin_height(xyz: np.ndarray, ring: np.ndarray) -> float:
    """The beams' origin height (-1.5..1.5 m, to 2 cm) that makes each ring's elevations tightest."""
    sub = slice(None, None, max(1, len(xyz) // 20000))
    x, r = xyz[sub], ring[sub]
    groups = [np.flatnonzero(r == k) for k in np.unique(r)]
    groups = [g for g in groups if len(g) >= _MIN_RING_POINTS]
    if not groups:
        return 0.0

    def spread(dz: float) -> float:
        el = _elevations(x, dz)
        return float(np.mean([np.subtract(*np.percentile(el[g], [75, 25])) for g in groups]))

    best = _search_height(spread)
    return 0.0 if abs(best) < 0.03 else best


def _histogram(el: np.ndarray) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    h, _ = np.histogram(el, bins=np.arange(-90.0, 90.0 + _BIN_DEG / 2, _BIN_DEG))
    return gaussian_filter1d(h.astype(np.float64), 3.0)


def _sharpest_origin_height(xyz: np.ndarray) -> float:
    """The origin height whose elevation histogram is most peaked, ground points left out.

    The ground would collapse to one elevation at the sensor's mount height, so the points
    of the lowest 20% of heights do not vote.
    """
    sub = xyz[:: max(1, len(xyz) // 40000)]
    sub = sub[sub[:, 2] > np.percentile(sub[:, 2], 20)]

    def blur(dz: float) -> float:  # the histogram's sharpness, negated
        h = _histogram(_elevations(sub, dz))
        return -float((h * h).sum() / max(h.sum(), 1.0) ** 2)

    best = _search_height(blur)
    # the unshifted frame unless another origin sharpens the rings clearly
    return 0.0 if -blur(0.0) > 0.9 * -blur(best) else best


def _rings_from_histogram(el: np.ndarray) -> np.ndarray:
    """Ring of each point: its nearest peak of the elevation histogram (peaks at least 0.15 deg apart)."""
    from scipy.signal import find_peaks

    h = _histogram(el)
    floor = np.percentile(h[h > 0.5], 90) if (h > 0.5).any() else 1.0
    peaks, _ = find_peaks(h, prominence=0.02 * floor, height=0.01 * floor, distance=int(round(0.15 / _BIN_DEG)))
    if len(peaks) == 0:
        raise SensorError("no rings found in the scan's elevation angles (a scan of a LiDAR with rings?)")
    centres = -90.0 + _BIN_DEG * (peaks + 0.5)
    edges = 0.5 * (centres[1:] + centres[:-1])
    return np.searchsorted(edges, el).astype(np.int64)


def _ring_elevations(el: np.ndarray, ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Median elevation and point count of each ring with enough points (ring labels renumbered)."""
    labels, inv, counts = np.unique(ring, return_inverse=True, return_counts=True)
    med = np.array([np.median(el[inv == k]) for k in range(len(labels))])
    ok = counts >= _MIN_RING_POINTS
    if not ok.any():
        raise SensorError("no ring holds enough points to tell its elevation")
    return med[ok], counts[ok]


def _azimuth_step(az: np.ndarray, ring: np.ndarray) -> float:
    """The most common gap between neighbouring azimuths of one ring (degrees)."""
    gaps = []
    for k in np.unique(ring):
        a = np.sort(az[ring == k])
        if len(a) >= _MIN_RING_POINTS:
            g = np.diff(a)
            gaps.append(g[g > 1e-3])
    g = np.concatenate(gaps) if gaps else np.zeros(0)
    g = g[g < 5.0]
    if len(g) < 10:
        raise SensorError("too few neighbouring returns in a ring to tell the azimuth resolution")
    # the mode on bins 2% wide (a relative width: fine steps and coarse ones alike), then the median near it
    edges = np.exp(np.arange(math.log(1e-3), math.log(5.0) + 0.02, 0.02))
    h, _ = np.histogram(g, bins=edges)
    i = int(np.argmax(h))
    mode = math.sqrt(edges[i] * edges[i + 1])
    near = g[np.abs(g - mode) < 0.2 * mode]
    return float(np.median(near)) if len(near) else float(mode)


