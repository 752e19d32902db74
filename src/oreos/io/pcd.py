"""PCD scans (``DATA ascii`` and ``DATA binary``): the fields ``x y z [intensity]``.

The header is checked before any data is read: FIELDS, SIZE, TYPE and COUNT
of one length, known type/size pairs, whole non-negative numbers, ``x y z``
single values, no field named twice (except PCL's ``_`` padding), POINTS
equal to WIDTH x HEIGHT; anything else is a
:class:`~oreos.errors.ScanReadError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.errors import ScanReadError
from oreos.io.records import check_body_size, check_unique, header_count, xyzi

PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
             ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
XYZ = ("x", "y", "z")
PADDING = "_"
"""PCL's name of padding fields, which may repeat."""


@dataclass
class PcdHeader:
    fields: list[str]
    dtypes: list[str]
    counts: list[int]
    n_points: int
    mode: str
    body_offset: int


def read_pcd(path: Path, data: bytes) -> np.ndarray:
    """The ``(N, 4)`` points of the PCD file ``path`` whose bytes are ``data``."""
    h = parse_pcd_header(path, data)
    names = [f if f != PADDING else f"_{k}" for k, f in enumerate(h.fields)]
    n = h.n_points
    columns: dict[str, np.ndarray] = {}
    if h.mode == "ascii":
        n_cols = sum(h.counts)
        if n * n_cols > len(data) - h.body_offset:  # a value takes a byte at least: checked before splitting
            raise ScanReadError(f"{path}: PCD ascii data of {len(data) - h.body_offset} bytes cannot hold the "
                                f"{n} x {n_cols} values its header says")
        tokens = data[h.body_offset:].decode("ascii", errors="replace").split(maxsplit=n * n_cols)[: n * n_cols]
        if len(tokens) < n * n_cols:
            raise ScanReadError(f"{path}: PCD ascii data holds {len(tokens) // max(n_cols, 1)} points, header says {n}")
        try:
            table = np.asarray(tokens, dtype=np.float64).reshape(n, n_cols)
        except ValueError as exc:
            raise ScanReadError(f"{path}: PCD ascii data is not numeric ({str(exc)[:80]})") from None
        pos = 0
        for name, c in zip(names, h.counts):
            if c == 1:
                columns[name] = table[:, pos]
            pos += c
    else:
        dtype = np.dtype([(name, "<" + t, (c,) if c > 1 else ()) for name, t, c in zip(names, h.dtypes, h.counts)])
        check_body_size(path, "PCD", n, dtype.itemsize, len(data) - h.body_offset)
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=h.body_offset)
        columns = {name: rec[name] for name, c in zip(names, h.counts) if c == 1}
    return xyzi(path, columns, "PCD")


def parse_pcd_header(path: Path, data: bytes) -> PcdHeader:
    """The checked header of a PCD file (see the module docstring)."""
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
        key = key.upper()
        if key in header:
            raise ScanReadError(f"{path}: PCD header has two {key} lines")
        header[key] = values
        if key == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE"):
        if not header.get(key):
            raise ScanReadError(f"{path}: malformed PCD header (no {key} line)")
    fields = header["FIELDS"]
    limit = len(data)
    sizes = [header_count(path, "PCD", "SIZE", s, limit) for s in header["SIZE"]]
    types = [t.upper() for t in header["TYPE"]]
    counts = [header_count(path, "PCD", "COUNT", c, limit) for c in header.get("COUNT", ["1"] * len(fields))]
    if not (len(fields) == len(sizes) == len(types) == len(counts)):
        raise ScanReadError(
            f"{path}: PCD header FIELDS/SIZE/TYPE/COUNT lengths differ "
            f"({len(fields)}/{len(sizes)}/{len(types)}/{len(counts)})"
        )
    check_unique(path, "PCD", fields, ignore=(PADDING,))
    unknown = [(t, s) for t, s in zip(types, sizes) if (t, s) not in PCD_TYPES]
    if unknown:
        raise ScanReadError(f"{path}: unsupported PCD field type/size {unknown[0][0]} {unknown[0][1]}")
    for name, c in zip(fields, counts):
        if c == 0 or (name in XYZ and c != 1):
            raise ScanReadError(f"{path}: PCD field {name!r} has COUNT {c}; "
                                f"{'x, y and z must be single values' if name in XYZ else 'a count must be >= 1'}")
    return PcdHeader(fields, [PCD_TYPES[(t, s)] for t, s in zip(types, sizes)], counts,
                     _n_points(path, header, limit), _mode(path, header), offset)


def _n_points(path: Path, header: dict[str, list[str]], limit: int) -> int:
    """POINTS (or WIDTH x HEIGHT), each at most ``limit``, the file's size in bytes."""
    def one(key: str, default: str | None = None) -> int | None:
        values = header.get(key, [default] if default is not None else None)
        if values is None:
            return None
        if len(values) != 1:
            raise ScanReadError(f"{path}: PCD header: {key} needs one number, got {' '.join(values)!r}")
        return header_count(path, "PCD", key, values[0], limit)

    points, width, height = one("POINTS"), one("WIDTH"), one("HEIGHT", "1")
    if width is not None and height is not None and points is not None and points != width * height:
        raise ScanReadError(f"{path}: PCD header: POINTS {points} is not WIDTH x HEIGHT = {width} x {height}")
    if points is None and width is None:
        raise ScanReadError(f"{path}: malformed PCD header (neither POINTS nor WIDTH)")
    n = points if points is not None else int(width) * int(height)  # type: ignore[arg-type]
    if n > limit:
        raise ScanReadError(f"{path}: PCD header: WIDTH x HEIGHT = {width} x {height} points are more than a file "
                            f"of {limit} bytes can hold: a corrupt header")
    return n


def _mode(path: Path, header: dict[str, list[str]]) -> str:
    mode = (header["DATA"] or ["(none)"])[0].lower()
    if mode not in ("ascii", "binary"):
        raise ScanReadError(f"{path}: PCD DATA mode {mode!r} is not supported (use ascii or binary)")
    return mode
