"""Writing ROS bags of scans and poses with the pure-Python ``rosbags`` library (``pip install 'oreos[ros]'``).

The inverse of :mod:`oreos.datasets.rosbag`: ``sensor_msgs/PointCloud2``
scans and ``nav_msgs/Odometry`` / ``geometry_msgs/PoseStamped`` poses, as a ROS 1
``.bag``, a rosbag2 folder (``db3`` or ``mcap``) or a bare ``.mcap`` file. Used
to try the bag input on any dataset (``scripts/make_bag.py``) and by the tests.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError
from oreos.io import pointcloud2 as pc2

KINDS: tuple[str, ...] = ("ros1", "db3", "mcap", "bare-mcap")
CLOUD = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
Message = tuple[str, str, int, Any]
"""``(topic, msgtype, record_time_ns, message)``."""


def _rosbags() -> Any:
    try:
        import rosbags.typesys  # noqa: F401
    except ImportError:
        raise ConfigError("writing bags needs the rosbags library: pip install 'oreos[ros]'") from None
    return rosbags


def typestore(kind: str) -> Any:
    """The message types of ROS 1 (noetic) for ``ros1``, else of ROS 2 (humble)."""
    _rosbags()
    from rosbags.typesys import Stores, get_typestore

    if kind not in KINDS:
        raise ConfigError(f"bag kind {kind!r}: choose one of {', '.join(KINDS)}")
    return get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)


def header(ts: Any, stamp_ns: int, frame: str) -> Any:
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    kw: dict[str, Any] = {"stamp": Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), "frame_id": frame}
    if "seq" in Header.__dataclass_fields__:  # ROS 1
        kw["seq"] = 0
    return Header(**kw)


def cloud_msg(ts: Any, buf: pc2.CloudBuffer, stamp_ns: int, frame: str = "lidar") -> Any:
    """A PointCloud2 message of an encoded cloud (:func:`oreos.io.pointcloud2.encode_pointcloud2`)."""
    PF = ts.types["sensor_msgs/msg/PointField"]
    return ts.types[CLOUD](
        header=header(ts, stamp_ns, frame), height=buf.height, width=buf.width,
        fields=[PF(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in buf.fields],
        is_bigendian=buf.is_bigendian, point_step=buf.point_step, row_step=buf.row_step,
        data=np.frombuffer(buf.data, np.uint8).copy(), is_dense=buf.is_dense)


def pose_msg(ts: Any, T: np.ndarray) -> Any:
    """A geometry_msgs/Pose of a 4x4 pose."""
    from scipy.spatial.transform import Rotation

    t = ts.types
    x, y, z, w = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()
    return t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))


def odometry_msg(ts: Any, T: np.ndarray, stamp_ns: int, frame: str = "map", child: str = "lidar") -> Any:
    t = ts.types
    v3 = t["geometry_msgs/msg/Vector3"]
    twist = t["geometry_msgs/msg/TwistWithCovariance"](
        twist=t["geometry_msgs/msg/Twist"](linear=v3(x=0.0, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0)),
        covariance=np.zeros(36))
    return t[ODOMETRY](header=header(ts, stamp_ns, frame), child_frame_id=child,
                       pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose_msg(ts, T), covariance=np.zeros(36)),
                       twist=twist)


def pose_stamped_msg(ts: Any, T: np.ndarray, stamp_ns: int, frame: str = "map") -> Any:
    return ts.types[POSE_STAMPED](header=header(ts, stamp_ns, frame), pose=pose_msg(ts, T))


def write_bag(path: str | Path, kind: str, messages: Sequence[Message]) -> Path:
    """Write ``messages`` (in record-time order) as a bag of ``kind``; returns what to open (a ``ros1`` bag gets
    the ``.bag`` suffix, a ``bare-mcap`` is the rosbag2 folder's ``.mcap`` alone, named ``PATH.mcap``)."""
    _rosbags()
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    ts = typestore(kind)
    path = Path(path)
    if kind == "ros1":
        path = path.with_suffix(".bag")
        writer, ser = Writer1(path), ts.serialize_ros1
    else:
        plugin = StoragePlugin.SQLITE3 if kind == "db3" else StoragePlugin.MCAP
        writer, ser = Writer2(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, t_ns, msg in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t_ns, ser(msg, msgtype))
    if kind == "bare-mcap":  # the .mcap alone, without the rosbag2 folder's metadata.yaml
        bare = path.with_name(path.name + ".mcap")
        shutil.move(next(path.glob("*.mcap")), bare)
        shutil.rmtree(path)
        return bare
    return path


def scans_bag(path: str | Path, kind: str, scans: Sequence[np.ndarray], stamps_ns: Sequence[int],
              poses: Sequence[np.ndarray] | None = None, *, topic: str = "/velodyne_points",
              pose_topic: str = "/odom") -> Path:
    """A bag of ``scans`` (``(N, 3|4)``, x y z intensity float32) stamped ``stamps_ns``, with an Odometry of each
    scan's pose (``T_world_lidar``) at the same stamp when ``poses`` are given."""
    if len(stamps_ns) != len(scans) or (poses is not None and len(poses) != len(scans)):
        raise ConfigError(f"{len(scans)} scans need as many stamps and poses")
    ts = typestore(kind)
    msgs: list[Message] = []
    for i, (scan, t_ns) in enumerate(zip(scans, stamps_ns)):
        msgs.append((topic, CLOUD, int(t_ns), cloud_msg(ts, pc2.encode_pointcloud2(scan), int(t_ns))))
        if poses is not None:
            msgs.append((pose_topic, ODOMETRY, int(t_ns), odometry_msg(ts, np.asarray(poses[i]), int(t_ns))))
    return write_bag(path, kind, msgs)
