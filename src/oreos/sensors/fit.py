"""Does a scan fit a sensor? The one decision ``sensor detect``, ``project`` and the localizer share.

A scan fits sensor S when S sees it whole, measured on the scan's points and
on its range image in S (:func:`scan_fit`), judged by :func:`misfit` in this
order, each with its own numbers:

1. ``outside``: at most ``max_outside_fov`` (10 %) of its points (within S's
   range) lie more than :data:`FOV_MARGIN_DEG` outside S's field of view
   (vertical, and horizontal for a limited one such as the Livox Avia);
2. ``rows``: it fills at least ``min_row_share`` (40 %) of S's image rows
   (a row counts with 2 % of its pixels filled; a scan with every other ring
   removed, 30 of a real OS1-64's 64 rows, is still the sensor's own);
3. ``columns``: it fills at least ``min_col_share`` (half) of S's image
   columns (an Avia's 70 deg scan fills a fifth of a spinning LiDAR's);
4. ``fill``: only against a reference (a map's own scans): at least
   ``min_fill_ratio`` of the pixels their median fills.

The reason names the check and the scan's numbers, the same sentence
wherever it is judged; the callers put their own head before it (``project``
warns, the localizer answers ``other_sensor``). A reference (the medians a
map records of its own scans, :mod:`oreos.map.describe`) relaxes a check
only where its own scans miss it too (a map of OS1-64 scans in the HDL-64E
projection of old maps has a third of its points outside): a map of the
sensor's own scans judges a query exactly as ``project`` does.

Geometry only, no rings: a denser LiDAR's scan fits a sparser sensor of the
same field of view (an HDL-64E scan fits ``hdl32``), and calibration
differences pass (MulRan's OS1-64 fits the datasheet ``os1-64``); which
preset a scan *is* is :mod:`oreos.sensors.detect`'s ranking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oreos.sensors.presets import SensorPreset

FOV_MARGIN_DEG = 3.0
"""A point is outside a sensor's field of view when it lies more than this beyond it."""
OWN_OUTSIDE_SHARE = 0.05
"""A reference whose scans have at most this share outside is the sensor's own: it relaxes nothing."""
OWN_SHARE = 0.9
"""A reference filling at least this share of the rows (columns) is the sensor's own: it relaxes nothing."""
CHECKS: tuple[str, ...] = ("outside", "rows", "columns", "fill")
STATS_STEP_MIN_POINTS = 40_000
"""A scan of this many points or more has its outside share counted on every 4th point (exact enough, 4x
cheaper); the localizer counts the same points, so both give the same numbers."""


def stats_step(n_points: int) -> int:
    """Every how many points the outside share is counted (see :data:`STATS_STEP_MIN_POINTS`)."""
    return 4 if n_points >= STATS_STEP_MIN_POINTS else 1


@dataclass(frozen=True)
class FitLimits:
    """The thresholds of :func:`misfit` (the localizer's come from its config)."""

    max_outside_fov: float = 0.10
    min_row_share: float = 0.4
    min_col_share: float = 0.5
    min_fill_ratio: float = 0.5


@dataclass(frozen=True)
class ScanFit:
    """How one scan fits a sensor (shares in 0..1)."""

    outside_fov: float
    """Points within range that lie outside the field of view (and its margin)."""
    row_share: float
    """Image rows with at least 2 % of their pixels filled."""
    col_share: float
    """Image columns with at least 2 % of their pixels filled."""
    fill: float
    """Image pixels filled."""


def image_fill(image: np.ndarray) -> float:
    """Share of the image's pixels that hold a return (the map records its scans' median)."""
    return float((image > 0).mean())


def row_share(image: np.ndarray) -> float:
    """Share of the image's rows with at least 2% of their pixels filled (the map records its scans' median)."""
    return float(((image > 0).mean(axis=1) >= 0.02).mean())


def col_share(image: np.ndarray) -> float:
    """Share of the image's columns with at least 2% of their pixels filled."""
    return float(((image > 0).mean(axis=0) >= 0.02).mean())


