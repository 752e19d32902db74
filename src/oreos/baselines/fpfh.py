"""FPFH + RANSAC (the paper's slow baseline), via Open3D.

Open3D is an optional extra (``pip install .[baselines]``; on a fresh Debian
machine it also needs ``apt-get install -y libusb-1.0-0``). It is imported
only when this method is built; without it :func:`require_open3d` raises a
:class:`~oreos.errors.ConfigError` that says how to install it.

As in the paper, FPFH + RANSAC does not retrieve places by itself: a place
method (LocNet++ by default, "LocNet++ + FR" in the paper's Fig. 4) gives the
candidate, then FPFH features of both (voxel-downsampled) scans are matched and
RANSAC estimates the full rigid transform, whose yaw and translation seed the
same ICP as every other method. When RANSAC finds fewer than ``min_inliers``
inlier correspondences the method gives no estimate (the paper's "recall"
column of Table II).

Stages: ``feature_extraction`` (downsampling, normals, FPFH of the query),
``ransac``; the map places' features are computed once per place, when first
needed, untimed (they would be part of the map in a deployment).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from oreos.baselines.base import Method, Retrieval
from oreos.errors import ConfigError
from oreos.geometry import wrap_deg, yaw_deg_of

log = logging.getLogger(__name__)


def require_open3d() -> Any:
    """Import Open3D or raise a clear error naming the optional extra."""
    try:
        import open3d  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ConfigError(
            "method 'fpfh' needs Open3D, an optional extra: pip install '.[baselines]' "
            f"(on Debian also apt-get install -y libusb-1.0-0); import failed: {exc}"
        ) from None
    return open3d


@dataclass(frozen=True)
class FpfhConfig:
    voxel_m: float = 1.0
    normal_radius_m: float = 2.0
    feature_radius_m: float = 5.0
    max_range_m: float = 60.0
    ransac_distance_m: float = 1.5
    max_iterations: int = 100_000
    confidence: float = 0.999
    min_inliers: int = 10
    seed: int = 0


@dataclass
class FpfhDescriptor:
    place: Any
    """The place method's descriptor."""
    cloud: Any
    """open3d PointCloud, downsampled, with normals."""
    feature: Any
    """open3d Feature (33 x N)."""
    poses: dict[int, np.ndarray | None] = field(default_factory=dict)
    """RANSAC results against map places already tried (map index -> T or None)."""


def fpfh_features(points: np.ndarray, cfg: FpfhConfig) -> tuple[Any, Any]:
    """Downsample, estimate normals and compute FPFH: (open3d PointCloud, Feature)."""
    o3d = require_open3d()
    xyz = np.asarray(points, dtype=np.float64)[:, :3]
    r = np.linalg.norm(xyz, axis=1)
    xyz = xyz[(r < cfg.max_range_m) & np.isfinite(r)]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pcd = pcd.voxel_down_sample(cfg.voxel_m)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.normal_radius_m, max_nn=30))
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=cfg.feature_radius_m, max_nn=100)
    )
    return pcd, feat


def ransac_pose(query: tuple[Any, Any], target: tuple[Any, Any], cfg: FpfhConfig) -> tuple[np.ndarray, int]:
    """RANSAC on FPFH matches: (T_target_query 4x4, number of inliers)."""
    o3d = require_open3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(cfg.seed)
    result = reg.registration_ransac_based_on_feature_matching(
        query[0], target[0], query[1], target[1],
        True,
        cfg.ransac_distance_m,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(cfg.ransac_distance_m)],
        reg.RANSACConvergenceCriteria(cfg.max_iterations, cfg.confidence),
    )
    return np.asarray(result.transformation, dtype=np.float64), len(result.correspondence_set)


class FpfhRansacMethod(Method):
    """Place retrieval by ``place_method``, yaw and pose by FPFH + RANSAC."""

    has_yaw = True

    def __init__(self, place_method: Method, config: FpfhConfig | None = None, *, name: str = "fpfh") -> None:
        super().__init__()
        require_open3d()
        self.name = name
        self.config = config or FpfhConfig()
        self.place_method = place_method
        self._load_points: Callable[[int], np.ndarray] | None = None
        self._map_features: dict[int, tuple[Any, Any]] = {}

    def describe(self, points: np.ndarray) -> FpfhDescriptor:
        place = self.place_method.describe(points)
        with self.timer("feature_extraction"):
            cloud, feat = fpfh_features(points, self.config)
        return FpfhDescriptor(place, cloud, feat)

    def describe_map(self, points: np.ndarray) -> Any:
        return self.place_method.describe_map(points)

    def reset_timers(self) -> None:
        self.timer.reset()
        self.place_method.reset_timers()

    def timings_ms(self) -> dict[str, float]:
        """One table row: the place method's stage medians plus FPFH's and RANSAC's (summed where a stage is shared)."""
        out = dict(self.place_method.timer.medians_ms())
        for stage, ms in self.timer.medians_ms().items():
            out[stage] = out.get(stage, 0.0) + ms
        return out

    def descriptor_bytes(self, descriptor: Any) -> int | None:
        """The place method's descriptor; the FPFH features of a place (33 floats per downsampled point) come on top."""
        return self.place_method.descriptor_bytes(descriptor)

    def build_map(self, descriptors: Sequence[Any], load_points: Callable[[int], np.ndarray]) -> None:
        places = [d.place if isinstance(d, FpfhDescriptor) else d for d in descriptors]
        self.place_method.build_map(places, load_points)
        self._load_points = load_points
        self._map_features.clear()

    def retrieve(self, query: FpfhDescriptor, k: int) -> Retrieval:
        return self.place_method.retrieve(query.place, k)

    def _map_feature(self, map_index: int) -> tuple[Any, Any]:
        if map_index not in self._map_features:
            if self._load_points is None:
                raise ConfigError("build_map() must run before estimating a pose")
            self._map_features[map_index] = fpfh_features(self._load_points(map_index), self.config)
        return self._map_features[map_index]

    def estimate_pose(self, query: FpfhDescriptor, map_index: int) -> np.ndarray | None:
        if map_index not in query.poses:
            target = self._map_feature(map_index)
            with self.timer("ransac"):
                T, inliers = ransac_pose((query.cloud, query.feature), target, self.config)
            query.poses[map_index] = T if inliers >= self.config.min_inliers else None
        return query.poses[map_index]

    def estimate_yaw(self, query: FpfhDescriptor, map_index: int) -> float | None:
        T = self.estimate_pose(query, map_index)
        return None if T is None else float(wrap_deg(yaw_deg_of(T)))
