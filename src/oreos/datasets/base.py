"""The dataset interface: an indexed sequence of scans with poses and times.

A frame is reached two ways: by its *position* in the dataset (``0 .. len-1``,
what ``read_points``, ``ds[i]`` and the rows of ``poses`` take) or by its
*frame number*, the number in its file name (``read_frame``, ``by_frame``): a
folder may hold only some frames of a sequence, so the two differ (KITTI 00
of ``../shared/data``: frame 95 is at position 8). Either kind out of range is
one :class:`~oreos.errors.FrameRangeError` naming the dataset, the index and
the valid range, never a bare ``IndexError``.
"""

from __future__ import annotations

import functools
import operator
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import FrameRangeError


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

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Every dataset class's ``read_points`` checks its position first (:meth:`position`)."""
        super().__init_subclass__(**kwargs)
        read = cls.__dict__.get("read_points")
        if read is not None and not getattr(read, "_position_checked", False):
            cls.read_points = _checked_position(read)  # type: ignore[method-assign]

    def __len__(self) -> int:
        return len(self.paths)

    @abstractmethod
    def read_points(self, index: int) -> np.ndarray:
        """The (N, 4) float32 points of the scan at position ``index`` (``read_frame`` takes a frame number)."""

    def read_frame(self, frame_id: int) -> np.ndarray:
        """The (N, 4) float32 points of frame number ``frame_id`` (its file name: ``000095.bin`` is 95)."""
        return self.read_points(self.position_of(frame_id))

    def by_frame(self, frame_id: int) -> Frame:
        """The :class:`Frame` of frame number ``frame_id`` (points, pose, time); ``ds[i]`` takes a position."""
        return self[self.position_of(frame_id)]

    def _where(self) -> str:
        return str(getattr(self, "root", None) or getattr(self, "name", type(self).__name__))

    def position(self, index: int) -> int:
        """``index`` as a position ``0 .. len-1`` (negative ones count from the end, as a list's);
        :class:`~oreos.errors.FrameRangeError` out of range, with the position of frame ``index`` if it is one."""
        i, n = operator.index(index), len(self)
        if -n <= i < n:
            return i % n
        valid = f"positions 0..{n - 1}" if n else "no positions"
        hint = ""
        if i in self.frame_ids:
            hint = (f"; frame {i} is at position {self.frame_ids.index(i)} "
                    f"(read_frame({i}) and by_frame({i}) take frame numbers)")
        raise FrameRangeError(f"{self._where()}: no position {i}: it has {_frames(n)}, {valid}{hint}")

    def position_of(self, frame_id: int) -> int:
        """The position of frame number ``frame_id``; :class:`~oreos.errors.FrameRangeError` if there is none."""
        f = operator.index(frame_id)
        try:
            return self.frame_ids.index(f)
        except ValueError:
            raise FrameRangeError(f"{self._where()}: no frame {f}: its {_frames(len(self))} "
                                  f"{'are' if len(self) != 1 else 'is'} {frame_ranges(self.frame_ids)}") from None

    def __getitem__(self, index: int) -> Frame:
        index = self.position(index)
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


def _checked_position(read: Callable[[Any, int], np.ndarray]) -> Callable[[Any, int], np.ndarray]:
    @functools.wraps(read)
    def read_points(self: ScanDataset, index: int) -> np.ndarray:
        return read(self, self.position(index))

    read_points._position_checked = True  # type: ignore[attr-defined]
    return read_points


def _frames(n: int) -> str:
    return f"{n} frame{'s' if n != 1 else ''}"


def frame_ranges(frame_ids: Iterable[int], most: int = 12) -> str:
    """Frame numbers as runs, ``0-5, 15, 94-95, 198-199`` (the first ``most`` runs, then how many more)."""
    ids = sorted(set(int(f) for f in frame_ids))
    runs: list[str] = []
    start = prev = None
    for f in [*ids, None]:
        if f is not None and prev is not None and f == prev + 1:
            prev = f
            continue
        if start is not None:
            runs.append(str(start) if start == prev else f"{start}-{prev}")
        start = prev = f
    more = len(runs) - most
    return ", ".join(runs[:most]) + (f" and {more} more runs" if more > 0 else "") if runs else "none"
