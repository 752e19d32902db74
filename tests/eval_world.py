"""A tiny synthetic world for the evaluation tests: boxes and ground, scans cut out around poses."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.geometry import invert, se2_to_matrix, transform_points


def box_world(seed: int = 0, n_boxes: int = 80, extent_m: float = 120.0) -> np.ndarray:
    """(N, 4) world points: the faces of random upright boxes plus a noisy ground plane."""
    g = np.random.default_rng(seed)
    parts = []
    for _ in range(n_boxes):
        c = g.uniform(-extent_m / 2, extent_m / 2, 2)
        sx, sy = g.uniform(1.0, 6.0, 2)
        h = g.uniform(1.0, 10.0)
        n = 600
        u = g.uniform(-1, 1, n)
        face = g.integers(0, 4, n)
        x = np.where(face < 2, u * sx, np.where(face == 2, -sx, sx))
        y = np.where(face < 2, np.where(face == 0, -sy, sy), u * sy)
        parts.append(np.c_[c[0] + x, c[1] + y, g.uniform(0.0, h, n)])
    ground = np.c_[g.uniform(-extent_m / 2 - 40, extent_m / 2 + 40, (30000, 2)), g.normal(0.0, 0.02, 30000)]
    pts = np.vstack(parts + [ground])
    return np.c_[pts, np.zeros(len(pts))].astype(np.float32)


def scan_at(world: np.ndarray, T_world_sensor: np.ndarray, mount_m: float = 1.73, max_range_m: float = 45.0) -> np.ndarray:
    """The world points within range of a sensor at ``T_world_sensor`` (z = mount height), in its frame."""
    T = T_world_sensor.copy()
    T[2, 3] = mount_m
    local = transform_points(world, invert(T))
    r = np.linalg.norm(local[:, :2], axis=1)
    return local[(r < max_range_m) & (r > 2.0)]


class WorldDataset(ScanDataset):
    """A sequence of scans of :func:`box_world` at given planar poses, 1 s apart."""

    def __init__(self, world: np.ndarray, xy_yaw: np.ndarray, name: str = "synthetic", t0_s: float = 0.0) -> None:
        self.world = world
        self.name = name
        self.sensor = "hdl64"
        self.poses = np.stack([se2_to_matrix(x, y, yaw) for x, y, yaw in xy_yaw])
        self.paths = [Path(f"{name}/{i:06d}.bin") for i in range(len(xy_yaw))]
        self.frame_ids = list(range(len(xy_yaw)))
        self.times_s = t0_s + np.arange(len(xy_yaw), dtype=np.float64)

    def read_points(self, index: int) -> np.ndarray:
        return scan_at(self.world, self.poses[index])
