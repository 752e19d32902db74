"""A scan's points as registration uses them: finite and in range, voxel-downsampled, ground marked.

:func:`downsample` is also how a map stores its clouds (:mod:`oreos.map.place_map`).
"""

from __future__ import annotations

import numpy as np
import small_gicp

from oreos.errors import ConfigError


def _finite_xyz(points: np.ndarray, max_range_m: float) -> np.ndarray:
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ConfigError(f"points must be an (N, 3) or (N, 4) array, got shape {pts.shape}")
    # one contiguous float64 copy first: arithmetic on a strided (N, 4) view is several times slower
    xyz = np.ascontiguousarray(pts[:, :3], dtype=np.float64)
    r2 = np.einsum("ij,ij->i", xyz, xyz)
    ok = r2 < max_range_m * max_range_m  # False for NaN and inf as well
    return xyz if ok.all() else xyz[ok]


def downsample(points: np.ndarray, voxel_m: float, *, max_range_m: float = 80.0, num_threads: int = 1) -> np.ndarray:
    """Voxel-grid downsampling (centroid per voxel) of a scan's xyz: (N, 3) float32.

    Non-finite points and points beyond ``max_range_m`` are dropped first.
    Single-threaded by default so that the result is deterministic.
    """
    xyz = _finite_xyz(points, max_range_m)
    if len(xyz) == 0:
        return np.zeros((0, 3), np.float32)
    cloud = small_gicp.voxelgrid_sampling(xyz, voxel_m, num_threads=num_threads)
    return np.ascontiguousarray(cloud.points()[:, :3], dtype=np.float32)


def ground_mask(points: np.ndarray, clearance_m: float = 0.3) -> np.ndarray:
    """Boolean mask of ground points of a scan in its sensor frame (z up).

    The ground height is the densest 0.1 m slice of z among points within
    30 m horizontally and below the sensor; points less than ``clearance_m``
    above it are ground. Returns all False when no slice stands out.
    """
    z = points[:, 2]
    near = (np.einsum("ij,ij->i", points[:, :2], points[:, :2]) < 900.0) & (z < 0.0) & (z > -4.0)
    if near.sum() < 20:
        return np.zeros(len(points), bool)
    hist, edges = np.histogram(z[near], bins=40, range=(-4.0, 0.0))
    j = int(hist.argmax())
    if hist[j] < 0.05 * near.sum():
        return np.zeros(len(points), bool)
    ground_z = 0.5 * (edges[j] + edges[j + 1])
    return z < ground_z + 0.05 + clearance_m
