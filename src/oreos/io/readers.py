"""Scan readers: a file on disk to an ``(N, 4)`` float32 array ``x y z intensity`` in metres.

Supported: KITTI ``.bin`` (float32 x4), NCLT ``velodyne_sync`` ``.bin``
(uint16 x, y, z as value * 0.005 - 100, uint8 intensity, uint8 laser id;
already z-up like every scan in oreos, see :func:`_read_nclt`),
``.pcd`` (ascii and binary), ``.ply`` (ascii and binary) and ``.npy``.
Non-finite points are dropped (and counted in a warning); a scan left with
fewer than ``min_points`` valid points is an error.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from oreos.errors import ScanReadError

log = logging.getLogger(__name__)

FORMATS = ("kitti", "nclt", "pcd", "ply", "npy")
DEFAULT_MIN_POINTS = 100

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
    fmt = fmt or guess_format(path)
    if fmt not in FORMATS:
        raise ScanReadError(f"{path}: unknown scan format {fmt!r}; supported: {', '.join(FORMATS)}")
    if not path.is_file():
        raise ScanReadError(f"{path}: no such scan file")
    size = path.stat().st_size
    if size == 0:
        raise ScanReadError(f"{path}: the file is empty")
    reader = {"kitti": _read_kitti, "nclt": _read_nclt, "pcd": _read_pcd, "ply": _read_ply, "npy": _read_npy}[fmt]
    points = reader(path)
    return clean_points(points, source=str(path), min_points=min_points)


def clean_points(points: np.ndarray, *, source: str = "scan", min_points: int = DEFAULT_MIN_POINTS) -> np.ndarray:
    """Drop non-finite rows (warning with their count) and check the minimum point count."""
    points = np.ascontiguousarray(points, dtype=np.float32)
    finite = np.isfinite(points).all(axis=1)
    n_bad = int((~finite).sum())
    if n_bad:
        log.warning("%s: dropped %d of %d points with NaN or inf values", source, n_bad, len(points))
        points = points[finite]
    if len(points) < min_points:
        raise ScanReadError(
            f"{source}: only {len(points)} valid points, fewer than the minimum of {min_points}"
        )
    return points


def _read_kitti(path: Path) -> np.ndarray:
    size = path.stat().st_size
    if size % 16:
        raise ScanReadError(
            f"{path}: size {size} bytes is not a whole number of KITTI points (16 bytes each: float32 x y z reflectance)"
        )
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def _read_nclt(path: Path) -> np.ndarray:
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


def _read_npy(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ScanReadError(f"{path}: not a readable .npy array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ScanReadError(f"{path}: expected an (N, 3) or (N, 4+) array, got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ScanReadError(f"{path}: expected a numeric array, got dtype {arr.dtype}")
    return _xyzi(arr[:, :3], arr[:, 3] if arr.shape[1] > 3 else None)


def _xyzi(xyz: np.ndarray, intensity: np.ndarray | None) -> np.ndarray:
    out = np.zeros((len(xyz), 4), dtype=np.float32)
    out[:, :3] = xyz
    if intensity is not None:
        out[:, 3] = intensity
    return out


_INTENSITY_NAMES = ("intensity", "reflectance", "i", "remission", "scalar_intensity")

# ---------------------------------------------------------------- PCD

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(path: Path) -> np.ndarray:
    data = path.read_bytes()
    header: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = data.find(b"\n", offset)
        if end < 0:
            raise ScanReadError(f"{path}: PCD header has no DATA line")
        line = data[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            break
    try:
        fields = header["FIELDS"]
        sizes = [int(s) for s in header["SIZE"]]
        types = header["TYPE"]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        n_points = int(header.get("POINTS", [0])[0]) or int(header["WIDTH"][0]) * int(header.get("HEIGHT", ["1"])[0])
        mode = header["DATA"][0].lower()
    except (KeyError, ValueError, IndexError) as exc:
        raise ScanReadError(f"{path}: malformed PCD header ({exc})") from None
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise ScanReadError(f"{path}: PCD header FIELDS/SIZE/TYPE/COUNT lengths differ")
    for axis in "xyz":
        if axis not in fields:
            raise ScanReadError(f"{path}: PCD has no {axis!r} field (fields: {' '.join(fields)})")
    try:
        dtype = np.dtype([
            (name if c == 1 else name, "<" + _PCD_TYPES[(t.upper(), s)], (c,) if c > 1 else ())
            for name, s, t, c in zip(_dedupe(fields), sizes, types, counts)
        ])
    except KeyError:
        raise ScanReadError(f"{path}: unsupported PCD field type/size in {list(zip(types, sizes))}") from None
    if mode == "ascii":
        text = data[offset:].decode("ascii", errors="replace").split()
        n_cols = sum(counts)
        if len(text) < n_points * n_cols:
            raise ScanReadError(f"{path}: PCD ascii data holds {len(text) // max(n_cols, 1)} points, header says {n_points}")
        try:
            table = np.asarray(text[: n_points * n_cols], dtype=np.float64).reshape(n_points, n_cols)
        except ValueError as exc:
            raise ScanReadError(f"{path}: PCD ascii data is not numeric ({exc})") from None
        col = {}
        pos = 0
        for name, c in zip(_dedupe(fields), counts):
            col[name] = table[:, pos]
            pos += c
    elif mode == "binary":
        need = n_points * dtype.itemsize
        if len(data) - offset < need:
            raise ScanReadError(
                f"{path}: PCD binary data is truncated ({len(data) - offset} bytes, {need} needed for {n_points} points)"
            )
        rec = np.frombuffer(data, dtype=dtype, count=n_points, offset=offset)
        col = {name: rec[name] for name in dtype.names}
    else:
        raise ScanReadError(f"{path}: PCD DATA mode {mode!r} is not supported (use ascii or binary)")
    inten = next((col[n] for n in _INTENSITY_NAMES if n in col), None)
    return _xyzi(np.stack([col["x"], col["y"], col["z"]], axis=1), inten)


def _dedupe(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        if n in seen:
            seen[n] += 1
            out.append(f"{n}_{seen[n]}")
        else:
            seen[n] = 0
            out.append(n)
    return out


# ---------------------------------------------------------------- PLY

_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _read_ply(path: Path) -> np.ndarray:
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise ScanReadError(f"{path}: not a PLY file (no 'ply' magic line)")
    end = data.find(b"end_header")
    if end < 0:
        raise ScanReadError(f"{path}: PLY header has no end_header")
    body = data.index(b"\n", end) + 1
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise ScanReadError(f"{path}: PLY property before any element")
            if parts[1] == "list":
                elements[-1][2].append((parts[-1], "list"))
            else:
                elements[-1][2].append((parts[2], parts[1]))
    if not elements or elements[0][0] != "vertex":
        raise ScanReadError(f"{path}: PLY has no vertex element first")
    _, n_points, props = elements[0]
    names = [n for n, _ in props]
    for axis in "xyz":
        if axis not in names:
            raise ScanReadError(f"{path}: PLY vertex has no {axis!r} property")
    if any(t == "list" for _, t in props):
        raise ScanReadError(f"{path}: PLY vertex with list properties is not supported")
    try:
        types = [_PLY_TYPES[t] for _, t in props]
    except KeyError as exc:
        raise ScanReadError(f"{path}: unknown PLY property type {exc}") from None
    if fmt == "ascii":
        rows = data[body:].decode("ascii", errors="replace").split("\n")[:n_points]
        try:
            table = np.asarray([r.split()[: len(props)] for r in rows], dtype=np.float64)
        except ValueError as exc:
            raise ScanReadError(f"{path}: PLY ascii vertex data is malformed ({exc})") from None
        if table.shape != (n_points, len(props)):
            raise ScanReadError(f"{path}: PLY ascii data holds fewer than the {n_points} vertices of its header")
        col = {n: table[:, k] for k, n in enumerate(names)}
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        order = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(n, order + t) for n, t in zip(names, types)])
        need = n_points * dtype.itemsize
        if len(data) - body < need:
            raise ScanReadError(f"{path}: PLY binary data is truncated ({len(data) - body} bytes, {need} needed)")
        rec = np.frombuffer(data, dtype=dtype, count=n_points, offset=body)
        col = {n: rec[n] for n in names}
    else:
        raise ScanReadError(f"{path}: unsupported PLY format {fmt!r}")
    inten = next((col[n] for n in _INTENSITY_NAMES if n in col), None)
    return _xyzi(np.stack([col["x"], col["y"], col["z"]], axis=1), inten)
