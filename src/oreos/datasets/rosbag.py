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

This module holds the dataset (:class:`RosbagDataset`); opening bags and
reading their topics is :mod:`oreos.datasets.bag_reader`, pose tracks and
their interpolation :mod:`oreos.datasets.pose_tracks`, and decoding a
PointCloud2 :mod:`oreos.io.pointcloud2`.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.bag_reader import (  # noqa: F401 (is_bag, header_stamp_ns, open_bag re-exported: first defined here)
    CLOUD_TYPE,
    POSE_TYPES,
    MessageRef,
    bag_error,
    header_stamp_ns,
    is_bag,
    open_bag,
    read_pose_topic,
    topic_connections,
)
from oreos.datasets.base import ScanDataset
from oreos.datasets.pose_tracks import (  # noqa: F401 (PoseTrack re-exported: first defined here)
    PoseTrack,
    interpolate_poses,
    pose_track_from_file,
    span_text,
)
from oreos.errors import DatasetError, ScanReadError
from oreos.io.pointcloud2 import decode_pointcloud2
from oreos.io.readers import DEFAULT_MIN_POINTS, clean_points

log = logging.getLogger(__name__)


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
            raise bag_error(self.root, exc, f"cannot read topic {self.topic}") from None
        if not refs:
            raise DatasetError(f"{self.root}: topic {self.topic} holds no messages")
        return refs

    def _keep(self, keep: np.ndarray, poses: np.ndarray, what: str) -> None:
        if not keep.any():
            raise DatasetError(f"{self.root}: no pose of {what} matches a scan of {self.topic} (poses "
                               f"{span_text(self._track_times)}, scans {span_text(self.times_s)})")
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
