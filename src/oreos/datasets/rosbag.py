"""ROS 1 and ROS 2 bags (``.bag``, a rosbag2 folder of ``.db3`` or ``.mcap``, a bare ``.mcap``) as a dataset.

Read with the pure-Python ``rosbags`` library (``pip install 'oreos[ros]'``;
no ROS install). The scans are the ``sensor_msgs/PointCloud2`` messages of
one topic (``topic=``; may be left out when the bag has only one such topic),
in bag order: frame ``i`` is the topic's ``i``-th message, its time is the
message's ``header.stamp`` (the bag's record time where the stamp is zero).
Clouds are taken as they are, in their own frame (``header.frame_id``), which
must be the LiDAR's.

Poses, for ``oreos build-map``, come from one of

- a topic (``pose_topic=``) of ``nav_msgs/Odometry``,
  ``geometry_msgs/PoseStamped`` or ``geometry_msgs/PoseWithCovarianceStamped``,
  matched to the scans by header stamp;
- a poses file (``poses_file=``): TUM (``t x y z qx qy qz qw``, matched by
  time, ``t`` in the clock of the header stamps) or KITTI (3x4 a line, no
  time: exactly one line per message, in order).

Matched by time, a scan's pose is interpolated (linear in position, slerp in
rotation) between the poses just before and after it when they are at most
``2 * max_dt_s`` apart, or taken from the nearest pose within ``max_dt_s``
at the ends of the track; scans with neither are left out with a warning.
The poses are those of the LiDAR frame (no tf lookup: a pose topic of a base
or IMU frame gives the map that frame's poses).

Every user error (no such bag, a corrupt one, no such topic, a topic of
another type, no poses matched) is a :class:`~oreos.errors.DatasetError`
naming the bag; a message that cannot be decoded is a
:class:`~oreos.errors.ScanReadError` naming the bag, the topic and the index.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError, OreosError, ScanReadError
from oreos.geometry import quaternion_pose
from oreos.io.pointcloud2 import decode_pointcloud2
from oreos.io.readers import DEFAULT_MIN_POINTS, clean_points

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


# --------------------------------------------------------------------------- values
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


@dataclass(frozen=True)
class PoseTrack:
    """Timed poses (sorted by time) from a topic or a file."""

    times_s: np.ndarray
    poses: np.ndarray
    """(M, 4, 4) float64."""
    source: str


# --------------------------------------------------------------------------- pure helpers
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


def quaternion_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    """4x4 rotation of a unit quaternion (:func:`oreos.geometry.quaternion_pose`); a zero, non-unit or
    non-finite one is a ValueError."""
    try:
        return quaternion_pose(0.0, 0.0, 0.0, x, y, z, w, "the message", DatasetError)
    except DatasetError as exc:
        raise ValueError(str(exc).removeprefix("the message: ")) from None


def pose_of_message(msg: Any) -> np.ndarray:
    """4x4 of an Odometry, PoseStamped or PoseWithCovarianceStamped (anything with ``.pose[.pose]``)."""
    pose = msg.pose
    if hasattr(pose, "pose"):  # Odometry.pose and PoseWithCovarianceStamped.pose are PoseWithCovariance
        pose = pose.pose
    p, o = pose.position, pose.orientation
    T = quaternion_matrix(o.x, o.y, o.z, o.w)
    T[:3, 3] = [p.x, p.y, p.z]
    return T


SAME_TIME_S = 1e-4
"""A pose this close to a scan's stamp is the scan's own where it cannot be interpolated (a TUM file's 6 decimals
round a stamp by up to 0.5 us)."""


def interpolate_poses(track: PoseTrack, times_s: np.ndarray, max_dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(poses (N, 4, 4), found (N,) bool) of ``times_s`` on ``track``; see the module docstring for the rule."""
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(track.times_s, dtype=np.float64)
    q = np.asarray(times_s, dtype=np.float64)
    out = np.tile(np.eye(4), (len(q), 1, 1))
    found = np.zeros(len(q), dtype=bool)
    if len(t) == 0 or len(q) == 0:
        return out, found
    j = np.searchsorted(t, q)  # t[j-1] < q <= t[j]
    for i, (qi, ji) in enumerate(zip(q, j)):
        if ji < len(t) and t[ji] == qi:
            out[i], found[i] = track.poses[ji], True
        elif 0 < ji < len(t):
            a, b = ji - 1, ji
            if t[b] - t[a] <= 2 * max_dt_s:
                s = (qi - t[a]) / (t[b] - t[a])
                rots = Rotation.from_matrix(track.poses[[a, b], :3, :3])
                out[i, :3, :3] = Slerp([0.0, 1.0], rots)([s]).as_matrix()[0]
                out[i, :3, 3] = (1 - s) * track.poses[a, :3, 3] + s * track.poses[b, :3, 3]
                found[i] = True
        else:
            near = 0 if ji == 0 else len(t) - 1
            if abs(t[near] - qi) <= max_dt_s:
                out[i], found[i] = track.poses[near], True
        if not found[i]:  # between poses too far apart to interpolate: one at the stamp itself still counts
            same = [k for k in (ji - 1, ji) if 0 <= k < len(t) and abs(t[k] - qi) <= SAME_TIME_S]
            if same:
                out[i], found[i] = track.poses[min(same, key=lambda k: abs(t[k] - qi))], True
    return out, found


