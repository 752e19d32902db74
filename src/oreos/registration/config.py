"""What the refinement does: the registration method and its parameters (:class:`RegistrationConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.errors import ConfigError

METHODS: tuple[str, ...] = ("vgicp", "gicp", "plane_icp", "icp")
"""Registration methods: voxelized GICP (default, fastest and widest basin
measured here), GICP, point-to-plane ICP, point-to-point ICP."""

_SOLVER_NAME = {"gicp": "GICP", "plane_icp": "PLANE_ICP", "icp": "ICP"}


@dataclass(frozen=True)
class RegistrationConfig:
    """Parameters of the refinement; the defaults are tuned on KITTI HDL-64E scans.

    On the KITTI 08 reverse loop (frames 720/1500) these defaults converge
    from yaw guesses -140 .. -160 deg to within about 1 cm and 0.02 deg of
    the fine GICP reference (a few cm, < 0.1 deg), in about 6 ms with the query preparation, 1 thread.
    """

    method: str = "vgicp"
    map_voxel_m: float = 0.75
    """Voxel size of a map place's cloud (applied by :func:`prepare_target` on raw points)."""
    query_voxel_m: float = 1.0
    """Voxel size of the query cloud."""
    query_raw_points: int = 12_000
    """The query is strided down to about this many raw points before the voxel grid."""
    max_query_points: int = 1_500
    """At most this many query points after the voxel grid (a seeded random subset)."""
    vgicp_voxel_m: float = 1.0
    """Voxel size of the Gaussian voxel map (VGICP only)."""
    num_neighbors: int = 10
    """Neighbours for covariance / normal estimation."""
    max_correspondence_m: float = 2.0
    max_iterations: int = 30
    rotation_epsilon_rad: float = 0.1 * np.pi / 180.0
    translation_epsilon_m: float = 5e-3
    """5 mm: with 1 mm VGICP can oscillate between voxel boundaries and never report convergence."""
    inlier_distance_m: float = 0.6
    """A source point is an inlier if its nearest target point is closer than this."""
    fitness_ignores_ground: bool = True
    """Measure the fitness on non-ground query points only: the ground plane matches anywhere."""
    ground_clearance_m: float = 0.3
    """Points less than this above the estimated ground height count as ground."""
    max_range_m: float = 80.0
    """Points farther than this from the sensor are ignored (both sides)."""
    num_threads: int = 1
    """Threads of small_gicp. 1 by default: on this shared 2-core machine its OpenMP threads spin
    against other processes (measured: VGICP median 424 ms with 2 threads vs 10 ms with 1 under
    load 12; about 2.4 vs 3 ms idle)."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"registration method {self.method!r} unknown; choose one of: {', '.join(METHODS)}")
        for name in ("map_voxel_m", "query_voxel_m", "vgicp_voxel_m", "max_correspondence_m",
                     "inlier_distance_m", "max_range_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"registration {name} must be > 0, got {getattr(self, name)}")
        if self.max_iterations < 1 or self.num_threads < 1 or self.num_neighbors < 3:
            raise ConfigError("registration max_iterations and num_threads must be >= 1, num_neighbors >= 3")
