"""``sensor_msgs/PointCloud2`` to ``(N, 4)`` float32 ``x y z intensity``, pure numpy (no ROS install).

A PointCloud2 is ``height`` rows of ``width`` points; a point is
``point_step`` bytes holding named fields at byte ``offset``s, each of a
``datatype`` (``PointField.INT8`` .. ``FLOAT64``) and a ``count``; a row is
``row_step`` bytes (it may carry padding past ``width * point_step``);
``is_bigendian`` gives the byte order. :func:`decode_pointcloud2` reads any
such layout (an Ouster cloud with ``t``, ``reflectivity``, ``ring``... at its
own offsets, a Velodyne one, a packed ``x y z`` cloud, big-endian data) and
takes ``x``, ``y``, ``z`` and the first intensity-like field (see
:data:`oreos.io.records.INTENSITY_NAMES`; else 0). Non-finite points (the
no-return pixels of organized clouds) are left in: the readers' cleaning
drops them with a warning.

:func:`encode_pointcloud2` is the inverse, for writing test bags and for
users who publish oreos' points: it returns the message's fields as a
:class:`CloudBuffer`.

Every malformed message (a field past ``point_step``, a ``data`` shorter
than the rows, an unknown datatype, no ``x``) is a
:class:`~oreos.errors.ScanReadError` naming ``source`` (the bag, topic and
message index).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from oreos.errors import ScanReadError
from oreos.io.records import INTENSITY_NAMES, points_xyzi

INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
"""``sensor_msgs/PointField`` datatype constants."""

DATATYPES: dict[int, str] = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4",
                             FLOAT32: "f4", FLOAT64: "f8"}
"""PointField datatype -> numpy type code (without byte order)."""


@dataclass(frozen=True)
class Field:
    """One ``sensor_msgs/PointField``."""

    name: str
    offset: int
    datatype: int
    count: int = 1

    @property
    def size(self) -> int:
        return np.dtype(DATATYPES[self.datatype]).itemsize * max(self.count, 1)


@dataclass(frozen=True)
class CloudBuffer:
    """The layout and bytes of a PointCloud2 (every field of the message but its header)."""

    height: int
    width: int
    fields: tuple[Field, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: bytes = field(repr=False)
    is_dense: bool = True


XYZI_FLOAT32: tuple[Field, ...] = (Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32),
                                   Field("intensity", 12, FLOAT32))
"""The common Velodyne-driver layout, 16 bytes a point."""


def fields_of(msg: Any) -> tuple[Field, ...]:
    """The fields of a deserialized message (any object with ``name``, ``offset``, ``datatype``, ``count``)."""
    return tuple(Field(str(f.name), int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields)


def buffer_of(msg: Any) -> CloudBuffer:
    """A :class:`CloudBuffer` view of a deserialized PointCloud2 (rosbags' message classes or alike)."""
    data = msg.data
    raw = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    return CloudBuffer(int(msg.height), int(msg.width), fields_of(msg), bool(msg.is_bigendian), int(msg.point_step),
                       int(msg.row_step), raw, bool(getattr(msg, "is_dense", True)))


def check_layout(cloud: CloudBuffer, source: str) -> None:
    """Refuse a layout whose numbers do not fit each other or the data (before anything is read)."""
    if cloud.height < 0 or cloud.width < 0 or cloud.point_step < 0 or cloud.row_step < 0:
        raise ScanReadError(f"{source}: PointCloud2 has a negative height, width, point_step or row_step")
    names = [f.name for f in cloud.fields]
    for f in cloud.fields:
        if f.datatype not in DATATYPES:
            raise ScanReadError(f"{source}: PointCloud2 field {f.name!r} has unknown datatype {f.datatype} "
                                "(PointField types are 1..8)")
        if f.offset < 0 or f.offset + f.size > cloud.point_step:
            raise ScanReadError(f"{source}: PointCloud2 field {f.name!r} (offset {f.offset}, {f.size} bytes) "
                                f"does not fit in point_step {cloud.point_step}")
    for axis in "xyz":
        if names.count(axis) != 1:
            what = "no" if axis not in names else "more than one"
            raise ScanReadError(f"{source}: PointCloud2 has {what} {axis!r} field (fields: {' '.join(names) or 'none'})")
    if cloud.height and cloud.width and cloud.row_step < cloud.width * cloud.point_step:
        raise ScanReadError(f"{source}: PointCloud2 row_step {cloud.row_step} is less than width {cloud.width} "
                            f"x point_step {cloud.point_step}")
    need = cloud.height * cloud.row_step
    if cloud.height and len(cloud.data) < need - (cloud.row_step - cloud.width * cloud.point_step):
        raise ScanReadError(f"{source}: PointCloud2 data is truncated ({len(cloud.data)} bytes, {need} needed for "
                            f"{cloud.height} rows of {cloud.row_step} bytes)")


def _point_dtype(cloud: CloudBuffer, wanted: Sequence[Field]) -> np.dtype:
    order = ">" if cloud.is_bigendian else "<"
    return np.dtype({"names": [f.name for f in wanted],
                     "formats": [order + DATATYPES[f.datatype] for f in wanted],
                     "offsets": [f.offset for f in wanted],
                     "itemsize": cloud.point_step})


def decode_pointcloud2(cloud: CloudBuffer | Any, source: str = "PointCloud2") -> np.ndarray:
    """``(height * width, 4)`` float32 ``x y z intensity`` of a PointCloud2 (a :class:`CloudBuffer` or a message)."""
    if not isinstance(cloud, CloudBuffer):
        cloud = buffer_of(cloud)
    check_layout(cloud, source)
    n = cloud.height * cloud.width
    if n == 0:
        return np.zeros((0, 4), np.float32)
    by_name = {f.name: f for f in cloud.fields}
    inten = next((by_name[n_] for n_ in INTENSITY_NAMES if n_ in by_name), None)
    wanted = [by_name["x"], by_name["y"], by_name["z"], *([inten] if inten is not None else [])]
    dtype = _point_dtype(cloud, wanted)
    used = cloud.width * cloud.point_step
    if cloud.row_step == used:
        body = np.frombuffer(cloud.data, dtype=np.uint8, count=n * cloud.point_step)
    else:  # rows with padding: cut each row to its points
        padded = np.frombuffer(cloud.data, dtype=np.uint8, count=min(len(cloud.data), cloud.height * cloud.row_step))
        if len(padded) < cloud.height * cloud.row_step:  # the last row's padding may be missing
            padded = np.concatenate([padded, np.zeros(cloud.height * cloud.row_step - len(padded), np.uint8)])
        body = np.ascontiguousarray(padded.reshape(cloud.height, cloud.row_step)[:, :used]).reshape(-1)
    rec = body.view(dtype)
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    return points_xyzi(xyz, None if inten is None else rec[inten.name].astype(np.float64))


def packed_fields(names: Sequence[str], datatypes: Sequence[int]) -> tuple[tuple[Field, ...], int]:
    """Fields laid end to end in the given order, and the resulting point_step."""
    out, offset = [], 0
    for name, dt in zip(names, datatypes):
        f = Field(name, offset, dt)
        out.append(f)
        offset += f.size
    return tuple(out), offset


def encode_pointcloud2(points: np.ndarray, fields: Sequence[Field] = XYZI_FLOAT32, *, point_step: int | None = None,
                       height: int = 1, row_padding: int = 0, is_bigendian: bool = False,
                       extra: dict[str, np.ndarray] | None = None) -> CloudBuffer:
    """A PointCloud2 layout and data holding ``points`` ((N, 3|4): x y z [intensity]).

    ``fields`` name where each value goes; a field named ``x``/``y``/``z``/an
    intensity name takes that column, any other its array in ``extra`` (else
    zeros). ``height`` > 1 makes an organized cloud (N must be a multiple),
    ``row_padding`` adds unused bytes at the end of each row. Bytes between
    fields are zero.
    """
    points = np.asarray(points)
    n = len(points)
    fields = tuple(fields)
    step = point_step if point_step is not None else max(f.offset + f.size for f in fields)
    if height < 1 or n % height:
        raise ValueError(f"{n} points do not make {height} rows")
    width = n // height
    order = ">" if is_bigendian else "<"
    dtype = np.dtype({"names": [f.name for f in fields],
                      "formats": [(order + DATATYPES[f.datatype], (f.count,)) if f.count > 1
                                  else order + DATATYPES[f.datatype] for f in fields],
                      "offsets": [f.offset for f in fields], "itemsize": step})
    rec = np.zeros(n, dtype=dtype)
    columns = {"x": 0, "y": 1, "z": 2}
    for f in fields:
        if f.name in columns:
            rec[f.name] = points[:, columns[f.name]]
        elif f.name in INTENSITY_NAMES and points.shape[1] > 3:
            rec[f.name] = points[:, 3]
        elif extra and f.name in extra:
            rec[f.name] = extra[f.name]
    body = rec.tobytes()
    row_bytes = width * step
    if row_padding:
        rows = np.frombuffer(body, np.uint8).reshape(height, row_bytes)
        body = np.concatenate([rows, np.zeros((height, row_padding), np.uint8)], axis=1).tobytes()
    return CloudBuffer(height, width, fields, is_bigendian, step, row_bytes + row_padding, body,
                       bool(np.isfinite(points).all()))
