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


def write_kitti_layout(root: Path, sessions: list[WorldDataset]) -> list[Path]:
    """Write sessions as ``root/sequences/NN`` (velodyne, calib with identity Tr, times) + ``root/poses/NN.txt``."""
    from oreos.datasets.kitti import write_kitti_poses_text
    from oreos.io.writers import write_kitti_bin

    out = []
    (root / "poses").mkdir(parents=True, exist_ok=True)
    for s, ds in enumerate(sessions):
        seq = root / "sequences" / f"{s:02d}"
        (seq / "velodyne").mkdir(parents=True, exist_ok=True)
        for i in range(len(ds)):
            write_kitti_bin(seq / "velodyne" / f"{i:06d}.bin", ds.read_points(i))
        eye = np.eye(4)
        (seq / "calib.txt").write_text("Tr: " + " ".join(f"{v:.6e}" for v in eye[:3].ravel()) + "\n")
        (seq / "times.txt").write_text("".join(f"{t:.6e}\n" for t in ds.times_s))
        (root / "poses" / f"{s:02d}.txt").write_text(write_kitti_poses_text(ds.poses, eye))
        out.append(seq)
    return out