def _span(times: np.ndarray) -> str:
    return f"{times.min():.3f}..{times.max():.3f} s" if len(times) else "none"


# --------------------------------------------------------------------------- reading
def _bag_error(path: Path, exc: BaseException, what: str = "cannot read the bag") -> DatasetError:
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
        raise _bag_error(path, exc) from None


def _describe_topics(bag: Any) -> str:
    pairs = sorted({(c.topic, c.msgtype) for c in bag.connections})
    return ", ".join(f"{t} ({m.replace('/msg/', '/')})" for t, m in pairs) or "none"


def topic_connections(bag: Any, path: Path, topic: str | None, msgtypes: Sequence[str], what: str,
                      option: str) -> tuple[str, list[Any]]:
    """The connections of ``topic`` (or of the only topic of the wanted types), checked for its type."""
    if topic is None:
        fitting = sorted({c.topic for c in bag.connections if c.msgtype in msgtypes})
        if len(fitting) != 1:
            which = "no" if not fitting else f"{len(fitting)}"
            raise DatasetError(f"{path}: {which} {what} topics; name one with {option} (topics: {_describe_topics(bag)})")
        topic = fitting[0]
    conns = [c for c in bag.connections if c.topic == topic]
    if not conns:
        raise DatasetError(f"{path}: no topic {topic!r} in the bag (topics: {_describe_topics(bag)})")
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
        raise _bag_error(path, exc, f"cannot read topic {topic}") from None
    if not poses:
        raise DatasetError(f"{path}: topic {topic} holds no usable poses")
    order = np.argsort(np.asarray(times), kind="stable")
    return PoseTrack(np.asarray(times)[order], np.stack(poses)[order], f"{path}:{topic}")


def pose_track_from_file(path: Path) -> tuple[PoseTrack | None, np.ndarray]:
    """(a timed track for a TUM file, or None for KITTI, and the file's poses)."""
    from oreos.datasets.folder import read_poses_file

    poses, times = read_poses_file(path)
    if times is None:
        return None, poses
    order = np.argsort(times, kind="stable")
    return PoseTrack(times[order], poses[order], str(path)), poses


