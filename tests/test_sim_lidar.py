"""The simulated LiDAR: beam pattern, no sky returns, ego removed, noise and intensity in range."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.errors import SensorError
from oreos.sensors import get_sensor
from oreos.sim.beams import LidarParams
from oreos.sim.lidar import cast_scan
from oreos.sim.parts import Parts
from oreos.sim.scenes import SceneCache
from oreos.sim.trajectory import LoopSpec, loop
from oreos.sim.world import World, WorldConfig

AZ = 400  # fewer azimuth samples keep the tests fast


@pytest.fixture(scope="module")
def drive():
    traj = loop(LoopSpec(length_m=240, laps=1, n_poses=30), seed=2)
    world = World(traj.route_xyz, WorldConfig(seed=3))
    return traj, world


_CACHES: dict = {}


def _scan(world, T, sensor="hdl64", parts=None, seed=0):
    p = LidarParams.from_sensor(sensor, AZ)
    key = (id(world), parts is None)
    if key not in _CACHES:  # tile meshes are the slow part: share them between tests
        _CACHES[key] = SceneCache(world, world.static if parts is None else parts, 80.0)
    return cast_scan(_CACHES[key], T, p, np.random.default_rng(seed)), p


def _elevations_from_origins(points, params):
    """Elevation of every point seen from its laser's origin (two candidate blocks)."""
    offs = np.unique(np.asarray(params.beam_z_offsets_m))
    best = np.full(len(points), np.inf)
    beams = np.asarray(params.elevations_deg)
    for off in offs:
        q = points[:, :3] - [0, 0, off]
        el = np.degrees(np.arcsin(q[:, 2] / np.linalg.norm(q, axis=1)))
        cand = beams[np.isclose(np.asarray(params.beam_z_offsets_m), off)]
        best = np.minimum(best, np.abs(el[:, None] - cand[None, :]).min(1))
    return best


@pytest.mark.parametrize("sensor", ["hdl64", "hdl32"])
def test_returns_lie_on_the_beams(drive, sensor):
    traj, world = drive
    pts, p = _scan(world, traj.poses[3], sensor)
    assert len(pts) > 0.5 * p.n_beams * AZ
    # range noise and foliage scatter act along the ray: directions stay exactly on the beams
    assert np.all(_elevations_from_origins(pts, p) < 0.01)
    assert np.allclose(np.asarray(p.elevations_deg), get_sensor(sensor).beam_elevations(), atol=1e-5)
    assert pts.dtype == np.float32 and pts.shape[1] == 4


def test_no_sky_and_no_ego_points(drive):
    traj, world = drive
    # bare ground, sensor pitched up 30 deg: the rays that rise more than 5 deg all go to the sky
    T = traj.poses[5].copy()
    c, s_ = np.cos(np.radians(30)), np.sin(np.radians(30))
    T[:3, :3] = T[:3, :3] @ np.array([[c, 0, -s_], [0, 1, 0], [s_, 0, c]])
    up, p = _scan(world, T, parts=Parts.empty())
    d_world = (up[:, :3] - [0, 0, 0.13]) @ T[:3, :3].T
    el_world = np.degrees(np.arcsin(d_world[:, 2] / np.linalg.norm(d_world, axis=1)))
    assert len(up) > 1000 and np.all(el_world < 5.0)
    assert len(up) < 0.75 * p.n_beams * AZ  # many rays found no return
    pts, p = _scan(world, traj.poses[5], parts=Parts.empty())
    assert len(pts) > 0
    for x0, x1, y0, y1, z0, z1 in p.ego_boxes_m:
        inside = ((pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 1] > y0) & (pts[:, 1] < y1)
                  & (pts[:, 2] > z0) & (pts[:, 2] < z1))
        assert not inside.any()
    r = np.linalg.norm(pts[:, :3], axis=1)
    assert r.min() > p.min_range_m - 0.3 and r.max() < p.max_range_m + 0.5
    assert np.all((pts[:, 3] >= 0) & (pts[:, 3] < 1))
    # ground under the sensor at the mount height
    near = np.hypot(pts[:, 0], pts[:, 1]) < 4.5  # the road around the car
    assert near.sum() > 50
    assert abs(np.median(pts[near, 2]) + p.mount_height_m) < 0.1


def test_same_rng_same_scan_other_rng_other_noise(drive):
    traj, world = drive
    a, _ = _scan(world, traj.poses[1], seed=4)
    b, _ = _scan(world, traj.poses[1], seed=4)
    c, _ = _scan(world, traj.poses[1], seed=5)
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_sensor_errors():
    with pytest.raises(SensorError, match="azimuth_samples"):
        LidarParams.from_sensor("hdl64", 3)
    with pytest.raises(SensorError, match="unknown sensor"):
        LidarParams.from_sensor("nope")


# ------------------------------------------------------------------ LiDARs without rings (issue 28)
@pytest.mark.parametrize(("name", "span_az"), [("avia", 70.4), ("mid360", 360.0)])
def test_a_pattern_scan_lies_in_its_field_of_view_and_never_repeats(drive, name, span_az):
    from oreos.sim.patterns import pattern_rays

    traj, world = drive
    s = get_sensor(name)
    p = LidarParams.from_sensor(name)
    assert p.pattern == s.scan_pattern and p.points_per_frame == round(s.points_per_s * s.frame_s)
    a, _ = _scan(world, traj.poses[3], name, seed=0)
    b, _ = _scan(world, traj.poses[3], name, seed=1)
    for pts in (a, b):
        r = np.linalg.norm(pts[:, :3], axis=1)
        az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
        el = np.degrees(np.arcsin(pts[:, 2] / r))
        assert np.all((az >= s.azimuth_min_deg - 0.01) & (az <= s.azimuth_max_deg + 0.01))
        assert np.all((el >= s.fov_down_deg - 0.5) & (el <= s.fov_up_deg + 0.5))  # (range noise moves a point)
        assert 0.2 * p.points_per_frame < len(pts) < p.points_per_frame  # sky and dropout give no return
        assert np.ptp(az) > 0.95 * span_az
    # the same pose, another start on the pattern: no direction of one scan is another's
    da = pattern_rays(p.pattern, 2000, p.points_per_s, p.pattern_fov_deg, 10.0)
    db = pattern_rays(p.pattern, 2000, p.points_per_s, p.pattern_fov_deg, 10.0 + s.frame_s)
    assert np.min(np.linalg.norm(da[:, None] - db[None, :2000:7], axis=-1)) > 1e-6
    assert not np.array_equal(a[:100, :3], b[:100, :3])


def test_a_longer_frame_covers_more_of_the_avias_field_of_view():
    """The non-repetitive pattern accumulates: 4 frames' rays fill far more 0.2-deg cells of the view than one."""
    from oreos.sim.patterns import pattern_rays

    p = LidarParams.from_sensor("avia")

    def cells(n: int) -> int:
        d = pattern_rays(p.pattern, n, p.points_per_s, p.pattern_fov_deg, 3.0)
        az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        el = np.degrees(np.arcsin(d[:, 2]))
        return len(np.unique(np.floor(az / 0.2).astype(int) * 10_000 + np.floor(el / 0.2).astype(int)))

    one, four = cells(p.points_per_frame), cells(4 * p.points_per_frame)
    assert four > 1.8 * one
    assert p.points_per_frame == 24_000  # 240,000 points/s at 10 Hz (the Avia's datasheet)
