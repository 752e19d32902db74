"""Is a query scan usable in a map? Checks before (:func:`check_scan`) and after projection (:func:`check_image_fit`).

Each refusal names the check that failed with its own numbers (the scan's and
the threshold), and a status: ``bad_scan`` (empty, tiny, all NaN) or
``other_sensor`` (the scan's vertical structure does not fit the map's sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from oreos.errors import LocalizationError
from oreos.map.describe import image_fill, outside_fov_share, row_share
from oreos.sensors.presets import SensorPreset

if TYPE_CHECKING:
    from oreos.localization.config import LocalizerConfig


@dataclass
class CheckedScan:
    """A query scan after :func:`check_scan`: its usable points, or the status and reason of its refusal."""

    points: np.ndarray | None
    status: str = "ok"
    """``ok``, ``bad_scan`` or ``other_sensor`` (see :mod:`oreos.localization.result`)."""
    reason: str = ""
    notes: list[str] = field(default_factory=list)


def check_scan(points: np.ndarray, sensor: SensorPreset, config: LocalizerConfig,
               map_outside_fov: float = 0.0) -> CheckedScan:
    """Clean a query scan: drop non-finite rows; refuse an empty, tiny or all-NaN scan
    (``bad_scan``) and one whose points lie far outside ``sensor``'s vertical field of
    view (``other_sensor``): more than ``config.max_outside_fov`` beyond the share of the
    map's own scans (``map_outside_fov``, its build record: a map of OS1-64 scans seen
    through the model's HDL-64E projection has about a third of their points outside it).
    The image checks come after projection (:func:`check_image_fit`).
    """
    notes: list[str] = []
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise LocalizationError(f"a scan must be an (N, 3) or (N, 4) array of points, got shape {pts.shape}")
    if len(pts) == 0:
        return CheckedScan(None, "bad_scan", "empty scan: no points", notes)
    # a NaN or inf coordinate makes the row sum non-finite (0.16 ms for 125k points, against 2.2 ms for
    # isfinite(...).all(axis=1)); the sum also overflows for finite points near float32 max, so the rows it
    # flags are checked coordinate by coordinate
    finite = np.isfinite(pts[:, 0] + pts[:, 1] + pts[:, 2])
    if not finite.all():
        flagged = np.flatnonzero(~finite)
        finite[flagged] = np.isfinite(pts[flagged, :3]).all(axis=1)
    n_bad = len(pts) - int(np.count_nonzero(finite))
    if n_bad:
        if n_bad == len(pts):
            return CheckedScan(None, "bad_scan", f"no valid points: all {len(pts)} points are NaN or inf", notes)
        notes.append(f"dropped {n_bad} of {len(pts)} points with NaN or inf coordinates")
        pts = pts[finite]
    # the statistics are computed on every 4th point: exact enough, 4x cheaper
    step = 4 if len(pts) >= 40 * config.min_points else 1
    xyz = np.ascontiguousarray(pts[::step, :3], dtype=np.float32)
    r2 = np.einsum("ij,ij->i", xyz, xyz)
    n_valid = int(((r2 > max(sensor.min_range_m, 0.5) ** 2) & (r2 < sensor.max_range_m**2)).sum()) * step
    if n_valid < config.min_points:
        return CheckedScan(None, "bad_scan", (f"tiny scan: {n_valid} points within {sensor.max_range_m:g} m, "
                                              f"fewer than the minimum of {config.min_points}"), notes)
    outside = outside_fov_share(xyz, sensor)
    allowed = config.max_outside_fov + map_outside_fov
    if outside > allowed:
        of_map = f"; the map's own scans have {100 * map_outside_fov:.0f}%" if map_outside_fov > 0 else ""
        return CheckedScan(None, "other_sensor", (
            f"scan does not fit the map's sensor {sensor.name!r}: {100 * outside:.0f}% of its points lie "
            f"outside the vertical field of view {sensor.fov_down_deg:g}..{sensor.fov_up_deg:g} deg, more than "
            f"the {100 * allowed:.0f}% allowed{of_map} (a scan of another LiDAR?)"), notes)
    return CheckedScan(pts if pts.dtype == np.float32 else pts.astype(np.float32), notes=notes)


def check_image_fit(image: np.ndarray, sensor: SensorPreset, map_fill: float, config: LocalizerConfig,
                    map_row_share: float = 1.0) -> str:
    """Why the projected query ``image`` does not fit the map's sensor (``""`` if it does).

    Two checks, each named with its own numbers: the image rows filled (at
    least ``min_row_share`` of ``map_row_share``, the rows the map's scans fill:
    all of them for the sensor's own scans, 22 of 64 for an HDL-32E seen through
    an HDL-64E's projection), then the pixels filled (at least
    ``min_fill_ratio`` of ``map_fill``, the map scans' median).
    """
    head = f"scan does not fit the map's sensor {sensor.name!r}: "
    share = row_share(image)
    need = config.min_row_share * map_row_share
    if share < need:
        return (f"{head}it fills only {round(share * sensor.rows)} of the {sensor.rows} image rows, fewer than the "
                f"{math.ceil(need * sensor.rows)} required (a scan of another LiDAR?)")
    fill = image_fill(image)
    if fill < config.min_fill_ratio * map_fill:
        return (f"{head}it fills {100 * fill:.0f}% of the image pixels, fewer than the "
                f"{100 * config.min_fill_ratio * map_fill:.0f}% required ({config.min_fill_ratio:g} of the "
                f"{100 * map_fill:.0f}% the map's scans fill; a scan of another LiDAR?)")
    return ""
