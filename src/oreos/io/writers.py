"""Scan writers (atomic), the inverse of :mod:`oreos.io.readers`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oreos.storage.atomic import atomic_write_bytes


def write_kitti_bin(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 4) points as KITTI float32 x y z intensity."""
    atomic_write_bytes(path, np.ascontiguousarray(points[:, :4], dtype="<f4").tobytes())


def _body(pts: np.ndarray, binary: bool) -> bytes:
    """The point records of a PCD/PLY file: raw little-endian float32, or one ascii line a point."""
    if binary:
        return pts.tobytes()
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in pts).encode("ascii")


def write_pcd(path: str | Path, points: np.ndarray, *, binary: bool = True) -> None:
    """Write (N, 4) points as a PCD with fields x y z intensity."""
    pts = np.ascontiguousarray(points[:, :4], dtype="<f4")
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z intensity\n"
        "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    ).encode("ascii")
    atomic_write_bytes(path, header + _body(pts, binary))


def write_ply(path: str | Path, points: np.ndarray, *, binary: bool = True) -> None:
    """Write (N, 4) points as a PLY vertex element x y z intensity (float)."""
    pts = np.ascontiguousarray(points[:, :4], dtype="<f4")
    fmt = "binary_little_endian" if binary else "ascii"
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex {len(pts)}\nproperty float x\nproperty float y\n"
        "property float z\nproperty float intensity\nend_header\n"
    ).encode("ascii")
    atomic_write_bytes(path, header + _body(pts, binary))
