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
:func:`rank_presets` scores every preset of :mod:`oreos.sensors` against the
detection (ring count, then how far its beams lie from the detected ones) and
:func:`detected_sensor` turns the detection into a sensor for a YAML file
(:func:`oreos.sensors.file.write_sensor_file`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.errors import SensorError
from oreos.sensors.presets import SENSORS, SensorPreset

log = logging.getLogger(__name__)

MIN_RANGE_M = 0.5
"""Returns closer than this (invalid returns at the origin, the vehicle) are left out of every statistic."""
_BIN_DEG = 0.01
_MIN_RING_POINTS = 8


@dataclass(frozen=True)
class DetectedSensor:
    """What one scan tells of its LiDAR (angles in degrees, top ring first)."""

    rings: int
    ring_elevations_deg: tuple[float, ...]
    ring_points: tuple[int, ...]
    """Points seen by each ring (top first)."""
    azimuth_step_deg: float
    azimuth_samples: int
    """Azimuth samples a turn (``360 / azimuth_step_deg``): the natural image columns."""
    max_range_m: float
    min_range_m: float
    origin_height_m: float
    """Height of the beams' origin above the scan frame's origin (0 for a scan in the sensor's frame)."""
    ring_source: str
    """How rings were told apart: ``laser ids``, ``point ordering`` or ``elevation histogram``."""
    points: int

    @property
    def fov_up_deg(self) -> float:
        return self.ring_elevations_deg[0]

    @property
    def fov_down_deg(self) -> float:
        return self.ring_elevations_deg[-1]

    def summary(self) -> str:
        """One line for people."""
        h = self.origin_height_m
        origin = (f", the beams' origin {abs(h):.2f} m {'above' if h > 0 else 'below'} the scan frame's origin"
                  if h else "")
        return (f"{self.rings} rings {self.fov_up_deg:+.2f}..{self.fov_down_deg:+.2f} deg (from the {self.ring_source}), "
                f"{self.azimuth_samples} azimuth samples a turn ({self.azimuth_step_deg:.3f} deg), "
                f"ranges {self.min_range_m:.1f}..{self.max_range_m:.1f} m{origin}")


@dataclass(frozen=True)
class PresetFit:
    """How well one preset explains a detection."""

    name: str
    beams: int
    ring_difference: int
    """Preset beams minus detected rings."""
    elevation_error_deg: float
    """Mean distance of each detected ring to the preset's nearest beam and of each beam to the nearest ring."""
    azimuth_ratio: float
    """Detected azimuth samples over the preset's (1: the same resolution)."""
    ring_error_deg: float = 0.0
    """Mean distance of each detected ring to the preset's nearest beam (one way)."""
    unseen_beams: int = 0
    """Preset beams above the top ring or below the bottom ring (beams that saw only sky, say)."""

    @property
    def fits(self) -> bool:
        """Same ring count and beams within half a degree on average; or every ring on a beam (within
        0.25 deg) and the beams without a ring all beyond the rings' span (no return in this scan)."""
        if self.ring_difference == 0:
            return self.elevation_error_deg < 0.5
        return 0 < self.ring_difference == self.unseen_beams and self.ring_error_deg < 0.25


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
    if ring_ids is not None:
        ring, source = np.unique(np.asarray(ring_ids)[keep], return_inverse=True)[1], "laser ids"
    else:
        ring, source = _rings_from_ordering(az), "point ordering"
        if ring is None:
            ring, source = None, "elevation histogram"
    if ring is not None:
        dz = _best_origin_height(xyz, ring)
        el = _elevations(xyz, dz)
    else:
        dz = _sharpest_origin_height(xyz)
        el = _elevations(xyz, dz)
        ring = _rings_from_histogram(el)
    elevations, counts = _ring_elevations(el, ring)
    order = np.argsort(-elevations, kind="stable")
    step = _azimuth_step(az, ring)
    det = DetectedSensor(
        rings=len(elevations), ring_elevations_deg=tuple(round(float(e), 3) for e in elevations[order]),
        ring_points=tuple(int(c) for c in counts[order]), azimuth_step_deg=round(step, 5),
        azimuth_samples=int(round(360.0 / step)), max_range_m=round(float(rng.max()), 2),
        min_range_m=round(float(rng.min()), 2), origin_height_m=round(dz, 2), ring_source=source, points=len(xyz))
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


def rank_presets(det: DetectedSensor) -> list[PresetFit]:
    """Every preset scored against ``det``, the best first (ring count, then elevation error; ties keep
    the presets' order, so a sensor comes before a convention that copies its beams)."""
    mine = np.asarray(det.ring_elevations_deg)
    fits = []
    for name, p in SENSORS.items():
        beams = p.beam_elevations().astype(np.float64)
        ring_err = float(np.abs(mine[:, None] - beams[None]).min(axis=1).mean())
        err = 0.5 * (ring_err + np.abs(beams[:, None] - mine[None]).min(axis=1).mean())
        unseen = int(((beams > mine.max() + 0.3) | (beams < mine.min() - 0.3)).sum())
        samples = p.azimuth_samples or p.cols
        fits.append(PresetFit(name, len(beams), len(beams) - det.rings, round(float(err), 3),
                              round(det.azimuth_samples / samples, 3), round(ring_err, 3), unseen))
    return sorted(fits, key=lambda f: (not f.fits, f.ring_difference != 0, round(f.elevation_error_deg, 2)))


def best_preset(det: DetectedSensor) -> PresetFit | None:
    """The preset that fits ``det`` (see :attr:`PresetFit.fits`), if any."""
    best = rank_presets(det)[0]
    return best if best.fits else None


def detected_sensor(det: DetectedSensor, name: str, *, cols: int | None = None, source: str = "") -> SensorPreset:
    """A sensor with the detected rings (one image row each), for a YAML sensor file.

    ``cols`` defaults to the fitting preset's image columns, else the detected azimuth samples. The
    maximum range is the scan's farthest return rounded up to 10 m; a beams' origin off the scan frame's
    is kept as every beam's ``beam_z_offsets_m``.
    """
    from oreos.sensors.presets import rows_centred_fov

    fit = best_preset(det)
    width = cols or (SENSORS[fit.name].cols if fit is not None else det.azimuth_samples)
    beams = _strictly_decreasing(det.ring_elevations_deg)
    like = f", like preset {fit.name}" if fit is not None else ""
    if fit is not None and fit.unseen_beams:  # the preset's beams, those this scan's returns did not show included
        beams = tuple(float(b) for b in SENSORS[fit.name].beam_elevations())
        like += f" ({fit.unseen_beams} of its beams had no return in the scan)"
    up, down = rows_centred_fov(beams, len(beams))
    where = f" of {source}" if source else ""
    return SensorPreset(
        name=name, rows=len(beams), cols=int(width), fov_up_deg=up, fov_down_deg=down,
        max_range_m=float(10 * math.ceil(det.max_range_m / 10.0)), min_range_m=0.0, beam_elevations_deg=beams,
        azimuth_samples=det.azimuth_samples,
        description=f"detected by oreos sensor detect from one scan{where}{like}"[:200],
        platform="car" if fit is None else SENSORS[fit.name].platform,
        mount_height_m=SENSORS[fit.name].mount_height_m if fit is not None else 1.73,
        beam_z_offsets_m=(float(det.origin_height_m),) * len(beams) if det.origin_height_m else (),
    )


def _strictly_decreasing(values: tuple[float, ...]) -> tuple[float, ...]:
    """Top first, each at least 0.001 deg below the one above (a sensor file refuses equal beams)."""
    out: list[float] = []
    for v in sorted(values, reverse=True):
        out.append(round(min(v, out[-1] - 0.001), 3) if out else v)
    return tuple(out)
