"""Trajectory files that ``evo_ape`` / ``evo_traj`` read as they are: KITTI (3x4) and TUM (``t x y z qx qy qz qw``).

- KITTI: one line per pose, the 12 numbers of the 3x4 ``[R | t]`` row-major,
  no time (``evo_traj kitti``; ``evo_ape kitti`` pairs lines by position).
- TUM: one line per pose, ``t x y z qx qy qz qw`` (Hamilton quaternion, ``qw``
  last and made >= 0), ``t`` in seconds to the microsecond (``evo_ape tum`` pairs by time).

Both start with ``#`` comment lines saying what a row is (evo, and oreos'
own poses reader, skip them). Files are written atomically
(:func:`oreos.storage.atomic.atomic_write_text`): a kill leaves the old file or none.
:func:`check_trajectory_out` refuses an existing file unless ``force``, a
folder, and any path that is or lies inside an input.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.storage.atomic import atomic_write_text, check_writable, is_within
from oreos.errors import ConfigError, OutputError

POSE_FORMATS: tuple[str, ...] = ("kitti", "tum")


@dataclass(frozen=True)
class StampedPose:
    """One row of a trajectory file: a 4x4 pose and its time (or index) for TUM."""

    stamp: float
    T: np.ndarray


def rotation_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a 3x3 rotation, with qw >= 0 (the nearest rotation if ``R`` is slightly off)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_quat()
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return float(x), float(y), float(z), float(w)


def _num(x: float, nd: int) -> str:
    text = f"{x:.{nd}f}"
    return "0." + "0" * nd if text == "-0." + "0" * nd else text  # no "-0.000"


def kitti_line(T: np.ndarray) -> str:
    """The 12 numbers of the 3x4 ``[R | t]``, row-major: rotation to 9 decimals, translation to 6 (a micron)."""
    T = np.asarray(T, dtype=np.float64)
    return " ".join(_num(float(T[r, c]), 6 if c == 3 else 9) for r in range(3) for c in range(4))


def tum_line(stamp: float, T: np.ndarray) -> str:
    """``t x y z qx qy qz qw``: time and position to 6 decimals (a microsecond: what float64 seconds hold of a
    Unix time), quaternion to 9."""
    T = np.asarray(T, dtype=np.float64)
    q = rotation_to_quaternion(T[:3, :3])
    return " ".join([_num(float(stamp), 6), *(_num(float(v), 6) for v in T[:3, 3]), *(_num(v, 9) for v in q)])


def format_trajectory(rows: Sequence[StampedPose], fmt: str, header: Sequence[str] = ()) -> str:
    """The text of a trajectory file: ``# `` comment lines, then one line per row."""
    if fmt not in POSE_FORMATS:
        raise ConfigError(f"--poses-format {fmt!r}: choose one of {', '.join(POSE_FORMATS)}")
    for i, row in enumerate(rows):
        if np.shape(row.T) != (4, 4) or not np.isfinite(row.T).all() or not np.isfinite(row.stamp):
            raise ValueError(f"trajectory row {i}: not a finite 4x4 pose and time")
    lines = [f"# {h}" for text in header for h in text.splitlines()]
    lines += [kitti_line(r.T) if fmt == "kitti" else tum_line(r.stamp, r.T) for r in rows]
    return "\n".join(lines) + "\n"


def write_trajectory(path: str | Path, rows: Sequence[StampedPose], fmt: str, header: Sequence[str] = ()) -> None:
    """Write a KITTI or TUM file atomically (see :func:`check_trajectory_out` for what may be replaced)."""
    atomic_write_text(path, format_trajectory(rows, fmt, header))


def check_trajectory_out(path: str | Path, *, force: bool = False, inputs: Iterable[str | Path | None] = (),
                         option: str = "--poses-out") -> Path:
    """Refuse a poses output that would lose data; returns it resolved.

    A new path is fine; an existing file only with ``force``; never a folder,
    an input file, a path inside an input folder (a map, a rosbag2 folder), or a
    folder where nothing can be written (a read-only filesystem).
    """
    path = Path(path)
    where = f"{option} {path}"
    if path.is_dir():
        raise OutputError(f"{where}: is a folder; give a file name")
    target = path.resolve()
    for inp in inputs:
        if inp is None:
            continue
        src = Path(inp).resolve()
        if is_within(target, src):
            what = "is the input" if target == src else "is inside the input"
            raise OutputError(f"{where}: {what} {inp}; write the poses outside the input")
    if os.path.lexists(path):
        if not path.is_file():
            raise OutputError(f"{where}: exists and is not a regular file; choose another path")
        if not force:
            raise OutputError(f"{where}: exists; pass --force to replace it or choose another path")
    if not target.parent.is_dir():
        raise OutputError(f"{where}: the folder {path.parent} does not exist")
    check_writable(target.parent, where)  # a read-only folder is refused before the run, not after it
    return target
