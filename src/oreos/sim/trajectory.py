"""Trajectories the simulated sensor drives: the real KITTI 00 and MulRan KAIST03 replays and procedural loops.

A :class:`Trajectory` holds LiDAR poses ``T_world_lidar`` (z up, the sensor's
frame, KITTI's convention after ``T = Tr^-1 P Tr``) plus times. The road of the
simulated town is laid along :attr:`Trajectory.route_xyz`, the ground under the
drive (the sensor's height above the road is removed by the world builder).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oreos.errors import ConfigError, DatasetError

log = logging.getLogger(__name__)

TRAJECTORIES: tuple[str, ...] = ("kitti00", "mulran-kaist03", "loop")
MOUNT_HEIGHT_M = 1.73
"""Nominal sensor height over the road of the trajectories (KITTI's HDL-64E)."""


@dataclass
class Trajectory:
    """Poses of a drive (``(N, 4, 4)`` float64, LiDAR frame, z up) and their times."""

    name: str
    poses: np.ndarray
    times_s: np.ndarray
    source_frames: np.ndarray
    """Index of each pose in the source trajectory (KITTI frame numbers for ``kitti00``)."""
    Tr: np.ndarray = field(default_factory=lambda: np.eye(4))
    """velodyne -> cam0 calibration written to ``calib.txt`` (real Tr for KITTI 00)."""
    info: dict = field(default_factory=dict)
    route_xyz: np.ndarray | None = None
    """Road centre line ``(M, 3)`` (ground height + sensor height) if it differs from the drive."""

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def xy(self) -> np.ndarray:
        return self.poses[:, :2, 3]

    def subsample(self, every: int) -> Trajectory:
        if every < 1:
            raise ConfigError(f"--every must be >= 1, got {every}")
        sel = np.arange(0, len(self), every)
        return Trajectory(self.name, self.poses[sel], self.times_s[sel], self.source_frames[sel],
                          self.Tr.copy(), dict(self.info, every=every),
                          route_xyz=self.route_xyz if self.route_xyz is not None else route_of(self))


def default_shared_data() -> Path:
    """``$OREOS_SHARED_DATA`` or ``<repo>/../shared/data``."""
    env = os.environ.get("OREOS_SHARED_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[3].parent / "shared" / "data"


def default_kitti00_poses() -> Path:
    return default_shared_data() / "kitti" / "poses" / "00.txt"


def kitti00(poses_path: str | Path | None = None, calib_path: str | Path | None = None,
            times_path: str | Path | None = None) -> Trajectory:
    """The real KITTI 00 drive (4541 poses) in the LiDAR frame.

    ``poses_path`` defaults to ``../shared/data/kitti/poses/00.txt``; the
    calibration and times default to ``sequences/00/calib.txt`` / ``times.txt``
    next to it. A missing poses or calibration file raises :class:`DatasetError`.
    """
    from oreos.datasets.kitti import kitti_poses_in_lidar_frame, read_calib_tr, read_kitti_poses, read_times

    poses_path = Path(poses_path) if poses_path is not None else default_kitti00_poses()
    if not poses_path.is_file():
        raise DatasetError(
            f"{poses_path}: KITTI 00 poses file not found (pass --poses PATH or set OREOS_SHARED_DATA)")
    seq_dir = poses_path.parent.parent / "sequences" / poses_path.stem
    calib_path = Path(calib_path) if calib_path is not None else seq_dir / "calib.txt"
    if not calib_path.is_file():
        raise DatasetError(f"{calib_path}: KITTI calibration (Tr: line) not found, needed to convert "
                           f"{poses_path} to the LiDAR frame")
    P = read_kitti_poses(poses_path)
    Tr = read_calib_tr(calib_path)
    T = kitti_poses_in_lidar_frame(P, Tr)
    times_path = Path(times_path) if times_path is not None else seq_dir / "times.txt"
    times = read_times(times_path) if times_path.is_file() else np.arange(len(T)) * 0.1
    if len(times) != len(T):
        log.warning("%s: %d times for %d poses; using 10 Hz", times_path, len(times), len(T))
        times = np.arange(len(T)) * 0.1
    return Trajectory("kitti00", T, np.asarray(times, np.float64), np.arange(len(T)), Tr,
                      {"poses_path": str(poses_path)})


def default_kaist03_poses() -> Path:
    return default_shared_data() / "mulran" / "KAIST03" / "trajectory_poses_all.txt"


def mulran_kaist03(poses_path: str | Path | None = None, times_path: str | Path | None = None) -> Trajectory:
    """The real 5.4 km MulRan KAIST03 drive: 3,179 keyframe poses ``T_world_lidar`` (SC-A-LOAM's loop-closed SLAM).

    Revisits come in both directions. ``poses_path`` defaults to
    ``../shared/data/mulran/KAIST03/trajectory_poses_all.txt`` (one 3x4
    row-major line a keyframe), the times to ``trajectory_times_all.txt``
    next to it (seconds; counted from the first keyframe).
    """
    from oreos.datasets.kitti import read_kitti_poses, read_times

    poses_path = Path(poses_path) if poses_path is not None else default_kaist03_poses()
    if not poses_path.is_file():
        raise DatasetError(f"{poses_path}: MulRan KAIST03 trajectory not found (pass --poses PATH or set "
                           f"OREOS_SHARED_DATA)")
    T = read_kitti_poses(poses_path)
    times_path = Path(times_path) if times_path is not None else poses_path.with_name("trajectory_times_all.txt")
    times = read_times(times_path) if times_path.is_file() else np.arange(len(T)) * 1.0
    if len(times) != len(T):
        raise DatasetError(f"{times_path}: {len(times)} times for the {len(T)} poses of {poses_path}")
    times = np.asarray(times, np.float64) - float(times[0])
    return Trajectory("mulran-kaist03", T, times, np.arange(len(T)), np.eye(4), {"poses_path": str(poses_path)})


@dataclass(frozen=True)
class LoopSpec:
    """A procedural drive around a closed, randomly shaped road loop.

    The drive makes ``laps`` passes around the loop, alternating direction
    (odd passes are driven the other way round), each with its own slowly
    varying lateral offset in ``[-max_offset_m/2, +max_offset_m/2]`` so
    revisits sit 0-3 m apart. ``spacing_m`` is the distance between poses;
    ``n_poses`` (if given) overrides it so the whole drive has that many poses.
    """

    length_m: float = 500.0
    laps: int = 2
    spacing_m: float = 1.0
    n_poses: int | None = None
    max_offset_m: float = 3.0
    wiggle: float = 0.35
    """Shape irregularity of the loop (0 = circle)."""

    @staticmethod
    def demo() -> LoopSpec:
        """A tiny demo town: a 300 m loop driven once each way, 150 poses in all."""
        return LoopSpec(length_m=300.0, laps=2, n_poses=150)

    @staticmethod
    def training() -> LoopSpec:
        """A small training drive: an 800 m loop, three passes (both directions), a pose every 5 m (480)."""
        return LoopSpec(length_m=800.0, laps=3, spacing_m=5.0)

    def validate(self) -> None:
        if not 60.0 <= self.length_m <= 20000.0:
            raise ConfigError(f"loop length_m must be in [60, 20000] m, got {self.length_m}")
        if self.laps < 1:
            raise ConfigError(f"loop laps must be >= 1, got {self.laps}")
        if self.n_poses is None and not 0.05 <= self.spacing_m <= 50.0:
            raise ConfigError(f"loop spacing_m must be in [0.05, 50] m, got {self.spacing_m}")
        if self.n_poses is not None and self.n_poses < 2:
            raise ConfigError(f"loop n_poses must be >= 2, got {self.n_poses}")
        if not 0.0 <= self.max_offset_m <= 3.0:
            raise ConfigError(f"loop max_offset_m must be in [0, 3] m, got {self.max_offset_m}")


def loop_centerline(spec: LoopSpec, seed: int, step_m: float = 1.0) -> np.ndarray:
    """The loop's road centre line, ``(M, 2)`` float64, counter-clockwise, resampled every ``step_m``."""
    rng = np.random.default_rng([seed, 7001])
    theta = np.linspace(0.0, 2 * np.pi, 2048, endpoint=False)
    r = np.ones_like(theta)
    for k in range(2, 6):
        r += spec.wiggle / k * rng.uniform(-1, 1) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    r = np.clip(r, 0.45, None)
    aspect = rng.uniform(0.6, 1.0)
    pts = np.stack([r * np.cos(theta), aspect * r * np.sin(theta)], axis=1)
    seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    pts *= spec.length_m / seg.sum()
    return _resample_closed(pts, step_m)


def _resample_closed(pts: np.ndarray, step_m: float) -> np.ndarray:
    closed = np.vstack([pts, pts[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    n = max(int(round(s[-1] / step_m)), 8)
    q = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.stack([np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])], axis=1)


def loop(spec: LoopSpec | None = None, seed: int = 0, session: int = 0) -> Trajectory:
    """A procedural drive around the loop of ``seed``; ``session`` varies only the offsets and start."""
    spec = spec or LoopSpec()
    spec.validate()
    center = loop_centerline(spec, seed)
    M = len(center)
    L = spec.length_m
    total_m = spec.laps * L
    n = spec.n_poses if spec.n_poses is not None else max(int(total_m / spec.spacing_m), 2)
    rng = np.random.default_rng([seed, 7002, session])
    start = rng.uniform(0.0, L)
    s_drive = np.arange(n) * (total_m / n)
    lap = np.minimum((s_drive // L).astype(int), spec.laps - 1)
    s_in_lap = s_drive - lap * L
    forward = lap % 2 == 0
    s_loop = np.where(forward, start + s_in_lap, start - s_in_lap) % L
    # lateral offset: smooth per lap, within +-max_offset/2 (so passes are 0..max_offset apart)
    half = spec.max_offset_m / 2.0
    offset = np.zeros(n)
    for k in range(spec.laps):
        a = rng.uniform(-1, 1, 3)
        ph = rng.uniform(0, 2 * np.pi, 3)
        u = s_loop[lap == k] / L * 2 * np.pi
        o = a[0] * 0.5 + 0.3 * a[1] * np.sin(2 * u + ph[1]) + 0.2 * a[2] * np.sin(5 * u + ph[2])
        offset[lap == k] = half * np.clip(o, -1, 1)
    idx_f = s_loop / L * M
    i0 = np.floor(idx_f).astype(int) % M
    i1 = (i0 + 1) % M
    w = (idx_f - np.floor(idx_f))[:, None]
    p = (1 - w) * center[i0] + w * center[i1]
    tan = center[i1] - center[i0]
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    heading = np.where(forward[:, None], tan, -tan)
    normal_left = np.stack([-heading[:, 1], heading[:, 0]], axis=1)
    # driving on the right: offset measured to the left of the heading
    p = p + normal_left * offset[:, None]
    yaw = np.arctan2(heading[:, 1], heading[:, 0])
    z = _gentle_height(p, seed) + MOUNT_HEIGHT_M
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = road_attitude(lambda q: _gentle_height(q, seed), p, yaw)  # pitch and roll with the road
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = p[:, 0], p[:, 1], z
    speed_mps = 10.0
    times = s_drive / speed_mps
    route = np.concatenate([center, (_gentle_height(center, seed) + MOUNT_HEIGHT_M)[:, None]], axis=1)
    return Trajectory("loop", T, times, np.arange(n), np.eye(4),
                      {"length_m": L, "laps": spec.laps, "spacing_m": total_m / n, "route_seed": seed,
                       "start_m": float(start)}, route_xyz=route)


def road_attitude(height: Callable[[np.ndarray], np.ndarray], xy: np.ndarray, yaw_rad: np.ndarray,
                  half_base_m: float = 1.0) -> np.ndarray:
    """``(N, 3, 3)`` rotations of a car at ``xy`` heading ``yaw_rad`` on the ground ``height(xy)``.

    Pitch and roll are the road's slopes along and across the heading, by
    central differences ``half_base_m`` either side; ``R = Rz(yaw) Ry(-pitch)
    Rx(roll)``: nose up on an uphill road, left side up on a left-high slope.
    """
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], 1)
    h = half_base_m
    pitch = np.arctan((height(xy + h * fwd) - height(xy - h * fwd)) / (2 * h))
    roll = np.arctan((height(xy + h * left) - height(xy - h * left)) / (2 * h))
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, -sy * cr - cy * sp * sr, sy * sr - cy * sp * cr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, cy * cr - sy * sp * sr, -cy * sr - sy * sp * cr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = sp, cp * sr, cp * cr
    return R


def _gentle_height(xy: np.ndarray, seed: int) -> np.ndarray:
    """A smooth hilly height profile (a few metres over hundreds of metres), a function of position."""
    rng = np.random.default_rng([seed, 7003])
    z = np.zeros(len(xy))
    for _ in range(3):
        k = rng.normal(size=2)
        k *= 2 * np.pi / rng.uniform(200, 500) / np.linalg.norm(k)
        z += rng.uniform(0.3, 1.2) * np.sin(xy @ k + rng.uniform(0, 2 * np.pi))
    return z


def route_of(traj: Trajectory) -> np.ndarray:
    """``(M, 3)`` points along the road every ~1 m (the road the world is built around).

    The road centre line if the trajectory has one, else the drive itself; z is
    the sensor's height over the road (subtract the mount height for the ground).
    """
    if traj.route_xyz is not None:
        return traj.route_xyz
    p = traj.poses[:, :3, 3]
    seg = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < 1.0:
        return p[:1].copy()
    q = np.arange(0.0, s[-1], 1.0)
    return np.stack([np.interp(q, s, p[:, i]) for i in range(3)], axis=1)