# --------------------------------------------------------------------------- dataset
class RosbagDataset(ScanDataset):
    """The PointCloud2 messages of one topic of a bag; see the module docstring."""

    def __init__(self, path: str | Path, *, topic: str | None = None, pose_topic: str | None = None,
                 poses_file: str | Path | None = None, sensor: str | None = None, max_dt_s: float = 0.1,
                 min_points: int = DEFAULT_MIN_POINTS) -> None:
        path = Path(path)
        if pose_topic and poses_file:
            raise DatasetError(f"{path}: give poses from a topic (--pose-topic) or a file (--poses), not both")
        self.root = path
        self.sensor = sensor
        self.min_points = min_points
        self._bag = open_bag(path)
        self._cursor: tuple[int, Iterator[tuple[Any, int, bytes]]] | None = None
        try:
            self.topic, self._conns = topic_connections(self._bag, path, topic, (CLOUD_TYPE,), "PointCloud2", "--topic")
            self.refs = self._index()
            self.name = f"bag-{path.stem}{self.topic.replace('/', '-')}"
            self.frame_ids = [r.index for r in self.refs]
            self.times_s = np.array([r.stamp_ns / 1e9 for r in self.refs], dtype=np.float64)
            self.poses = None
            if pose_topic:
                self._match(read_pose_topic(self._bag, path, pose_topic), max_dt_s)
            elif poses_file:
                self._poses_from_file(Path(poses_file), max_dt_s)
            self.paths = [path] * len(self.refs)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ building
    def _index(self) -> list[MessageRef]:
        refs: list[MessageRef] = []
        last_t, rank = None, 0
        try:
            for _conn, t_ns, raw in self._bag.messages(self._conns):
                rank = rank + 1 if t_ns == last_t else 0
                last_t = t_ns
                try:
                    stamp = header_stamp_ns(raw, self._bag.is2)
                except (ValueError, struct.error):
                    stamp = 0
                refs.append(MessageRef(len(refs), int(t_ns), rank, stamp or int(t_ns)))
        except Exception as exc:
            raise _bag_error(self.root, exc, f"cannot read topic {self.topic}") from None
        if not refs:
            raise DatasetError(f"{self.root}: topic {self.topic} holds no messages")
        return refs

    def _keep(self, keep: np.ndarray, poses: np.ndarray, what: str) -> None:
        if not keep.any():
            raise DatasetError(f"{self.root}: no pose of {what} matches a scan of {self.topic} (poses "
                               f"{_span(self._track_times)}, scans {_span(self.times_s)})")
        if not keep.all():
            log.warning("%s: %d of %d scans of %s have no pose in %s and are left out", self.root,
                        int((~keep).sum()), len(keep), self.topic, what)
        self.refs = [r for r, k in zip(self.refs, keep) if k]
        self.frame_ids = [r.index for r in self.refs]
        self.times_s = self.times_s[keep]
        self.poses = poses[keep]

    def _match(self, track: PoseTrack, max_dt_s: float) -> None:
        self._track_times = track.times_s
        poses, found = interpolate_poses(track, self.times_s, max_dt_s)
        self._keep(found, poses, track.source)

    def _poses_from_file(self, pf: Path, max_dt_s: float) -> None:
        track, poses = pose_track_from_file(pf)
        if track is not None:
            self._match(track, max_dt_s)
            return
        if len(poses) != len(self.refs):
            raise DatasetError(f"{pf}: {len(poses)} KITTI poses for {len(self.refs)} messages of {self.topic} in "
                               f"{self.root}; a KITTI file needs one line per message (or use TUM, matched by time)")
        self.poses = poses

    def pose_topics(self) -> list[str]:
        """The bag's topics of a pose type (for a message that asks for ``--pose-topic``)."""
        return sorted({c.topic for c in self._bag.connections if c.msgtype in POSE_TYPES}) if self._bag else []

    # ------------------------------------------------------------ reading
    def label(self, index: int) -> str:
        """``BAG:TOPIC#I``: the scan's name in messages and in ``oreos localize``'s rows."""
        return f"{self.root}:{self.topic}#{self.frame_ids[index]}"

    def _raw(self, index: int) -> tuple[Any, bytes]:
        ref = self.refs[index]
        if self._cursor is None or self._cursor[0] != index:  # not the next message in a sequential read
            gen = self._bag.messages(self._conns, start=ref.time_ns)
            for _ in range(ref.rank):
                next(gen)
        else:
            gen = self._cursor[1]
        conn, _t, raw = next(gen)
        self._cursor = (index + 1, gen)
        return conn, raw

    def read_points(self, index: int) -> np.ndarray:
        label = self.label(index)
        try:
            conn, raw = self._raw(index)
            msg = self._bag.deserialize(raw, conn.msgtype)
        except StopIteration:
            self._cursor = None
            raise ScanReadError(f"{label}: the message is gone from the bag (was it changed while reading?)") from None
        except Exception as exc:
            self._cursor = None
            raise ScanReadError(f"{label}: cannot read the message ({exc})") from None
        return clean_points(decode_pointcloud2(msg, label), source=label, min_points=self.min_points)

    def close(self) -> None:
        """Close the bag (also done when the dataset is collected)."""
        bag, self._bag = getattr(self, "_bag", None), None
        self._cursor = None
        if bag is not None:
            try:
                bag.close()
            except Exception:  # closing a half-open reader
                pass

    def __enter__(self) -> RosbagDataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
