"""Scan-to-scan registration with small_gicp: the metric refinement of a place match.

A map place is prepared once, on its first use as a candidate
(:func:`prepare_target`, about 5-10 ms): its downsampled cloud gets
covariances, a Gaussian voxel map (VGICP) or a kd-tree (GICP /
point-to-plane), and a kd-tree for the fitness. The covariances (kNN, about
two thirds of the time) a map stores and hands back
(:mod:`oreos.registration.covariances`); the rest small_gicp 1.0.1 (the newest
release) builds only from a cloud, with nothing to load a saved voxel map or
kd-tree. The localizer keeps prepared
places in a cache bounded in bytes (:attr:`PreparedTarget.nbytes`). A query is prepared
once per localization (:func:`prepare_source`: strided subsampling, a voxel
grid, a cap on the point count, covariances) and can then be aligned against
several candidates and yaw hypotheses cheaply (:func:`register`).

Frames: ``T_target_source`` maps source (query) points into the target (map
place) frame, ``p_target = T p_source``. The initial guess of a query at yaw
``delta`` in a place's frame is :func:`initial_guess` ``(0, 0, delta)``.

The fitness is the share of the downsampled, non-ground source points whose
nearest target point lies within ``inlier_distance_m`` after alignment,
measured independently of the solver's own inlier count, so that every
method is judged by the same number. Ground points are left out of it
because a flat ground matches at any wrong pose (with them, a scan of
another street reached a fitness of 0.85 in a synthetic test).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import small_gicp

from oreos.errors import ConfigError
from oreos.geometry import se2_to_matrix
from oreos.registration.config import _SOLVER_NAME, RegistrationConfig
from oreos.registration.covariances import cloud_with_covariances, covariances_from_normals
from oreos.registration.memory import TARGET_BYTES_PER_POINT
from oreos.registration.points import _finite_xyz, downsample, ground_mask

log = logging.getLogger(__name__)


@dataclass
class PreparedTarget:
    """A map place ready for registration (built once, reused for every query)."""

    points: np.ndarray
    """(N, 3) float32 downsampled points in the place's sensor frame."""
    method: str
    tree: small_gicp.KdTree
    cloud: small_gicp.PointCloud | None = field(default=None, repr=False)
    voxelmap: small_gicp.GaussianVoxelMap | None = field(default=None, repr=False)

    @property
    def size(self) -> int:
        return int(self.points.shape[0])

    @property
    def nbytes(self) -> int:
        """Estimated memory held (see :data:`TARGET_BYTES_PER_POINT`), what the localizer's cache counts."""
        return max(1, self.size) * TARGET_BYTES_PER_POINT


@dataclass
class PreparedSource:
    """A query cloud ready for registration against any number of targets."""

    points: np.ndarray
    """(M, 3) float64 downsampled points used for alignment."""
    cloud: small_gicp.PointCloud = field(repr=False)
    fitness_points: np.ndarray | None = None
    """The points the fitness is measured on: the non-ground ones (see :func:`ground_mask`)."""

    @property
    def size(self) -> int:
        return int(self.points.shape[0])


@dataclass
class RegistrationResult:
    """Outcome of one alignment."""

    T_target_source: np.ndarray
    """4x4 float64, maps source points into the target frame."""
    fitness: float
    """Share of source points with a target point within ``inlier_distance_m`` (0..1)."""
    rmse_m: float
    """RMS distance of the inliers (nan without inliers)."""
    iterations: int
    converged: bool
    num_source_points: int
    num_target_points: int
    time_ms: float


