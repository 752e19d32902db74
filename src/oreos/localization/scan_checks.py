"""Is a query scan usable in a map? Checks before (:func:`check_scan`) and after projection (:func:`check_image_fit`).

Each refusal names the check that failed with its own numbers (the scan's and
the threshold), and a status: ``bad_scan`` (empty, tiny, all NaN) or
``other_sensor``: the scan does not fit the map's sensor, the user's LiDAR the
map was built with, decided by :func:`oreos.sensors.fit.misfit`, the function
``oreos project`` and ``oreos sensor detect`` judge a scan with too (its field
of view before projection, the image's rows, columns and fill after, in the
map's sensor's own image). The map's record of how its own scans fit
(:func:`oreos.map.describe.reference_fit`) relaxes a check only where those
scans miss it too (old maps of another LiDAR in the HDL-64E projection).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from oreos.errors import LocalizationError
from oreos.sensors.fit import (
    FitLimits,
    ScanFit,
    col_share,
    image_fill,
    misfit,
    outside_fov_share,
    row_share,
    stats_step,
)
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


def limits_of(config: LocalizerConfig) -> FitLimits:
    """The thresholds of the sensor checks in ``config``."""
    return FitLimits(config.max_outside_fov, config.min_row_share, config.min_col_share,
                     config.min_fill_ratio)


def check_scan(points: np.ndarray, sensor: SensorPreset, config: LocalizerConfig,
               map_outside_fov: float = 0.0) -> CheckedScan:
    """Clean a query scan: drop non-finite rows; refuse an empty, tiny or all-NaN scan
    (``bad_scan``) and one whose points lie far outside ``sensor``'s field of view
    (``other_sensor``): more than ``config.max_outside_fov``, plus the share of the map's
    own scans (``map_outside_fov``, its build record) where they miss it too (a map of
    OS1-64 scans seen through an HDL-64E projection has about a third of their points outside).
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
    step = stats_step(len(pts))  # every 4th point of a large scan, as sensors.fit counts them
    xyz = np.ascontiguousarray(pts[::step, :3], dtype=np.float32)
    r2 = np.einsum("ij,ij->i", xyz, xyz)
    n_valid = int(((r2 > max(sensor.min_range_m, 0.5) ** 2) & (r2 < sensor.max_range_m**2)).sum()) * step
    if n_valid < config.min_points:
        return CheckedScan(None, "bad_scan", (f"tiny scan: {n_valid} points within {sensor.max_range_m:g} m, "
                                              f"fewer than the minimum of {config.min_points}"), notes)
    fit = ScanFit(outside_fov_share(xyz, sensor), 1.0, 1.0, 1.0)
    _, why = misfit(fit, sensor, limits_of(config), ScanFit(map_outside_fov, 1.0, 1.0, 0.0), checks=("outside",))
    if why:
        return CheckedScan(None, "other_sensor", f"{HEAD.format(sensor.name)}{why}", notes)
    return CheckedScan(pts if pts.dtype == np.float32 else pts.astype(np.float32), notes=notes)


HEAD = "scan does not fit the map's sensor {!r}: "
"""How a refusal of :func:`check_scan` and :func:`check_image_fit` starts (then :func:`oreos.sensors.fit.misfit`'s
reason)."""


def check_image_fit(image: np.ndarray, sensor: SensorPreset, map_fill: float, config: LocalizerConfig,
                    map_row_share: float = 1.0, map_col_share: float = 1.0) -> str:
    """Why the query's range ``image`` in the map's sensor does not fit it (``""`` if it does).

    Three checks, each named with its own numbers: the image rows filled (at
    least ``min_row_share``; of ``map_row_share`` where the map's scans fill
    fewer than 90 %, 22 of 64 for HDL-32E scans in an HDL-64E image), the
    columns likewise, then the pixels filled (at least ``min_fill_ratio`` of
    ``map_fill``, the map scans' median).
    """
    fit = ScanFit(0.0, row_share(image), col_share(image), image_fill(image))
    reference = ScanFit(0.0, map_row_share, map_col_share, map_fill)
    _, why = misfit(fit, sensor, limits_of(config), reference, checks=("rows", "columns", "fill"))
    return f"{HEAD.format(sensor.name)}{why}" if why else ""
