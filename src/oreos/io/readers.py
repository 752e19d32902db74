"""Scan readers: a file on disk to an ``(N, 4)`` float32 array ``x y z intensity`` in metres.

Supported: KITTI ``.bin`` (float32 x4), NCLT ``velodyne_sync`` ``.bin``
(uint16 x, y, z as value * 0.005 - 100, uint8 intensity, uint8 laser id;
already z-up like every scan in oreos, see :func:`_read_nclt`),
``.pcd`` (ascii and binary, :mod:`oreos.io.pcd`), ``.ply`` (ascii and binary,
:mod:`oreos.io.ply`) and ``.npy``. Non-finite points and points farther than
:data:`MAX_COORD_M` from the sensor on an axis are dropped (and counted in a
warning); a scan left with fewer than ``min_points`` valid points is an error.

Every way a file can be wrong (a folder, unreadable, a malformed header, a
size its header does not match, an ``.npz`` named ``.npy``) is a
:class:`~oreos.errors.ScanReadError` naming the file; sizes are checked
against the file before anything is allocated.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from oreos.errors import OreosError, ScanReadError
from oreos.io.pcd import read_pcd
from oreos.io.ply import read_ply
from oreos.io.records import points_xyzi

log = logging.getLogger(__name__)

FORMATS = ("kitti", "nclt", "pcd", "ply", "npy")
DEFAULT_MIN_POINTS = 100
MAX_COORD_M = 10_000.0
"""A point farther than this from the sensor on any axis is no LiDAR return (the longest reach ~2 km)."""

_NCLT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("i", "u1"), ("l", "u1")])


def guess_format(path: Path) -> str:
    """The scan format of ``path`` from its extension (and folder, for ``.bin``)."""
    ext = path.suffix.lower()
    if ext == ".bin":
        return "nclt" if any(p.name == "velodyne_sync" for p in path.parents) else "kitti"
    if ext in (".pcd", ".ply", ".npy"):
        return ext[1:]
    raise ScanReadError(
        f"{path}: unknown scan extension {path.suffix or '(none)'!r}; "
        "supported: .bin (KITTI or NCLT velodyne_sync), .pcd, .ply, .npy"
    )


def read_scan(path: str | Path, *, fmt: str | None = None, min_points: int = DEFAULT_MIN_POINTS) -> np.ndarray:
    """Read one scan file; see the module docstring."""
    path = Path(path)
    if path.is_dir():
        raise ScanReadError(f"{path}: is a folder, not a scan file (give one .bin, .pcd, .ply or .npy file)")
    fmt = fmt or guess_format(path)
    if fmt not in FORMATS:
        raise ScanReadError(f"{path}: unknown scan format {fmt!r}; supported: {', '.join(FORMATS)}")
    if not path.exists():
        raise ScanReadError(f"{path}: no such scan file")
    if not path.is_file():
        raise ScanReadError(f"{path}: not a regular file")
    try:
        if path.stat().st_size == 0:
            raise ScanReadError(f"{path}: the file is empty")
        reader = {"kitti": _read_kitti, "nclt": _read_nclt, "pcd": _read_text_header, "ply": _read_text_header,
                  "npy": _read_npy}[fmt]
        points = reader(path, fmt)
    except OSError as exc:
        raise ScanReadError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    return clean_points(points, source=str(path), min_points=min_points)


def clean_points(points: np.ndarray, *, source: str = "scan", min_points: int = DEFAULT_MIN_POINTS) -> np.ndarray:
    """Drop non-finite rows and rows beyond :data:`MAX_COORD_M` (a warning with their counts)
    and check the minimum point count (the error says what was dropped)."""
    points = np.ascontiguousarray(points, dtype=np.float32)
    if points.ndim == 2 and len(points) >= max(min_points, 1):
        # the common case first: the largest and smallest of all values (NaN propagates through both) finite and
        # within MAX_COORD_M, so nothing is dropped; 0.07 vs 4.5 ms for 120k points (oreos serve reads every
        # payload here). A large intensity only takes the exact path below.
        hi, lo = float(points.max()), float(points.min())
        if math.isfinite(hi) and math.isfinite(lo) and max(hi, -lo) <= MAX_COORD_M:
            return points
    finite = np.isfinite(points).all(axis=1)
    far = finite & (np.abs(points[:, :3]) > MAX_COORD_M).any(axis=1)
    n_bad, n_far, n_all = int((~finite).sum()), int(far.sum()), len(points)
    dropped = []
    if n_bad:
        dropped.append(f"{n_bad} with NaN or inf values")
    if n_far:
        dropped.append(f"{n_far} with coordinates beyond {MAX_COORD_M:g} m of the sensor, farther than any "
                       "LiDAR reaches (is the scan in the sensor's frame, in metres?)")
    for what in dropped:
        count, reason = what.split(" ", 1)
        log.warning("%s: dropped %s of %d points %s", source, count, n_all, reason)
    if dropped:
        points = points[finite & ~far]
    if len(points) < min_points:
        why = f" (of {n_all} points, dropped {' and '.join(dropped)})" if dropped else ""
        raise ScanReadError(
            f"{source}: only {len(points)} valid points, fewer than the minimum of {min_points}{why}"
        )
    return points


def _read_kitti(path: Path, fmt: str = "kitti") -> np.ndarray:
    size = path.stat().st_size
    if size % 16:
        raise ScanReadError(
            f"{path}: size {size} bytes is not a whole number of KITTI points (16 bytes each: float32 x y z reflectance)"
        )
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def _read_nclt(path: Path, fmt: str = "nclt") -> np.ndarray:
    """NCLT ``velodyne_sync`` points are stored z-up already: per laser id the
    elevations follow the HDL-32E pattern (laser 0 lowest, about -31 deg), so
    no axis is flipped."""
    size = path.stat().st_size
    if size % _NCLT_DTYPE.itemsize:
        raise ScanReadError(
            f"{path}: size {size} bytes is not a whole number of NCLT points (8 bytes each: uint16 x y z, uint8 intensity, uint8 laser id)"
        )
    raw = np.fromfile(path, dtype=_NCLT_DTYPE)
    out = np.empty((len(raw), 4), dtype=np.float32)
    for k, name in enumerate("xyz"):
        out[:, k] = raw[name].astype(np.float32) * np.float32(0.005) - np.float32(100.0)
    out[:, 3] = raw["i"].astype(np.float32) / np.float32(255.0)
    return out


def _read_text_header(path: Path, fmt: str) -> np.ndarray:
    return (read_pcd if fmt == "pcd" else read_ply)(path, path.read_bytes())


_NPY_MAGIC = b"\x93NUMPY"


def _read_npy(path: Path, fmt: str = "npy") -> np.ndarray:
    """An ``(N, 3)`` or ``(N, 4+)`` integer or float ``.npy`` array (see :func:`read_npy_array`)."""
    arr = read_npy_array(path, ScanReadError)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ScanReadError(f"{path}: expected an (N, 3) or (N, 4+) array, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ScanReadError(f"{path}: expected a numeric (integer or float) array, got dtype {arr.dtype}")
    return points_xyzi(arr[:, :3], arr[:, 3] if arr.shape[1] > 3 else None)


def read_npy_header(fh, path: Path, error: type[OreosError] = ScanReadError) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` of the ``.npy`` file open as ``fh`` (left at the data's start).
    Not an ``.npy`` (a zip, no magic, a header numpy cannot parse), an array of Python objects, or a
    shape no array can have (a negative size, more bytes than an address space holds): ``error``."""
    magic = fh.read(len(_NPY_MAGIC))
    if magic.startswith(b"PK"):
        raise error(f"{path}: is a zip archive (an .npz?), not an .npy array; save one array with numpy.save")
    if magic != _NPY_MAGIC:
        raise error(f"{path}: not a readable .npy array (no NUMPY magic at its start)")
    fh.seek(0)
    try:
        version = np.lib.format.read_magic(fh)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(fh)
    except Exception as exc:  # numpy's header parser raises ValueError, SyntaxError, tokenize.TokenError...
        raise error(f"{path}: not a readable .npy array (bad header: {' '.join(str(exc).split())[:120]})") from None
    if dtype.hasobject:
        raise error(f"{path}: holds Python objects (dtype {dtype}), which oreos never unpickles")
    if any(d < 0 for d in shape):
        raise error(f"{path}: not a readable .npy array (its header declares the shape {shape}, a negative size)")
    if dtype.itemsize == 0:
        raise error(f"{path}: not a readable .npy array (its header declares items of 0 bytes, dtype {dtype})")
    if math.prod(max(d, 1) for d in shape) * dtype.itemsize > np.iinfo(np.intp).max:
        raise error(f"{path}: not a readable .npy array (its header declares the shape {shape} of {dtype}, "
                    "larger than any array can be)")
    return shape, fortran, dtype


