"""Opening a ROS bag with rosbags and finding its topics: what the bag dataset reads messages through.

:func:`open_bag` opens a ROS 1 ``.bag``, a rosbag2 folder (``.db3`` or
``.mcap`` with ``metadata.yaml``) or a bare ``.mcap`` file (its typestore made
from the file's own schemas) behind one small interface: ``connections``,
``messages(connections, start, stop)``, ``deserialize(raw, msgtype)``,
``close()``. :func:`topic_connections` finds a topic (or the only one of the
wanted types) and checks its type; :func:`header_stamp_ns` reads a message's
``header.stamp`` without deserializing it (indexing a topic stays cheap);
:func:`read_pose_topic` reads a topic of poses into a
:class:`~oreos.datasets.pose_tracks.PoseTrack`.

Needs the pure-Python ``rosbags`` library (``pip install 'oreos[ros]'``),
imported when a bag is opened. Every user error is a
:class:`~oreos.errors.DatasetError` naming the bag.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.pose_tracks import PoseTrack, pose_of_message
from oreos.errors import DatasetError, OreosError

log = logging.getLogger(__name__)

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")
INSTALL_HINT = "reading ROS bags needs the rosbags library: pip install 'oreos[ros]' (or pip install rosbags)"


def is_bag(path: str | Path) -> bool:
    """A ROS 1 ``.bag``, a ``.db3`` / ``.mcap`` file, or a rosbag2 folder (with ``metadata.yaml``)."""
    path = Path(path)
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.suffix.lower() in BAG_SUFFIXES


@dataclass(frozen=True)
class MessageRef:
    """Where one message of the scan topic is: its record time and its rank among messages of that time."""

    index: int
    time_ns: int
    """The bag's record time (what rosbags seeks by)."""
    rank: int
    """How many earlier messages of the topic share ``time_ns``."""
    stamp_ns: int
    """``header.stamp`` (``time_ns`` where the stamp is zero)."""


def header_stamp_ns(raw: bytes | memoryview, ros2: bool) -> int:
    """The ``header.stamp`` of a serialized message whose first field is a ``std_msgs/Header``.

    ROS 1: ``uint32 seq, uint32 sec, uint32 nsec`` (little endian). CDR: a
    4-byte encapsulation header (its second byte 1: little endian), then
    ``int32 sec, uint32 nanosec``.
    """
    if len(raw) < 12:
        raise ValueError("message too short for a header")
    if ros2:
        order = "<" if raw[1] & 1 else ">"
        sec, nsec = struct.unpack_from(order + "iI", raw, 4)
    else:
        sec, nsec = struct.unpack_from("<II", raw, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


def bag_error(path: Path, exc: BaseException, what: str = "cannot read the bag") -> DatasetError:
    """One line naming the bag for any of the many errors rosbags raises on a bad one."""
    text = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    return DatasetError(f"{path}: {what} ({text.strip() or type(exc).__name__})")


class _BareMcap:
    """A ``.mcap`` file without a rosbag2 ``metadata.yaml``: rosbags' MCAP storage and a typestore of its schemas."""

    is2 = True

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2.storage_mcap import McapReader
        from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
        from rosbags.interfaces import MessageDefinitionFormat

        self._reader = McapReader(path)
        self._reader.open()
        self.connections = list(self._reader.connections)
        typs: dict[str, Any] = {}
        for conn in self.connections:
            if conn.msgdef.format == MessageDefinitionFormat.MSG:
                typs.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            elif conn.msgdef.format == MessageDefinitionFormat.IDL:
                typs.update(get_types_from_idl(conn.msgdef.data))
        self.typestore = get_typestore(Stores.ROS2_HUMBLE)  # the types of any missing schema
        if typs:
            self.typestore.register(typs)

    def messages(self, connections: Sequence[Any], start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Any, int, bytes]]:
        return self._reader.messages(connections, start=start, stop=stop)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self.typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        self._reader.close()