def initial_guess(x_m: float = 0.0, y_m: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """The 4x4 initial ``T_target_source`` of a planar guess."""
    return se2_to_matrix(x_m, y_m, yaw_deg)


def prepare_target(
    points: np.ndarray,
    config: RegistrationConfig | None = None,
    *,
    downsampled: bool = False,
    normals: np.ndarray | None = None,
) -> PreparedTarget:
    """Covariances, kd-tree and (VGICP) voxel map of a map place's cloud.

    ``points`` are raw scan points unless ``downsampled`` says they already
    went through :func:`downsample` (as a map's stored clouds have). ``normals``: the covariances a map stores
    of these points (:func:`~oreos.registration.covariances.stored_normals`, made with this config's
    ``num_neighbors``), used instead of estimating them (GICP / VGICP; about two thirds of the preparation).
    """
    cfg = config or RegistrationConfig()
    if downsampled:
        xyz = _finite_xyz(points, np.inf)
    else:
        xyz = downsample(points, cfg.map_voxel_m, max_range_m=cfg.max_range_m).astype(np.float64)
    stored = None
    if normals is not None and cfg.method in ("vgicp", "gicp") and len(normals) == len(xyz) >= cfg.num_neighbors:
        stored = cloud_with_covariances(xyz, covariances_from_normals(normals))
    cloud = small_gicp.PointCloud(xyz) if stored is None else stored
    # a kd-tree over the bare points (its own copy of them, in the same order): it finds the cloud's neighbours
    # for the covariances as one over the cloud would (the same indices: bit for bit the same covariances and
    # voxel map), and it is the fitness's tree too, without keeping the cloud's covariances alive; VGICP needs
    # only the voxel map (one kd-tree build a place instead of two: about 1 of 11 ms)
    tree = small_gicp.KdTree(xyz if cfg.method == "vgicp" else cloud, num_threads=cfg.num_threads)
    voxelmap = None
    if len(xyz) >= cfg.num_neighbors:
        if cfg.method in ("vgicp", "gicp") and stored is None:
            small_gicp.estimate_covariances(cloud, tree, num_neighbors=cfg.num_neighbors, num_threads=cfg.num_threads)
        elif cfg.method == "plane_icp":
            small_gicp.estimate_normals(cloud, tree, num_neighbors=cfg.num_neighbors, num_threads=cfg.num_threads)
        if cfg.method == "vgicp":
            voxelmap = small_gicp.GaussianVoxelMap(cfg.vgicp_voxel_m)
            voxelmap.insert(cloud)
    return PreparedTarget(
        points=xyz.astype(np.float32),
        method=cfg.method,
        tree=tree,
        cloud=None if cfg.method == "vgicp" else cloud,
        voxelmap=voxelmap,
    )


def prepare_source(points: np.ndarray, config: RegistrationConfig | None = None) -> PreparedSource:
    """Downsample a query scan (stride, voxel grid, random cap) and estimate covariances.

    Deterministic for a given scan and ``config.seed``.
    """
    cfg = config or RegistrationConfig()
    pts_in = np.asarray(points)
    stride = max(1, len(pts_in) // cfg.query_raw_points)
    xyz = _finite_xyz(pts_in[::stride] if stride > 1 else pts_in, cfg.max_range_m)
    if len(xyz) == 0:
        return PreparedSource(points=np.zeros((0, 3)), cloud=small_gicp.PointCloud(np.zeros((0, 3))))
    cloud = small_gicp.voxelgrid_sampling(xyz, cfg.query_voxel_m, num_threads=1)
    pts = cloud.points()[:, :3]
    if len(pts) > cfg.max_query_points:
        rng = np.random.default_rng(cfg.seed)
        keep = np.sort(rng.choice(len(pts), cfg.max_query_points, replace=False))
        pts = pts[keep]
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    cloud = small_gicp.PointCloud(pts)
    if len(pts) >= cfg.num_neighbors:
        if cfg.method in ("vgicp", "gicp"):
            small_gicp.estimate_covariances(cloud, num_neighbors=cfg.num_neighbors, num_threads=cfg.num_threads)
        elif cfg.method == "plane_icp":
            small_gicp.estimate_normals(cloud, num_neighbors=cfg.num_neighbors, num_threads=cfg.num_threads)
    fit_pts = pts
    if cfg.fitness_ignores_ground:
        above = ~ground_mask(pts, cfg.ground_clearance_m)
        if above.sum() >= 50:
            fit_pts = np.ascontiguousarray(pts[above])
    return PreparedSource(points=pts, cloud=cloud, fitness_points=fit_pts)


def fitness(
    target: PreparedTarget,
    source_points: np.ndarray,
    T_target_source: np.ndarray,
    inlier_distance_m: float,
    num_threads: int = 1,
) -> tuple[float, float]:
    """(inlier ratio, inlier RMSE in m) of ``source_points`` moved by ``T`` against ``target``."""
    if len(source_points) == 0 or target.size == 0:
        return 0.0, float("nan")
    moved = source_points[:, :3] @ T_target_source[:3, :3].T + T_target_source[:3, 3]
    _, sq = target.tree.batch_nearest_neighbor_search(np.ascontiguousarray(moved), num_threads=num_threads)
    sq = np.asarray(sq, dtype=np.float64)
    inl = sq < inlier_distance_m * inlier_distance_m
    n_in = int(inl.sum())
    rmse = float(np.sqrt(sq[inl].mean())) if n_in else float("nan")
    return n_in / len(source_points), rmse


def slide_ratio(
    target: PreparedTarget,
    source_points: np.ndarray,
    T_target_source: np.ndarray,
    shift_m: float,
    *,
    directions: int = 6,
    max_points: int = 150,
    inlier_distance_m: float = 0.6,
) -> float:
    """How unique an alignment is: the best fitness of the pose slid by ``shift_m`` (in ``directions``
    horizontal directions 30 deg apart, both ways) over its own fitness, on an evenly strided subset of
    the points (150: about 0.5 ms).

    About 0.4-0.85 for a right alignment (the scene pins the pose down); about 1 where the pose can slide
    (a straight street seen only near by, e.g. a scan cropped at 30 m): ICP's answer there is one point of
    a ridge, possibly metres from the truth.
    """
    pts = np.asarray(source_points)
    if len(pts) == 0 or target.size == 0:
        return float("nan")
    pts = pts[:: max(1, len(pts) // max_points), :3].astype(np.float64)
    T = np.asarray(T_target_source, dtype=np.float64)
    moved = pts @ T[:3, :3].T + T[:3, 3]
    angles = np.pi * np.arange(directions) / directions
    steps = np.c_[np.cos(angles), np.sin(angles), np.zeros(directions)] * shift_m
    shifts = np.concatenate([np.zeros((1, 3)), steps, -steps])  # the pose itself, then slid both ways
    # one batched search for the pose and its 2 x directions slides (in the place's horizontal plane)
    query = np.ascontiguousarray((moved[None] + shifts[:, None]).reshape(-1, 3))
    _, sq = target.tree.batch_nearest_neighbor_search(query, num_threads=1)
    inliers = (np.asarray(sq, dtype=np.float64).reshape(len(shifts), len(pts))
               < inlier_distance_m * inlier_distance_m).sum(axis=1)
    if inliers[0] == 0:
        return float("nan")
    return float(inliers[1:].max() / inliers[0])


def register(
    target: PreparedTarget,
    source: PreparedSource,
    init_T_target_source: np.ndarray | None = None,
    config: RegistrationConfig | None = None,
) -> RegistrationResult:
    """Refine ``init_T_target_source`` (4x4) by aligning ``source`` to ``target``."""
    cfg = config or RegistrationConfig()
    if target.method != cfg.method:
        raise ConfigError(f"target was prepared for {target.method!r}, config asks for {cfg.method!r}")
    init = np.eye(4) if init_T_target_source is None else np.asarray(init_T_target_source, dtype=np.float64)
    t0 = time.perf_counter()
    if source.size < cfg.num_neighbors or target.size < cfg.num_neighbors:
        return RegistrationResult(init.copy(), 0.0, float("nan"), 0, False, source.size, target.size,
                                  1e3 * (time.perf_counter() - t0))
    common = dict(
        max_correspondence_distance=cfg.max_correspondence_m,
        num_threads=cfg.num_threads,
        max_iterations=cfg.max_iterations,
        rotation_epsilon=cfg.rotation_epsilon_rad,
        translation_epsilon=cfg.translation_epsilon_m,
    )
    if cfg.method == "vgicp":
        assert target.voxelmap is not None
        res = small_gicp.align(target.voxelmap, source.cloud, init, **common)
    else:
        assert target.cloud is not None
        res = small_gicp.align(target.cloud, source.cloud, target.tree, init,
                               registration_type=_SOLVER_NAME[cfg.method], **common)
    T = np.array(res.T_target_source, dtype=np.float64)
    fit_pts = source.points if source.fitness_points is None else source.fitness_points
    fit, rmse = fitness(target, fit_pts, T, cfg.inlier_distance_m, cfg.num_threads)
    return RegistrationResult(
        T_target_source=T,
        fitness=fit,
        rmse_m=rmse,
        iterations=int(res.iterations),
        converged=bool(res.converged),
        num_source_points=source.size,
        num_target_points=target.size,
        time_ms=1e3 * (time.perf_counter() - t0),
    )


def register_points(
    target_points: np.ndarray,
    source_points: np.ndarray,
    init_T_target_source: np.ndarray | None = None,
    config: RegistrationConfig | None = None,
) -> RegistrationResult:
    """One-shot :func:`register` of two raw scans (prepares both)."""
    cfg = config or RegistrationConfig()
    return register(prepare_target(target_points, cfg), prepare_source(source_points, cfg), init_T_target_source, cfg)
