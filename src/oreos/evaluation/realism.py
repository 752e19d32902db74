"""Statistics of LiDAR scans that say how real a simulated scan looks (compared with real frames of the same sensor).

Every figure is a pure function of one ``(N, 4)`` scan (x y z intensity, the
sensor frame, z up) and its sensor; nothing uses a pose, so real frames
without ground truth count as well. The ground is found in the scan itself
(:func:`fit_ground`), so the figures do not depend on a preset's nominal
mounting height.

- ``points``: returns per scan;
- ``empty``: fraction of empty pixels of the sensor's range image;
- ``ground``: fraction of points within 0.25 m of the fitted ground plane;
- ``low_clutter``: fraction of points 0.3-2.0 m above the ground within 20 m (cars, hedges, fences, people);
- ``sensor_height_m``: the sensor's height over the fitted ground plane;
- ``pitch_deg`` / ``roll_abs_deg``: the ground plane's pitch (towards +x, signed) and roll (its size) in the
  sensor frame: the mounting attitude plus the road's slope and camber;
- ``ground_rms_m``: robust spread of the ground points around the plane within 4-15 m (range noise, kerbs);
- ``ring_intensity_cv``: spread of the per-row median intensity over the rows (per-laser gain);
- ``mixed_edges``: share of depth edges (> 1 m between azimuth neighbours) with a return in between;
- ``range_*``: share of points per range bin;
- ``side_far``: share of the Scan Context bins beside the sensor (azimuth 60-120 and 240-300 deg) 20-40 m
  away that hold a point: how far a street front lets the sensor see past it.

Pairs (:func:`scancontext_distance`): the Scan Context distance of two scans
of the same place about 1 m apart, and of two different places; together they
say how separable places are, which is what a loop-closure F1 measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.baselines.scancontext import ScanContextConfig, refine_shift, scan_context, shift_distances
from oreos.sensors.projection import EMPTY, project
from oreos.sensors.presets import SensorPreset
from oreos.sensors.lookup import get_sensor

RANGE_BINS_M = (0.0, 5.0, 10.0, 20.0, 40.0, 120.0)
FIGURES: tuple[str, ...] = ("points", "empty", "sensor_height_m", "ground", "low_clutter", "pitch_deg", "roll_abs_deg",
                            "ground_rms_m",
                            "ring_intensity_cv", "mixed_edges") + tuple(
    f"range_{a:g}_{b:g}" for a, b in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:])) + ("side_far",)


@dataclass(frozen=True)
class GroundPlane:
    normal: np.ndarray
    """Unit normal (z > 0)."""
    offset_m: float
    """Plane: ``normal . p + offset_m = 0``; the sensor is ``offset_m`` above it."""

    def height(self, pts: np.ndarray) -> np.ndarray:
        return pts[:, :3] @ self.normal + self.offset_m

    @property
    def tilt_deg(self) -> float:
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))

    @property
    def pitch_deg(self) -> float:
        return float(np.degrees(np.arctan2(self.normal[0], self.normal[2])))

    @property
    def roll_deg(self) -> float:
        return float(np.degrees(np.arctan2(self.normal[1], self.normal[2])))


def fit_ground(points: np.ndarray, r_min_m: float = 3.0, r_max_m: float = 20.0, iters: int = 4) -> GroundPlane:
    """The road plane of a scan: least squares on the low points near the sensor, refined on its inliers."""
    p = np.asarray(points[:, :3], np.float64)
    r = np.hypot(p[:, 0], p[:, 1])
    near = p[(r > r_min_m) & (r < r_max_m)]
    if len(near) < 50:
        return GroundPlane(np.array([0.0, 0.0, 1.0]), float(-np.percentile(p[:, 2], 5)) if len(p) else 0.0)
    z0 = float(np.percentile(near[:, 2], 20))
    sel = near[np.abs(near[:, 2] - z0) < 0.4]
    a = b = 0.0
    c = z0
    for k in range(iters):
        if len(sel) < 30:
            break
        A = np.c_[sel[:, 0], sel[:, 1], np.ones(len(sel))]
        (a, b, c), *_ = np.linalg.lstsq(A, sel[:, 2], rcond=None)
        res = near[:, 2] - (a * near[:, 0] + b * near[:, 1] + c)
        sel = near[np.abs(res) < (0.3 if k < iters - 2 else 0.15)]
    n = np.array([-a, -b, 1.0])
    n /= np.linalg.norm(n)
    return GroundPlane(n, float(-c * n[2]))


def mixed_edge_share(img: np.ndarray, edge_m: float = 1.0) -> float:
    """Share of depth edges between azimuth neighbours two pixels apart that have a return in between."""
    left, mid, right = img[:, :-2], img[:, 1:-1], img[:, 2:]
    ok = (left != EMPTY) & (right != EMPTY)
    edge = ok & (np.abs(left - right) > edge_m)
    if not edge.any():
        return 0.0
    lo, hi = np.minimum(left, right), np.maximum(left, right)
    between = edge & (mid != EMPTY) & (mid > lo + 0.3) & (mid < hi - 0.3)
    return float(between.sum() / edge.sum())


def scan_figures(points: np.ndarray, sensor: str | SensorPreset) -> dict[str, float]:
    """Every figure of :data:`FIGURES` for one scan."""
    preset = get_sensor(sensor)
    pts = np.asarray(points, np.float32)
    pts = pts[np.isfinite(pts[:, :3]).all(1) & (np.linalg.norm(pts[:, :3], axis=1) > 0.5)]
    img = project(pts, preset)
    gp = fit_ground(pts)
    h = gp.height(pts)
    r = np.linalg.norm(pts[:, :3], axis=1)
    rxy = np.hypot(pts[:, 0], pts[:, 1])
    ring = (rxy > 4) & (rxy < 15) & (np.abs(h) < 0.3)
    hr = h[ring]
    rms = float(1.4826 * np.median(np.abs(hr - np.median(hr)))) if len(hr) else float("nan")
    if pts.shape[1] > 3 and len(pts):
        inten = np.asarray(pts[:, 3], np.float64)
        # per-row intensity: the row a point falls in (the projection's own rows)
        up, down = np.radians(preset.fov_up_deg), np.radians(preset.fov_down_deg)
        el = np.arcsin(np.clip(pts[:, 2] / np.maximum(r, 1e-6), -1, 1))
        row = np.clip(((up - el) / (up - down) * preset.rows).astype(np.int64), 0, preset.rows - 1)
        med = [np.median(inten[row == k]) for k in range(preset.rows) if (row == k).sum() >= 200]
        med = np.asarray(med)
        cv = float(med.std() / med.mean()) if len(med) > 2 and med.mean() > 0 else float("nan")
    else:
        cv = float("nan")
    out = {
        "points": float(len(pts)),
        "empty": float((img == EMPTY).mean()),
        "ground": float((np.abs(h) < 0.25).mean()) if len(pts) else float("nan"),
        "low_clutter": float(((h > 0.3) & (h < 2.0) & (rxy < 20)).mean()) if len(pts) else float("nan"),
        "sensor_height_m": gp.offset_m,
        "pitch_deg": gp.pitch_deg,
        "roll_abs_deg": abs(gp.roll_deg),
        "ground_rms_m": rms,
        "ring_intensity_cv": cv,
        "mixed_edges": mixed_edge_share(img),
    }
    out["side_far"] = side_far_share(pts)
    hist, _ = np.histogram(r, bins=RANGE_BINS_M)
    for (a, b), v in zip(zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:]), hist / max(len(pts), 1)):
        out[f"range_{a:g}_{b:g}"] = float(v)
    return out


def side_far_share(points: np.ndarray, cfg: ScanContextConfig = ScanContextConfig(),
                   ranges_m: tuple[float, float] = (20.0, 40.0)) -> float:
    """Share of the Scan Context bins 60-120 and 240-300 deg from ahead, ``ranges_m`` away, that hold a point."""
    sc = scan_context(points, cfg) > 0
    r_edges = np.arange(cfg.rings + 1) * cfg.max_radius_m / cfg.rings
    rings = (r_edges[:-1] >= ranges_m[0]) & (r_edges[1:] <= ranges_m[1])
    az = (np.arange(cfg.sectors) + 0.5) * 360.0 / cfg.sectors
    side = (np.abs(az - 90.0) < 30.0) | (np.abs(az - 270.0) < 30.0)
    return float(sc[np.ix_(rings, side)].mean())


def scancontext_distance(a: np.ndarray, b: np.ndarray, cfg: ScanContextConfig = ScanContextConfig()) -> float:
    """Scan Context distance of two scans at their best relative yaw."""
    return refine_shift(shift_distances(scan_context(a, cfg), scan_context(b, cfg))[0])[1]


def pair_figures(scans: list[np.ndarray], xy: np.ndarray, *, near_m: tuple[float, float] = (0.5, 2.0),
                 far_m: float = 30.0) -> dict[str, list[float]]:
    """Scan Context distances of the pairs of ``scans`` (positions ``xy``) ``near_m`` apart and ``far_m`` or more."""
    out: dict[str, list[float]] = {"sc_near": [], "sc_far": []}
    for i in range(len(scans)):
        for j in range(i + 1, len(scans)):
            d = float(np.hypot(*(xy[i] - xy[j])))
            if near_m[0] <= d <= near_m[1]:
                out["sc_near"].append(scancontext_distance(scans[i], scans[j]))
            elif d >= far_m:
                out["sc_far"].append(scancontext_distance(scans[i], scans[j]))
    return out


def summarize(values: list[float]) -> tuple[float, float, float, int]:
    """(median, min, max, count) of finite values (NaN when none)."""
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if not len(v):
        return (float("nan"),) * 3 + (0,)
    return float(np.median(v)), float(v.min()), float(v.max()), len(v)


# --- a limited-field sensor (Livox Avia) against keyframes its SLAM thinned out ---------------------------------

FOV_RANGE_BINS_M = (0.0, 3.0, 5.0, 10.0, 20.0, 40.0, 500.0)
FOV_FIGURES: tuple[str, ...] = ("points", "fov_covered", "above_horizon", "range_median_m") + tuple(
    f"range_{a:g}_{b:g}" for a, b in zip(FOV_RANGE_BINS_M[:-1], FOV_RANGE_BINS_M[1:]))
"""The figures of :func:`fov_figures`."""


def keep_every(points: np.ndarray, n: int) -> np.ndarray:
    """Every ``n``-th point in the scan's own (time) order, from the first: a LiDAR-inertial odometry's point
    filter (FAST-LIO's ``point_filter_num``), which thins a scan by angle, not by a voxel grid."""
    if n < 1:
        raise ValueError(f"keep every n-th point: n must be >= 1, got {n}")
    return points[::n]


def angular_spacing_deg(points: np.ndarray) -> float:
    """Median angle between a point's direction and its nearest neighbour's, seen from the sensor [deg].

    A voxel grid leaves points about a voxel apart at every range; thinning by angle (:func:`keep_every`)
    leaves them a fixed angle apart: this figure says how far apart, whatever the range."""
    from scipy.spatial import cKDTree

    p = np.asarray(points[:, :3], np.float64)
    r = np.linalg.norm(p, axis=1)
    u = p[r > 0] / r[r > 0, None]
    if len(u) < 2:
        return float("nan")
    d, _ = cKDTree(u).query(u, k=2)
    return float(np.degrees(2.0 * np.arcsin(np.clip(np.median(d[:, 1]) / 2.0, 0.0, 1.0))))


def fov_figures(points: np.ndarray, sensor: str | SensorPreset, cell_deg: float = 5.0) -> dict[str, float]:
    """Every figure of :data:`FOV_FIGURES` for one scan of a limited-field sensor.

    ``fov_covered``: share of the ``cell_deg`` x ``cell_deg`` cells of the sensor's field of view (azimuth and
    elevation range of its preset) that hold a point; ``above_horizon``: share of the points above the
    sensor's horizontal plane; ``range_*``: share of the points per range bin (:data:`FOV_RANGE_BINS_M`).
    """
    preset = get_sensor(sensor)
    p = np.asarray(points[:, :3], np.float64)
    r = np.linalg.norm(p, axis=1)
    p, r = p[r > 0], r[r > 0]
    az = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    el = np.degrees(np.arcsin(np.clip(p[:, 2] / r, -1.0, 1.0)))
    n_az = max(int(round(preset.azimuth_span_deg / cell_deg)), 1)
    n_el = max(int(round(preset.fov_deg / cell_deg)), 1)
    ia = np.floor((az - preset.azimuth_min_deg) / preset.azimuth_span_deg * n_az).astype(np.int64)
    ie = np.floor((el - preset.fov_down_deg) / preset.fov_deg * n_el).astype(np.int64)
    inside = (ia >= 0) & (ia < n_az) & (ie >= 0) & (ie < n_el)
    cells = np.unique(ia[inside] * n_el + ie[inside])
    out = {"points": float(len(p)), "fov_covered": float(len(cells) / (n_az * n_el)),
           "above_horizon": float((p[:, 2] > 0).mean()) if len(p) else float("nan"),
           "range_median_m": float(np.median(r)) if len(r) else float("nan")}
    hist, _ = np.histogram(r, bins=FOV_RANGE_BINS_M)
    for (a, b), v in zip(zip(FOV_RANGE_BINS_M[:-1], FOV_RANGE_BINS_M[1:]), hist / max(len(p), 1)):
        out[f"range_{a:g}_{b:g}"] = float(v)
    return out


def empty_above_below(points: np.ndarray, sensor: str | SensorPreset, blocked: np.ndarray | None = None
                      ) -> tuple[float, float]:
    """Share of empty pixels of the sensor's range image in the rows above and below the horizon (0 deg),
    leaving out the pixels of ``blocked`` (a ``(rows, cols)`` mask: what the rig hides in every scan)."""
    preset = get_sensor(sensor)
    img = project(np.asarray(points, np.float32), preset)
    centre = preset.fov_up_deg - (np.arange(preset.rows) + 0.5) * (preset.fov_up_deg - preset.fov_down_deg) / preset.rows
    keep = np.ones(img.shape, bool) if blocked is None else ~blocked
    empty = img == EMPTY
    up, down = keep & (centre > 0)[:, None], keep & (centre <= 0)[:, None]
    return (float(empty[up].mean()) if up.any() else float("nan"),
            float(empty[down].mean()) if down.any() else float("nan"))


def surface_holes(points: np.ndarray, sensor: str | SensorPreset, blocked: np.ndarray | None = None) -> float:
    """Share of the pixels of the sensor's range image (but ``blocked``) that are empty between two returns of one
    surface: the pixels above and below it in its column return, at ranges within 10 % + 0.3 m of each other.
    A dark or specular patch (a window, a black car) drops such returns; the sky or the cut of near points
    leaves whole regions empty, not holes."""
    preset = get_sensor(sensor)
    img = project(np.asarray(points, np.float32), preset)
    up, mid, dn = img[:-2], img[1:-1], img[2:]
    both = (up != EMPTY) & (dn != EMPTY)
    hole = (mid == EMPTY) & both & (np.abs(up - dn) < 0.1 * np.maximum(up, dn) + 0.3)
    keep = np.ones(mid.shape, bool) if blocked is None else ~blocked[1:-1]
    return float(hole[keep].mean()) if keep.any() else float("nan")
