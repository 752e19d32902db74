"""The dataset interface: an indexed sequence of scans with poses and times."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def visible(paths: Iterable[Path]) -> list[Path]:
    """``paths`` sorted, without hidden names (``.NAME``): the temp folders of a stopped run, OS and editor files."""
    return sorted(p for p in paths if not p.name.startswith("."))


def frame_number(name: str) -> int | None:
    """The frame number of a scan file's stem (``000042`` -> 42): ASCII digits only, else None
    (``-1``, ``+3``, ``1_000``, ``²`` or `` 7`` name no frame)."""
    return int(name) if name.isascii() and name.isdigit() else None


def sequence_folders(root: Path) -> list[Path]:
    """The session folders in the ``sequences/`` folder of a KITTI-layout root, hidden ones left out."""
    return [p for p in visible((root / "sequences").iterdir()) if p.is_dir()]


@dataclass
class Frame:
    """One scan of a dataset."""

    index: int
    """Position in the dataset, 0 .. len-1."""
    frame_id: int
    """The frame's number in its sequence (from the file name)."""
    path: Path
    points: np.ndarray
    """(N, 4) float32 x y z intensity, metres, sensor frame."""
    pose: np.ndarray | None
    """4x4 float64 T_world_sensor, or None if the dataset has no poses."""
    time_s: float | None


class ScanDataset(ABC):
    """A sequence of scans. Subclasses fill ``paths``, ``frame_ids``, ``poses``, ``times_s``.

    ``poses`` is ``(N, 4, 4)`` float64 in the sensor (LiDAR) frame of the
    dataset's world, z up, so that yaw is the rotation about z; ``None`` when
    the dataset has no ground truth. ``times_s`` is ``(N,)`` float64 seconds.
    """

    name: str
    sensor: str | None
    paths: list[Path]
    frame_ids: list[int]
    poses: np.ndarray | None
    times_s: np.ndarray | None

    def __len__(self) -> int:
        return len(self.paths)

    @abstractmethod
    def read_points(self, index: int) -> np.ndarray:
        """The (N, 4) float32 points of the scan at position ``index``."""

    def __getitem__(self, index: int) -> Frame:
        if not -len(self) <= index < len(self):
            raise IndexError(f"frame index {index} out of range for {len(self)} frames")
        index %= len(self)
        return Frame(
            index=index,
            frame_id=self.frame_ids[index],
            path=self.paths[index],
            points=self.read_points(index),
            pose=None if self.poses is None else self.poses[index],
            time_s=None if self.times_s is None else float(self.times_s[index]),
        )

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def positions_xy(self) -> np.ndarray:
        """(N, 2) planar positions in metres (requires poses)."""
        from oreos.errors import DatasetError

        if self.poses is None:
            raise DatasetError(f"dataset {self.name!r} has no poses")
        return self.poses[:, :2, 3].copy()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, frames={len(self)}, sensor={self.sensor!r})"
