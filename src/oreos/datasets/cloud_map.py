"""A prebuilt point-cloud map and a trajectory as a dataset: the scan of each pose rendered from the map.

For users who already have a map of an area (a ``.pcd`` / ``.ply`` / ``.npy`` /
KITTI ``.bin`` cloud from their SLAM, in a local world frame) and the poses
of the places they want (a KITTI or TUM poses file, ``T_world_lidar``).
Each pose's scan is made the way the sensor would see the map from there:

1. crop: the map's points within the sensor's range of the pose (a k-d tree
   on x, y, built once);
2. move them into the place's LiDAR frame;
3. render with the sensor model: points outside the vertical field of view
   are dropped, and of the points falling into one range-image pixel only
   the nearest is kept (what hides behind a wall is not seen), one point a
   pixel, so the place looks like a scan of that sensor.

A sparse map (voxel-filtered to tens of centimetres) lets far points show
through the gaps of near surfaces; the denser the map, the closer the
rendered scan is to a real one.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError, ScanReadError
from oreos.io.readers import DEFAULT_MIN_POINTS, read_scan
from oreos.sensors.presets import SensorPreset
from oreos.sensors.lookup import get_sensor

log = logging.getLogger(__name__)


def render_scan(cloud_lidar: np.ndarray, sensor: SensorPreset) -> np.ndarray:
    """The points of ``cloud_lidar`` (``(N, 4)``, in the LiDAR frame) that ``sensor`` sees: within its range
    and vertical field of view, the nearest of each range-image pixel; ``(M, 4)`` float32, far pixels first."""
    from oreos.sensors.projection import _pixel_coordinates  # the pixels of oreos.sensors.projection.project, exactly

    pts = np.asarray(cloud_lidar, dtype=np.float32)
    xyz = pts[:, :3].astype(np.float64)
    r = np.linalg.norm(xyz, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        el = np.degrees(np.arcsin(np.clip(xyz[:, 2] / r, -1.0, 1.0)))
    pts = pts[(r > max(sensor.min_range_m, 0.3)) & (el <= sensor.fov_up_deg) & (el >= sensor.fov_down_deg)]
    flat, r, keep = _pixel_coordinates(pts, sensor)  # drops what is beyond the range
    pts = pts[keep]
    order = np.lexsort((r, flat))  # by pixel, nearest first
    first = np.ones(len(order), dtype=bool)
    first[1:] = flat[order][1:] != flat[order][:-1]
    return np.ascontiguousarray(pts[order[first]])


class CloudMapDataset(ScanDataset):
    """Scans rendered from a point-cloud map at each pose of a poses file; see the module docstring."""

    def __init__(self, cloud: str | Path, poses_file: str | Path, *, sensor: str | SensorPreset | None = None,
                 min_points: int = DEFAULT_MIN_POINTS) -> None:
        from scipy.spatial import cKDTree

        from oreos.datasets.folder import read_poses_file

        cloud, poses_file = Path(cloud), Path(poses_file)
        preset = get_sensor(sensor or "hdl64")
        try:
            self.cloud = read_scan(cloud, min_points=min_points)
        except ScanReadError as exc:
            raise DatasetError(f"the map cloud: {exc}") from None
        self.poses, self.times_s = read_poses_file(poses_file)
        self.root = cloud
        self.name = f"cloud-{cloud.stem}"
        self.sensor = sensor or "hdl64"  # a preset's name, a sensor file's path or a preset: what get_sensor takes
        self.sensor_preset = preset
        self.min_points = min_points
        self.frame_ids = list(range(len(self.poses)))
        self.paths = [cloud] * len(self.poses)
        self._tree = cKDTree(self.cloud[:, :2].astype(np.float64))
        log.info("%s: %d map points, %d poses from %s", cloud, len(self.cloud), len(self.poses), poses_file)

    def label(self, index: int) -> str:
        return f"{self.root}@pose{self.frame_ids[index]}"

    def read_points(self, index: int) -> np.ndarray:
        """The scan of pose ``index``: the map cropped around it, in its LiDAR frame, rendered (see the module)."""
        T = self.poses[index]
        near = self._tree.query_ball_point(T[:2, 3], r=self.sensor_preset.max_range_m)
        part = self.cloud[np.asarray(near, dtype=np.int64)]
        R, t = T[:3, :3], T[:3, 3]
        local = part.copy()
        local[:, :3] = ((part[:, :3].astype(np.float64) - t) @ R).astype(np.float32)  # R^T (p - t), row-wise
        scan = render_scan(local, self.sensor_preset)
        if len(scan) < self.min_points:
            raise ScanReadError(f"{self.label(index)}: the map holds only {len(scan)} points the sensor would see "
                                f"from this pose, fewer than {self.min_points} (a pose outside the map?)")
        return scan

