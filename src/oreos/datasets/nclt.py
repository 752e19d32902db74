"""NCLT (University of Michigan North Campus Long-Term): one session folder.

Layout: ``<session>/velodyne_sync/<utime>.bin`` and a ground-truth csv
``groundtruth_<session>.csv`` (``utime, x, y, z, roll, pitch, yaw``, radians)
inside the session folder or beside it. Each scan gets the ground-truth row
nearest in time (scans farther than ``max_dt_s`` from any row are dropped).

NCLT's ground truth and body frame are z-down, while its ``velodyne_sync``
points are stored z-up (the HDL-32E's beam pattern shows it; see
:mod:`oreos.io.readers`), i.e. turned 180 deg about x from the z-down
velodyne frame of the calibration. oreos is z-up everywhere, so poses are
turned the same way: ``T = F (T_w_body @ T_body_velo) F`` with
``F = diag(1, -1, -1, 1)`` and NCLT's published body-to-velodyne calibration.
(The shared real data has no NCLT ground truth, so this pose convention is
checked only on synthetic rows, not against a real revisit.)
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from oreos.datasets.base import ScanDataset, frame_number, visible
from oreos.errors import DatasetError
from oreos.io.readers import DEFAULT_MIN_POINTS, read_scan
from oreos.io.text import read_text_lines

log = logging.getLogger(__name__)

# NCLT's x_body_velo: x, y, z [m], roll, pitch, yaw [deg] of the velodyne in the body frame.
BODY_TO_VELO = (0.002, -0.004, -0.957, 0.807, 0.166, -90.703)
_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def euler_pose(x: float, y: float, z: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    """4x4 from translation and roll/pitch/yaw in radians (R = Rz Ry Rx)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    T[:3, 3] = [x, y, z]
    return T


def read_nclt_groundtruth(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(utime_us (M,), T_w_body (M, 4, 4)) from an NCLT ground-truth csv; NaN rows dropped."""
    path = Path(path)
    lines = read_text_lines(path, DatasetError, "ground-truth file")
    try:
        table = np.loadtxt(lines, delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f"{path}: cannot read NCLT ground truth ({exc})") from None
    if table.shape[1] < 7:
        raise DatasetError(f"{path}: expected 7 columns (utime, x, y, z, roll, pitch, yaw), got {table.shape[1]}")
    table = table[np.isfinite(table[:, :7]).all(axis=1)]
    if not len(table):
        raise DatasetError(f"{path}: no valid ground-truth rows")
    poses = np.stack([euler_pose(*row[1:7]) for row in table])
    return table[:, 0], poses


class NcltSession(ScanDataset):
    """One NCLT session (real, or simulated in the same layout)."""

    def __init__(self, path: str | Path, *, groundtruth: str | Path | None = None, sensor: str | None = "hdl32",
                 max_dt_s: float = 0.1, min_points: int = DEFAULT_MIN_POINTS) -> None:
        path = Path(path)
        velo = path / "velodyne_sync"
        if not velo.is_dir():
            raise DatasetError(f"{path}: not an NCLT session folder (no velodyne_sync/ inside)")
        files = visible(velo.glob("*.bin"))
        if not files:
            raise DatasetError(f"{velo}: holds no .bin scans")
        numbers = [frame_number(f.stem) for f in files]
        bad = next((f for f, n in zip(files, numbers) if n is None or n >= 2**63), None)
        if bad is not None:
            raise DatasetError(f"{bad}: scan names must be microsecond timestamps like 1326652795280148.bin")
        utimes = np.array(numbers, dtype=np.int64)
        order = np.argsort(utimes)
        files = [files[i] for i in order]
        utimes = utimes[order]
        self.root = path
        self.name = f"nclt-{path.name}"
        self.sensor = sensor
        self.min_points = min_points
        gt = Path(groundtruth) if groundtruth else self._find_groundtruth(path)
        self.poses = None
        keep = np.ones(len(files), dtype=bool)
        if gt is not None:
            gt_us, T_w_body = read_nclt_groundtruth(gt)
            j = np.clip(np.searchsorted(gt_us, utimes), 1, len(gt_us) - 1)
            j = np.where(np.abs(gt_us[j - 1] - utimes) < np.abs(gt_us[j] - utimes), j - 1, j)
            dt_s = np.abs(gt_us[j] - utimes) / 1e6
            keep = dt_s <= max_dt_s
            if not keep.all():
                log.warning("%s: %d scans have no ground truth within %.2f s and are left out", path, int((~keep).sum()), max_dt_s)
            if not keep.any():
                raise DatasetError(f"{gt}: no ground-truth row within {max_dt_s} s of any scan in {velo}")
            T_body_velo = euler_pose(*BODY_TO_VELO[:3], *np.radians(BODY_TO_VELO[3:]))
            T = T_w_body[j[keep]] @ T_body_velo
            self.poses = _FLIP @ T @ _FLIP
        self.paths = [f for f, k in zip(files, keep) if k]
        self.frame_ids = [int(u) for u, k in zip(utimes, keep) if k]
        self.times_s = utimes[keep].astype(np.float64) / 1e6

    @staticmethod
    def _find_groundtruth(path: Path) -> Path | None:
        for cand in (path / f"groundtruth_{path.name}.csv", path.parent / f"groundtruth_{path.name}.csv",
                     *sorted(path.glob("groundtruth*.csv"))):
            if cand.is_file():
                return cand
        return None

    def read_points(self, index: int) -> np.ndarray:
        return read_scan(self.paths[index], fmt="nclt", min_points=self.min_points)
