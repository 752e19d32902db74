"""PLY scans (ascii, binary little and big endian): the ``vertex`` element's ``x y z [intensity]``.

The header is checked line by line before any data is read: a ``format``
line, a ``vertex`` element first with a non-negative whole count, every
property with a known type and a name, no name twice; anything else is a
:class:`~oreos.errors.ScanReadError` naming the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oreos.errors import ScanReadError
from oreos.io.records import check_body_size, check_unique, header_count, xyzi

PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
             "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
             "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
_END_HEADER = re.compile(rb"^end_header[ \t]*(\r?\n|\Z)", re.MULTILINE)


@dataclass
class PlyElement:
    """One ``element`` of a PLY header: its name, count and ``(name, type)`` properties."""

    name: str
    count: int
    properties: list[tuple[str, str]] = field(default_factory=list)


@dataclass
class PlyHeader:
    fmt: str
    elements: list[PlyElement]
    body_offset: int


def read_ply(path: Path, data: bytes) -> np.ndarray:
    """The ``(N, 4)`` points of the PLY file ``path`` whose bytes are ``data``."""
    header = parse_ply_header(path, data)
    vertex = header.elements[0]
    names = [n for n, _ in vertex.properties]
    if any(t == "list" for _, t in vertex.properties):
        raise ScanReadError(f"{path}: PLY vertex with list properties is not supported")
    n = vertex.count
    if header.fmt == "ascii":
        text = data[header.body_offset:].decode("ascii", errors="replace")
        rows = text.split("\n", n)[:n] if n else []
        if len(rows) < n:
            raise ScanReadError(f"{path}: PLY ascii data holds fewer than the {n} vertices of its header")
        try:
            table = np.array([r.split()[: len(names)] for r in rows], dtype=np.float64).reshape(-1, len(names))
        except ValueError:
            table = None
        if table is None or table.shape != (n, len(names)):
            raise ScanReadError(
                f"{path}: PLY ascii vertex data is malformed (each of the {n} vertex lines needs "
                f"{len(names)} numbers: {' '.join(names)})"
            )
        columns = {name: table[:, k] for k, name in enumerate(names)}
    else:
        order = "<" if header.fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(name, order + PLY_TYPES[t]) for name, t in vertex.properties])
        check_body_size(path, "PLY", n, dtype.itemsize, len(data) - header.body_offset)
        rec = np.frombuffer(data, dtype=dtype, count=n, offset=header.body_offset)
        columns = {name: rec[name] for name in names}
    return xyzi(path, columns, "PLY vertex")


def parse_ply_header(path: Path, data: bytes) -> PlyHeader:
    """The checked header of a PLY file (see the module docstring)."""
    if not data.startswith(b"ply"):
        raise ScanReadError(f"{path}: not a PLY file (no 'ply' magic line)")
    end = _END_HEADER.search(data)
    if end is None:
        raise ScanReadError(f"{path}: PLY header has no end_header line")
    lines = data[: end.start()].decode("ascii", errors="replace").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise ScanReadError(f"{path}: not a PLY file (its first line is not 'ply')")
    fmt: str | None = None
    elements: list[PlyElement] = []
    for no, line in enumerate(lines[1:], 2):
        parts = line.split()
        if not parts or parts[0] in ("comment", "obj_info"):
            continue
        where = f"{path}: PLY header line {no} {line.strip()[:60]!r}"
        key = parts[0]
        if key == "format":
            if fmt is not None:
                raise ScanReadError(f"{where}: a second format line")
            if len(parts) != 3 or parts[1] not in PLY_FORMATS:
                raise ScanReadError(f"{where}: expected 'format {'|'.join(PLY_FORMATS)} 1.0'")
            fmt = parts[1]
        elif key == "element":
            if len(parts) != 3:
                raise ScanReadError(f"{where}: an element needs a name and a count")
            elements.append(PlyElement(parts[1], header_count(path, "PLY", f"line {no}: element {parts[1]!r} count",
                                                              parts[2], len(data))))
        elif key == "property":
            if not elements:
                raise ScanReadError(f"{where}: a property before any element")
            elements[-1].properties.append(_property(where, parts))
        else:
            raise ScanReadError(f"{where}: unknown header keyword {key!r}")
    if fmt is None:
        raise ScanReadError(f"{path}: PLY header has no format line (e.g. 'format binary_little_endian 1.0')")
    if not elements or elements[0].name != "vertex":
        raise ScanReadError(f"{path}: PLY has no vertex element first")
    check_unique(path, "PLY", [n for n, _ in elements[0].properties])
    return PlyHeader(fmt, elements, end.end())


def _property(where: str, parts: list[str]) -> tuple[str, str]:
    """``(name, type)`` of a header ``property`` line; ``type`` is ``"list"`` for a list property."""
    if len(parts) >= 2 and parts[1] == "list":
        if len(parts) != 5 or parts[2] not in PLY_TYPES or parts[3] not in PLY_TYPES:
            raise ScanReadError(f"{where}: expected 'property list COUNT_TYPE ITEM_TYPE NAME'")
        return parts[4], "list"
    if len(parts) != 3:
        raise ScanReadError(f"{where}: a property needs a type and a name")
    if parts[1] not in PLY_TYPES:
        raise ScanReadError(f"{where}: unknown PLY property type {parts[1]!r}")
    return parts[2], parts[1]