def read_npy_array(path: Path, error: type[OreosError] = ScanReadError) -> np.ndarray:
    """The array of a ``.npy`` file, never unpickling; its header is checked against the file
    size before the data is read (a corrupt header cannot make it allocate terabytes).
    Anything wrong is an ``error`` naming ``path``; an ``OSError`` is left to the caller."""
    with open(path, "rb") as fh:
        shape, fortran, dtype = read_npy_header(fh, path, error)
        count = math.prod(shape)
        declared, available = count * dtype.itemsize, path.stat().st_size - fh.tell()
        if declared > available:
            raise error(
                f"{path}: its header declares a {' x '.join(map(str, shape))} {dtype} array ({_size(declared)}) "
                f"but the file holds {_size(available)} of data: truncated or a corrupt header"
            )
        arr = np.fromfile(fh, dtype=dtype, count=count)
    return arr.reshape(shape, order="F" if fortran else "C")


def _size(n_bytes: int) -> str:
    """``n_bytes`` for people: ``"1.46 TiB"``."""
    value = float(n_bytes)
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if value < 1024 or unit == "TiB":
            return f"{int(value)} bytes" if unit == "bytes" else f"{value:.2f} {unit}"
        value /= 1024
    return f"{n_bytes} bytes"  # pragma: no cover