def outside_fov_share(xyz: np.ndarray, sensor: SensorPreset, margin_deg: float = FOV_MARGIN_DEG) -> float:
    """Share of the points within ``sensor``'s range (``(N, 3)``, beyond 0.5 m) that lie more than ``margin_deg``
    outside its field of view: its elevations, and its azimuths where it has a limited one; 0 for no point."""
    xyz = np.asarray(xyz[:, :3], dtype=np.float32)
    r2 = np.einsum("ij,ij->i", xyz, xyz)
    in_range = (r2 > max(sensor.min_range_m, 0.5) ** 2) & (r2 < sensor.max_range_m**2)
    if not in_range.any():
        return 0.0
    # elevation outside [fov_down - margin, fov_up + margin]  <=>  z / r outside [sin(lo), sin(hi)]
    z, r = xyz[in_range, 2], np.sqrt(r2[in_range])
    lo = math.sin(math.radians(max(sensor.fov_down_deg - margin_deg, -90.0)))
    hi = math.sin(math.radians(min(sensor.fov_up_deg + margin_deg, 90.0)))
    out = (z > hi * r) | (z < lo * r)
    if not sensor.full_circle and sensor.azimuth_span_deg + 2 * margin_deg < 360.0:
        az = np.degrees(np.arctan2(xyz[in_range, 1], xyz[in_range, 0]))
        out |= (az > sensor.azimuth_max_deg + margin_deg) | (az < sensor.azimuth_min_deg - margin_deg)
    return float(out.mean())


def scan_fit(points: np.ndarray, sensor: SensorPreset, image: np.ndarray | None = None) -> ScanFit:
    """How ``points`` fit ``sensor``: the outside share (on every :func:`stats_step`-th point), the image shares
    on ``image``, the points' range image in ``sensor`` (projected here when not given)."""
    if image is None:
        from oreos.sensors.projection import project

        image = project(points, sensor)
    pts = np.asarray(points)
    return ScanFit(outside_fov_share(pts[::stats_step(len(pts))], sensor), row_share(image), col_share(image),
                   image_fill(image))


def _view(sensor: SensorPreset) -> str:
    if sensor.full_circle:
        return f"the vertical field of view {sensor.fov_down_deg:g}..{sensor.fov_up_deg:g} deg"
    return (f"the field of view {sensor.azimuth_min_deg:g}..{sensor.azimuth_max_deg:g} deg in azimuth, "
            f"{sensor.fov_down_deg:g}..{sensor.fov_up_deg:g} deg in elevation")


def misfit(fit: ScanFit, sensor: SensorPreset, limits: FitLimits = FitLimits(), reference: ScanFit | None = None,
           checks: tuple[str, ...] = CHECKS) -> tuple[str, str]:
    """``(check, reason)`` of the first of ``checks`` that ``fit`` fails (see the module docstring), ``("", "")``
    when it fits. ``reference``: how a map's own scans fit ``sensor`` (their medians); the ``fill`` check needs it."""
    ref = reference
    if "outside" in checks:
        extra = ref.outside_fov if ref is not None and ref.outside_fov > OWN_OUTSIDE_SHARE else 0.0
        allowed = limits.max_outside_fov + extra
        if fit.outside_fov > allowed:
            of_map = f"; the map's own scans have {100 * extra:.0f}%" if extra > 0 else ""
            return "outside", (f"{100 * fit.outside_fov:.0f}% of its points lie outside {_view(sensor)}, more than the "
                               f"{100 * allowed:.0f}% allowed{of_map} (a scan of another LiDAR?)")
    for check, share, limit, own, count, what in (
            ("rows", fit.row_share, limits.min_row_share, ref.row_share if ref else 1.0, sensor.rows, "image rows"),
            ("columns", fit.col_share, limits.min_col_share, ref.col_share if ref else 1.0, sensor.cols,
             "image columns")):
        if check not in checks:
            continue
        need = limit * (own if own < OWN_SHARE else 1.0)
        if share < need:
            return check, (f"it fills only {round(share * count)} of the {count} {what}, fewer than the "
                           f"{math.ceil(need * count - 1e-9)} required (a scan of another LiDAR?)")
    if "fill" in checks and ref is not None and ref.fill > 0 and fit.fill < limits.min_fill_ratio * ref.fill:
        return "fill", (f"it fills {100 * fit.fill:.0f}% of the image pixels, fewer than the "
                        f"{100 * limits.min_fill_ratio * ref.fill:.0f}% required ({limits.min_fill_ratio:g} of the "
                        f"{100 * ref.fill:.0f}% the map's scans fill; a scan of another LiDAR?)")
    return "", ""


def does_not_fit(points: np.ndarray, sensor: SensorPreset, limits: FitLimits = FitLimits(),
                 image: np.ndarray | None = None) -> tuple[str, str]:
    """:func:`misfit` of ``points`` against ``sensor`` with no reference (``project``, ``sensor detect``)."""
    return misfit(scan_fit(points, sensor, image), sensor, limits)