class _AnyBag:
    """rosbags' AnyReader (a ROS 1 ``.bag`` or a rosbag2 folder), opened."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        store = Stores.ROS1_NOETIC if path.suffix.lower() == ".bag" else Stores.ROS2_HUMBLE
        self._reader = AnyReader([path], default_typestore=get_typestore(store))
        self._reader.open()
        self.is2 = bool(self._reader.is2)
        self.connections = list(self._reader.connections)

    def messages(self, connections: Sequence[Any], start: int | None = None,
                 stop: int | None = None) -> Iterator[tuple[Any, int, bytes]]:
        return self._reader.messages(connections=connections, start=start, stop=stop)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self._reader.deserialize(raw, msgtype)

    def close(self) -> None:
        self._reader.close()


def open_bag(path: str | Path) -> _AnyBag | _BareMcap:
    """An open bag: ``connections``, ``messages(connections, start, stop)``, ``deserialize``, ``close``.

    A ``.db3`` / ``.mcap`` file inside a rosbag2 folder opens that folder.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such bag")
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise DatasetError(f"{path}: {INSTALL_HINT}") from None
    target = path
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        target = path.parent
    if path.is_file() and path.suffix.lower() == ".db3" and target == path:
        raise DatasetError(f"{path}: a .db3 bag needs the metadata.yaml of its rosbag2 folder beside it; "
                           "give the folder")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise DatasetError(f"{path}: a folder without metadata.yaml is no rosbag2 bag")
    try:
        if target.is_file() and target.suffix.lower() == ".mcap":
            return _BareMcap(target)
        return _AnyBag(target)
    except OreosError:
        raise
    except Exception as exc:  # rosbags raises many kinds on a corrupt bag (its own errors, struct, sqlite3, OSError...)
        raise bag_error(path, exc) from None


def describe_topics(bag: Any) -> str:
    pairs = sorted({(c.topic, c.msgtype) for c in bag.connections})
    return ", ".join(f"{t} ({m.replace('/msg/', '/')})" for t, m in pairs) or "none"


def topic_connections(bag: Any, path: Path, topic: str | None, msgtypes: Sequence[str], what: str,
                      option: str) -> tuple[str, list[Any]]:
    """The connections of ``topic`` (or of the only topic of the wanted types), checked for its type."""
    if topic is None:
        fitting = sorted({c.topic for c in bag.connections if c.msgtype in msgtypes})
        if len(fitting) != 1:
            which = "no" if not fitting else f"{len(fitting)}"
            raise DatasetError(f"{path}: {which} {what} topics; name one with {option} (topics: {describe_topics(bag)})")
        topic = fitting[0]
    conns = [c for c in bag.connections if c.topic == topic]
    if not conns:
        raise DatasetError(f"{path}: no topic {topic!r} in the bag (topics: {describe_topics(bag)})")
    types = {c.msgtype for c in conns}
    if not types <= set(msgtypes):
        kinds = " or ".join(m.replace("/msg/", "/") for m in msgtypes)
        raise DatasetError(f"{path}: topic {topic} holds {', '.join(sorted(types))} messages, not {kinds}")
    return topic, conns


def read_pose_topic(bag: Any, path: Path, topic: str) -> PoseTrack:
    """The poses of an Odometry / PoseStamped / PoseWithCovarianceStamped topic, sorted by header stamp."""
    topic, conns = topic_connections(bag, path, topic, POSE_TYPES, "pose", "--pose-topic")
    times, poses = [], []
    try:
        for conn, t_ns, raw in bag.messages(conns):
            msg = bag.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp
            ns = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))
            try:
                T = pose_of_message(msg)
            except ValueError as exc:
                log.warning("%s: a %s message at %.3f s: %s; left out", path, topic, (ns or t_ns) / 1e9, exc)
                continue
            if not np.isfinite(T).all():
                log.warning("%s: a %s message at %.3f s holds NaN or inf; left out", path, topic, (ns or t_ns) / 1e9)
                continue
            times.append((ns or t_ns) / 1e9)
            poses.append(T)
    except OreosError:
        raise
    except Exception as exc:
        raise bag_error(path, exc, f"cannot read topic {topic}") from None
    if not poses:
        raise DatasetError(f"{path}: topic {topic} holds no usable poses")
    order = np.argsort(np.asarray(times), kind="stable")
    return PoseTrack(np.asarray(times)[order], np.stack(poses)[order], f"{path}:{topic}")
