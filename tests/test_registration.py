"""Registration: the real KITTI 08 reverse loop, synthetic round trips, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.errors import ConfigError
from oreos.geometry import rot_z, se2_to_matrix, transform_points, wrap_deg, yaw_deg_of
from oreos.registration import (
    RegistrationConfig,
    downsample,
    fitness,
    initial_guess,
    prepare_source,
    prepare_target,
    register,
    register_points,
)

# Fine GICP between the two scans (see ../shared/data/README.md): 1500 in 720's LiDAR frame.
REF_T_M = np.array([-1.785, -1.713, 0.013])
REF_YAW_DEG = -148.62


def _kitti_pair(shared_data):
    from oreos.io.readers import read_scan

    seq = shared_data / "kitti" / "sequences" / "08" / "velodyne"
    return read_scan(seq / "000720.bin"), read_scan(seq / "001500.bin")


def _structured_scene(seed: int = 0, n: int = 30000) -> np.ndarray:
    """Ground plane, walls in several directions, poles: enough structure to pin x, y, yaw."""
    g = np.random.default_rng(seed)
    parts = []
    # ground
    xy = g.uniform(-30, 30, (n // 3, 2))
    parts.append(np.c_[xy, np.full(len(xy), -1.7) + g.normal(0, 0.01, len(xy))])
    # walls: x = 12 (y in -20..10), y = -9 (x in -15..20), a slanted wall, a box
    for (p0, p1) in [((12, -20), (12, 10)), ((-15, -9), (20, -9)), ((-20, 5), (-5, 20)), ((3, 6), (8, 6)), ((8, 6), (8, 9))]:
        t = g.uniform(0, 1, n // 10)
        xs = p0[0] + t * (p1[0] - p0[0])
        ys = p0[1] + t * (p1[1] - p0[1])
        zs = g.uniform(-1.7, 3.0, len(t))
        parts.append(np.c_[xs, ys, zs])
    # poles
    for cx, cy in [(5, -3), (-7, -2), (2, 14), (-12, -14)]:
        a = g.uniform(0, 2 * np.pi, 600)
        parts.append(np.c_[cx + 0.2 * np.cos(a), cy + 0.2 * np.sin(a), g.uniform(-1.7, 4.0, 600)])
    pts = np.concatenate(parts).astype(np.float32)
    return np.c_[pts, np.zeros(len(pts), np.float32)]


def test_initial_guess_is_planar_pose():
    T = initial_guess(1.0, -2.0, 90.0)
    np.testing.assert_allclose(T @ np.array([1.0, 0, 0, 1]), [1.0, -1.0, 0, 1], atol=1e-12)


def test_downsample_drops_nan_and_far_points():
    pts = np.array([[0, 0, 0], [0.1, 0, 0], [np.nan, 0, 0], [100.0, 0, 0], [5, 5, 0]], np.float32)
    out = downsample(pts, 1.0, max_range_m=80.0)
    assert out.dtype == np.float32 and out.shape == (2, 3)  # two voxels, NaN and the 100 m point gone
    assert np.isfinite(out).all()


def test_synthetic_round_trip_recovers_known_motion():
    scene = _structured_scene()
    T_true = se2_to_matrix(1.2, -0.8, 25.0)  # query pose in the map frame
    query = transform_points(scene, np.linalg.inv(T_true))  # the scene seen from the query pose
    cfg = RegistrationConfig()
    res = register_points(scene, query, initial_guess(0.0, 0.0, 20.0), cfg)  # 5 deg off, 1.4 m off
    assert res.converged
    np.testing.assert_allclose(res.T_target_source[:2, 3], [1.2, -0.8], atol=0.05)
    assert abs(wrap_deg(yaw_deg_of(res.T_target_source) - 25.0)) < 0.3
    assert res.fitness > 0.95
    assert res.num_source_points <= cfg.max_query_points


@pytest.mark.parametrize("method", ["gicp", "plane_icp"])
def test_other_methods_recover_motion(method):
    scene = _structured_scene(1)
    T_true = se2_to_matrix(-0.5, 0.7, -10.0)
    query = transform_points(scene, np.linalg.inv(T_true))
    res = register_points(scene, query, initial_guess(0, 0, -8.0), RegistrationConfig(method=method))
    np.testing.assert_allclose(res.T_target_source[:2, 3], [-0.5, 0.7], atol=0.05)
    assert abs(wrap_deg(yaw_deg_of(res.T_target_source) + 10.0)) < 0.3


def test_fitness_counts_inliers_by_hand():
    target = prepare_target(np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]] * 5, np.float64) + 0.0, downsampled=True)
    src = np.array([[0.2, 0, 0], [10, 0.5, 0], [3, 3, 0], [0, 12, 0]], np.float64)
    ratio, rmse = fitness(target, src, np.eye(4), inlier_distance_m=1.0)
    assert ratio == pytest.approx(0.5)  # 0.2 m and 0.5 m are inliers; 4.2 m and 2 m are not
    assert rmse == pytest.approx(np.sqrt((0.2**2 + 0.5**2) / 2))
    # moving the source by +0.3 m in x: distances 0.5, 0.58 -> still 2 inliers
    ratio2, _ = fitness(target, src, se2_to_matrix(-0.2, 0, 0), 1.0)
    assert ratio2 == pytest.approx(0.5)


def test_degenerate_input_gives_failed_result_not_crash():
    cfg = RegistrationConfig()
    target = prepare_target(_structured_scene(), cfg)
    empty = prepare_source(np.zeros((0, 4), np.float32), cfg)
    res = register(target, empty, np.eye(4), cfg)
    assert res.fitness == 0.0 and not res.converged and res.num_source_points == 0
    nan_scan = np.full((500, 4), np.nan, np.float32)
    res = register(target, prepare_source(nan_scan, cfg), np.eye(4), cfg)
    assert res.fitness == 0.0 and not res.converged


def test_bad_config_is_a_clear_error():
    with pytest.raises(ConfigError, match="method 'ndt' unknown"):
        RegistrationConfig(method="ndt")
    with pytest.raises(ConfigError, match="query_voxel_m must be > 0"):
        RegistrationConfig(query_voxel_m=0)
    with pytest.raises(ConfigError, match="prepared for 'vgicp'"):
        target = prepare_target(_structured_scene(), RegistrationConfig())
        register(target, prepare_source(_structured_scene(), RegistrationConfig(method="gicp")),
                 np.eye(4), RegistrationConfig(method="gicp"))


def test_kitti_08_reverse_loop_from_yaw_guess(shared_data):
    scan_720, scan_1500 = _kitti_pair(shared_data)
    cfg = RegistrationConfig()
    target = prepare_target(scan_720, cfg)
    source = prepare_source(scan_1500, cfg)
    for guess_deg in (-140.0, -155.0):
        res = register(target, source, rot_z(guess_deg), cfg)
        assert res.converged
        np.testing.assert_allclose(res.T_target_source[:3, 3], REF_T_M, atol=0.08)  # a few cm
        assert abs(wrap_deg(yaw_deg_of(res.T_target_source) - REF_YAW_DEG)) < 0.2
        assert res.fitness > 0.8


def test_kitti_08_reverse_loop_fails_from_identity(shared_data):
    """The reason the yaw estimate matters: from identity ICP lands far away, with a poor fitness."""
    scan_720, scan_1500 = _kitti_pair(shared_data)
    cfg = RegistrationConfig()
    target = prepare_target(scan_720, cfg)
    source = prepare_source(scan_1500, cfg)
    good = register(target, source, rot_z(-145.0), cfg)
    bad = register(target, source, np.eye(4), cfg)
    assert abs(wrap_deg(yaw_deg_of(bad.T_target_source) - REF_YAW_DEG)) > 90
    assert bad.fitness < good.fitness - 0.2


def _corridor(seed: int = 0, n: int = 20000) -> np.ndarray:
    """Two parallel walls along x and the ground: nothing pins x down."""
    g = np.random.default_rng(seed)
    xs = g.uniform(-40, 40, n)
    wall = np.where(g.random(n) < 0.5, -4.0, 4.0)
    zs = g.uniform(-1.7, 3.0, n)
    ground = np.c_[g.uniform(-40, 40, n // 2), g.uniform(-4, 4, n // 2), np.full(n // 2, -1.7)]
    pts = np.concatenate([np.c_[xs, wall, zs], ground]).astype(np.float32)
    return np.c_[pts, np.zeros(len(pts), np.float32)]


def test_slide_ratio_tells_a_pinned_pose_from_a_corridor():
    from oreos.registration import slide_ratio

    cfg = RegistrationConfig()
    for scene, pinned in ((_structured_scene(), True), (_corridor(), False)):
        target = prepare_target(scene, cfg)
        src = prepare_source(scene, cfg)
        pts = src.fitness_points if src.fitness_points is not None else src.points
        r = slide_ratio(target, pts, np.eye(4), 2.0, inlier_distance_m=cfg.inlier_distance_m)
        if pinned:
            assert r < 0.9, r  # walls in several directions: a 2 m slide loses inliers
        else:
            assert r > 0.95, r  # along the corridor the fit stays as good
    # the localizer refuses such an alignment with its own reason, never a pose
    from oreos.localization.localizer import LocalizerConfig, judge_alignment

    cfg_l = LocalizerConfig()
    assert judge_alignment(0.9, 0.5, np.eye(4), 3, 1, cfg_l, slide=1.01).startswith("the alignment on place 3 is not unique")
    assert judge_alignment(0.9, 0.5, np.eye(4), 3, 1, cfg_l, slide=0.6) == ""
    assert judge_alignment(0.9, 0.5, np.eye(4), 3, 1, cfg_l, slide=float("nan")) != ""
