"""Spherical projection of a scan to a range image.

Convention (fixed, relied on everywhere):

* Row ``v = floor((1 - (elevation + |fov_down|) / fov) * rows)``: row 0 is the
  top of the field of view.
* Column ``u = floor(0.5 * (1 - atan2(y, x) / pi) * cols)``: column 0 looks
  backwards (azimuth +180 deg) and the column index grows as the azimuth
  *decreases*, i.e. clockwise seen from above. The sensor's forward axis
  (+x) lands on column ``cols / 2``.
* Both indices are clipped into the image; points with range outside
  ``(min_range_m, max_range_m)`` are dropped; the nearest point of a pixel wins.
* Empty pixels hold :data:`EMPTY` (-1.0) in the range and intensity channels.

This is PRBonn/OverlapNet's convention, and with it a yaw rotation of the scan
is exactly a circular roll of the columns: rotating the points by
``+k * 360 / cols`` degrees about z (counter-clockwise) gives the image rolled
by ``-k`` columns, ``np.roll(image, -k, axis=-1)``. See :func:`yaw_to_shift`.

Yaw convention for a pair of scans: the yaw difference ``delta`` of a query
relative to a map scan is the yaw of the query's pose in the map scan's frame
(``p_map = Rz(delta) p_query``). Then ``query_image == roll(map_image,
delta / deg_per_col)`` for a pure rotation.
"""

from __future__ import annotations

import math

import numpy as np

from oreos.errors import SensorError
from oreos.sensors.presets import SensorPreset
from oreos.sensors.lookup import get_sensor

EMPTY: float = -1.0
"""Fill value of pixels no point fell into."""


def _pixel_coordinates(
    points: np.ndarray, sensor: SensorPreset
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (flat pixel index, range_m, kept_mask); index and range only of kept points."""
    xyz = np.ascontiguousarray(points[:, :3].T)  # contiguous x, y, z rows are faster
    x, y, z = xyz[0], xyz[1], xyz[2]
    range_m = np.sqrt(x * x + y * y + z * z)
    keep = (range_m > sensor.min_range_m) & (range_m < sensor.max_range_m)
    fov_up = sensor.fov_up_deg / 180.0 * math.pi
    fov_down = sensor.fov_down_deg / 180.0 * math.pi
    fov = abs(fov_down) + abs(fov_up)
    # Same order of float32 operations as OverlapNet, so that the `overlapnet`
    # preset reproduces its images bit for bit.
    with np.errstate(invalid="ignore", divide="ignore"):
        azimuth = -np.arctan2(y, x)
        elevation = np.arcsin(z / range_m)
        col = np.floor(0.5 * (azimuth / math.pi + 1.0) * sensor.cols)
        row = np.floor((1.0 - (elevation + abs(fov_down)) / fov) * sensor.rows)
    all_kept = bool(keep.all())
    if not all_kept:
        col, row, range_m = col[keep], row[keep], range_m[keep]
    np.clip(col, 0, sensor.cols - 1, out=col)
    np.clip(row, 0, sensor.rows - 1, out=row)
    # the flat index in integers: in float32, row * cols + col is rounded above 2**24 pixels (a sensor file
    # may have 2048 x 16384), which put points in a neighbouring pixel or past the image's end
    flat = row.astype(np.int64) * sensor.cols + col.astype(np.int64)
    return flat, range_m, keep


def project(
    points: np.ndarray,
    sensor: SensorPreset | str,
    *,
    with_intensity: bool = False,
) -> np.ndarray:
    """Project an ``(N, >=3)`` scan to a range image.

    Returns a ``(rows, cols)`` float32 image of ranges in metres, or with
    ``with_intensity`` a ``(2, rows, cols)`` stack of range and intensity (the
    intensity of the nearest point of each pixel; requires a 4th column).
    Empty pixels hold :data:`EMPTY`.
    """
    sensor = get_sensor(sensor)
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise SensorError(f"points must be an (N, 3) or (N, 4) array, got shape {pts.shape}")
    if with_intensity and pts.shape[1] < 4:
        raise SensorError("with_intensity needs an (N, 4) array with intensity in column 3")
    if pts.dtype != np.float32:
        pts = pts.astype(np.float32)
    n_pix = sensor.rows * sensor.cols
    flat, range_m, keep = _pixel_coordinates(pts, sensor)
    best = np.full(n_pix, np.inf, dtype=np.float32)
    np.minimum.at(best, flat, range_m)
    best[best == np.inf] = EMPTY
    image = best.reshape(sensor.rows, sensor.cols)
    if not with_intensity:
        return image
    intensity = np.full(n_pix, EMPTY, dtype=np.float32)
    winner = range_m == best[flat]  # (an empty pixel, EMPTY, never equals a range > 0)
    intensity[flat[winner]] = pts[keep, 3][winner] if not keep.all() else pts[:, 3][winner]
    return np.stack([image, intensity.reshape(sensor.rows, sensor.cols)])


def yaw_to_shift(yaw_deg: float, cols: int) -> float:
    """Columns an image moves when its scan is rotated by ``yaw_deg`` about z.

    Positive yaw (counter-clockwise) moves the image to lower column indices:
    the rotated scan's image is ``np.roll(image, round(yaw_to_shift(...)))``.
    """
    return -yaw_deg * cols / 360.0


def shift_to_yaw(shift_cols: float, cols: int) -> float:
    """Inverse of :func:`yaw_to_shift`: the yaw in degrees of a column shift."""
    return -shift_cols * 360.0 / cols


def rotate_image(image: np.ndarray, yaw_deg: float) -> tuple[np.ndarray, float]:
    """Roll an image's columns as if its scan were rotated by about ``yaw_deg``.

    The roll is a whole number of columns; returns the rolled image and the
    yaw in degrees that it realises exactly.
    """
    cols = image.shape[-1]
    k = int(round(yaw_to_shift(yaw_deg, cols)))
    return np.roll(image, k, axis=-1), shift_to_yaw(k, cols)


def normalize_range(image: np.ndarray, max_range_m: float) -> np.ndarray:
    """Range image to network input in [0, 1]: metres / max range, empty -> 0.

    Goes through the paper's 16-bit conversion so that cached uint16 images
    (:func:`to_uint16`) and live projection give identical inputs.
    """
    return from_uint16(to_uint16(image, max_range_m))


def to_uint16(image: np.ndarray, max_range_m: float) -> np.ndarray:
    """Quantise a range image to uint16 (0 = empty, 65535 = max range)."""
    scaled = np.where(image > 0, image / max_range_m, 0.0)
    return np.round(np.clip(scaled, 0.0, 1.0) * 65535.0).astype(np.uint16)


def from_uint16(image_u16: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_uint16` into normalised float32 in [0, 1]."""
    return (image_u16.astype(np.float32) / np.float32(65535.0)).astype(np.float32)
