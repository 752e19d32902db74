"""A generic folder: scans in any supported format plus an optional poses file.

Poses are read from ``poses.txt`` (or a file given), either in KITTI form
(a 3x4 row-major matrix a line, 12 numbers) or TUM form (``t x y z qx qy qz
qw``, 8 numbers), one line per scan in file-name order. Poses are taken as
given, in the scans' (z-up) frame.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from oreos.datasets.base import ScanDataset, frame_number, visible
from oreos.errors import DatasetError
from oreos.geometry import check_pose, quaternion_pose
from oreos.io.readers import DEFAULT_MIN_POINTS, read_scan
from oreos.io.text import read_text_lines

SCAN_EXTENSIONS = (".bin", ".pcd", ".ply", ".npy")


def read_poses_file(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """(poses (N, 4, 4), times_s (N,) or None) from a KITTI or TUM poses file; every pose a rigid transform
    (:func:`oreos.geometry.check_pose`), every time finite."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such poses file")
    poses, times = [], []
    fmt = None
    for lineno, line in enumerate(read_text_lines(path, DatasetError, "poses file"), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            vals = [float(v) for v in re.split(r"[,\s]+", line)]
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: poses line is not numeric") from None
        this = {12: "kitti", 8: "tum"}.get(len(vals))
        if this is None:
            raise DatasetError(f"{path}:{lineno}: {len(vals)} numbers; expected 12 (KITTI 3x4) or 8 (TUM t x y z qx qy qz qw)")
        if fmt and this != fmt:
            raise DatasetError(f"{path}:{lineno}: mixes KITTI and TUM lines")
        fmt = this
        where = f"{path}:{lineno}"
        if fmt == "kitti":
            T = np.eye(4)
            T[:3, :] = np.asarray(vals).reshape(3, 4)
            check_pose(T, where, DatasetError)
        else:
            T = quaternion_pose(*vals[1:8], where, DatasetError)
            if not math.isfinite(vals[0]):
                raise DatasetError(f"{where}: the time is {vals[0]}, not a finite number of seconds")
            times.append(vals[0])
        poses.append(T)
    if not poses:
        raise DatasetError(f"{path}: the poses file is empty")
    return np.stack(poses), (np.asarray(times) if fmt == "tum" else None)


class FolderDataset(ScanDataset):
    """Scans of one format in a folder, sorted by file name."""

    def __init__(self, path: str | Path, *, poses_file: str | Path | None = None, sensor: str | None = None,
                 min_points: int = DEFAULT_MIN_POINTS) -> None:
        path = Path(path)
        if not path.is_dir():
            raise DatasetError(f"{path}: no such folder")
        files = [f for f in visible(path.iterdir()) if f.suffix.lower() in SCAN_EXTENSIONS and f.is_file()]
        if not files:
            raise DatasetError(f"{path}: holds no scans ({', '.join(SCAN_EXTENSIONS)})")
        exts = {f.suffix.lower() for f in files}
        if len(exts) > 1:
            raise DatasetError(f"{path}: mixes scan formats {sorted(exts)}; keep one format a folder")
        self.root = path
        self.name = f"folder-{path.name}"
        self.sensor = sensor
        self.min_points = min_points
        self.paths = files
        self.frame_ids = [n if (n := frame_number(f.stem)) is not None else i for i, f in enumerate(files)]
        self.poses, self.times_s = None, None
        pf = Path(poses_file) if poses_file else path / "poses.txt"
        if pf.is_file():
            poses, times = read_poses_file(pf)
            if len(poses) != len(files):
                raise DatasetError(f"{pf}: {len(poses)} poses for {len(files)} scans in {path}; one line per scan is needed")
            self.poses, self.times_s = poses, times
        elif poses_file:
            raise DatasetError(f"{pf}: no such poses file")

    def read_points(self, index: int) -> np.ndarray:
        return read_scan(self.paths[index], min_points=self.min_points)
