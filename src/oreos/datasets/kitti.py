"""KITTI odometry: ``sequences/NN`` with ``velodyne/``, ``calib.txt``, ``times.txt``
and ground truth at ``../../poses/NN.txt``.

KITTI's poses ``P_i`` are of the left camera (cam0) in the frame of frame 0's
camera. We use the LiDAR frame throughout: ``T_i = Tr^-1 P_i Tr`` with ``Tr``
the velodyne-to-cam0 calibration, so z is up and yaw is about z. Frames are
indexed by file name: a folder may hold only some frames of a sequence.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from oreos.datasets.base import ScanDataset, frame_number, visible
from oreos.errors import DatasetError
from oreos.geometry import check_pose, invert
from oreos.io.readers import DEFAULT_MIN_POINTS, read_scan
from oreos.io.text import read_text_lines


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """A KITTI poses file (one 3x4 row-major matrix a line) as (N, 4, 4) float64; every pose a rigid transform."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such poses file")
    rows = []
    for lineno, line in enumerate(read_text_lines(path, DatasetError, "poses file"), start=1):
        if not line.strip():
            continue
        try:
            vals = [float(v) for v in line.split()]
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: poses line is not numeric") from None
        if len(vals) != 12:
            raise DatasetError(f"{path}:{lineno}: expected 12 numbers (a 3x4 matrix), got {len(vals)}")
        check_pose(np.reshape(vals, (3, 4)), f"{path}:{lineno}", DatasetError)
        rows.append(vals)
    if not rows:
        raise DatasetError(f"{path}: the poses file is empty")
    P = np.tile(np.eye(4), (len(rows), 1, 1))
    P[:, :3, :] = np.asarray(rows, dtype=np.float64).reshape(-1, 3, 4)
    return P


def read_calib_tr(path: str | Path) -> np.ndarray:
    """The ``Tr:`` (velodyne -> cam0) line of a KITTI ``calib.txt`` as a 4x4 (a rigid transform)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such calibration file")
    for lineno, line in enumerate(read_text_lines(path, DatasetError, "calibration file"), start=1):
        if line.startswith("Tr:"):
            try:
                vals = [float(v) for v in line[3:].split()]
            except ValueError:
                raise DatasetError(f"{path}:{lineno}: the Tr: line is not numeric") from None
            if len(vals) != 12:
                raise DatasetError(f"{path}:{lineno}: the Tr: line needs 12 numbers, has {len(vals)}")
            T = np.eye(4)
            T[:3, :] = np.asarray(vals).reshape(3, 4)
            check_pose(T, f"{path}:{lineno}: Tr", DatasetError)
            return T
    raise DatasetError(f"{path}: no 'Tr:' line (velodyne -> cam0 calibration)")


def kitti_poses_in_lidar_frame(P: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """``T_i = Tr^-1 P_i Tr``: cam0 poses to LiDAR poses in frame 0's LiDAR frame."""
    return np.einsum("ij,njk,kl->nil", invert(Tr), P, Tr)


def write_kitti_poses_text(T_lidar: np.ndarray, Tr: np.ndarray) -> str:
    """Inverse of reading: LiDAR-frame poses to the text of a KITTI poses file."""
    P = np.einsum("ij,njk,kl->nil", Tr, T_lidar, invert(Tr))
    return "".join(" ".join(f"{v:.9e}" for v in p[:3, :].ravel()) + "\n" for p in P)


def read_times(path: str | Path) -> np.ndarray:
    """A KITTI ``times.txt``: one finite time in seconds a line (blank and ``#`` lines skipped), as (N,) float64."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such timestamps file")
    times = []
    for lineno, line in enumerate(read_text_lines(path, DatasetError, "timestamps file"), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.split()
        if len(parts) != 1:
            raise DatasetError(f"{path}:{lineno}: expected one time in seconds a line, got {len(parts)} values")
        try:
            t = float(parts[0])
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: {parts[0][:40]!r} is not a time in seconds") from None
        if not math.isfinite(t):
            raise DatasetError(f"{path}:{lineno}: the time is {parts[0]}, not a finite number of seconds")
        times.append(t)
    return np.asarray(times, dtype=np.float64)


class KittiSequence(ScanDataset):
    """One KITTI odometry sequence (real or simulated in KITTI layout)."""

    def __init__(self, path: str | Path, *, sensor: str | None = "hdl64", min_points: int = DEFAULT_MIN_POINTS,
                 require_poses: bool = False) -> None:
        path = Path(path)
        velodyne = path / "velodyne"
        if not velodyne.is_dir():
            raise DatasetError(f"{path}: not a KITTI sequence folder (no velodyne/ inside)")
        self.root = path
        self.name = f"kitti-{path.name}"
        self.sensor = sensor
        self.min_points = min_points
        files = visible(velodyne.glob("*.bin"))
        if not files:
            raise DatasetError(f"{velodyne}: holds no .bin scans")
        numbers = [frame_number(f.stem) for f in files]
        bad = next((f for f, n in zip(files, numbers) if n is None), None)
        if bad is not None:
            raise DatasetError(f"{bad}: scan file names must be frame numbers like 000042.bin (0 or more)")
        ids = [int(n) for n in numbers]  # type: ignore[arg-type]
        order = np.argsort(ids, kind="stable")
        self.paths = [files[i] for i in order]
        self.frame_ids = [ids[i] for i in order]
        times_file = path / "times.txt"
        self.times_s = None
        if times_file.is_file():
            times = read_times(times_file)
            if max(self.frame_ids) >= len(times):
                raise DatasetError(f"{times_file}: {len(times)} timestamps but frame {max(self.frame_ids)} exists")
            self.times_s = times[self.frame_ids]
        poses_file = path.parent.parent / "poses" / f"{path.name}.txt"
        self.poses = None
        if poses_file.is_file():
            P = read_kitti_poses(poses_file)
            if max(self.frame_ids) >= len(P):
                raise DatasetError(f"{poses_file}: {len(P)} poses but frame {max(self.frame_ids)} exists")
            Tr = read_calib_tr(path / "calib.txt") if (path / "calib.txt").is_file() else None
            if Tr is None:
                raise DatasetError(f"{path / 'calib.txt'}: missing; it is needed to convert {poses_file} to the LiDAR frame")
            self.poses = kitti_poses_in_lidar_frame(P[self.frame_ids], Tr)
        elif require_poses:
            raise DatasetError(f"{poses_file}: no ground-truth poses for sequence {path.name}")

    def read_points(self, index: int) -> np.ndarray:
        return read_scan(self.paths[index], fmt="kitti", min_points=self.min_points)
