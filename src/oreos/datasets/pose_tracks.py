"""Timed pose tracks and the pose of a scan at its time, for datasets that match scans to poses by time.

A :class:`PoseTrack` is poses sorted by time, from a bag's pose topic
(:func:`oreos.datasets.bag_reader.read_pose_topic`) or a poses file
(:func:`pose_track_from_file`: TUM is timed, KITTI is not).
:func:`interpolate_poses` gives the pose of each scan time: linear in
position and slerp in rotation between the poses just before and after it
when they are at most ``2 * max_dt_s`` apart, else the nearest pose within
``max_dt_s`` at the ends of the track, else one within :data:`SAME_TIME_S`
of the time itself; a time with none of these is reported as not found.
:func:`pose_of_message` reads the 4x4 pose of a ROS Odometry, PoseStamped or
PoseWithCovarianceStamped message (any object with ``.pose[.pose]``).

Used by :mod:`oreos.datasets.rosbag` and :mod:`oreos.datasets.pcap`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import DatasetError
from oreos.geometry import quaternion_pose


@dataclass(frozen=True)
class PoseTrack:
    """Timed poses (sorted by time) from a topic or a file."""

    times_s: np.ndarray
    poses: np.ndarray
    """(M, 4, 4) float64."""
    source: str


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


def span_text(times: np.ndarray) -> str:
    """``earliest..latest s`` of times, for messages (``none`` when there are none)."""
    return f"{times.min():.3f}..{times.max():.3f} s" if len(times) else "none"


def pose_track_from_file(path: Path) -> tuple[PoseTrack | None, np.ndarray]:
    """(a timed track for a TUM file, or None for KITTI, and the file's poses)."""
    from oreos.datasets.folder import read_poses_file

    poses, times = read_poses_file(path)
    if times is None:
        return None, poses
    order = np.argsort(times, kind="stable")
    return PoseTrack(times[order], poses[order], str(path)), poses
