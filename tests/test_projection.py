"""Spherical projection: the OverlapNet oracle, the column convention, yaw = column roll."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.errors import SensorError
from oreos.geometry import rotate_points_yaw
from oreos.io.readers import read_scan
from oreos.sensors.projection import EMPTY, from_uint16, normalize_range, project, rotate_image, shift_to_yaw, to_uint16, yaw_to_shift
from oreos.sensors import SENSORS, get_sensor


@pytest.mark.parametrize("frame", ["000000", "000001"])
def test_overlapnet_oracle_exact(shared_data, frame):
    pts = read_scan(shared_data / f"kitti/sequences/00/velodyne/{frame}.bin")
    ref = np.load(shared_data / f"overlapnet_range/depth/{frame}.npy")
    img = project(pts, "overlapnet")
    assert img.dtype == np.float32 and img.shape == ref.shape == (64, 900)
    assert np.array_equal(img, ref)  # same empty pixels, same values, bit for bit


def test_hand_computed_pixels():
    s = get_sensor("overlapnet")
    # straight ahead at the horizon -> column cols/2; elevation 0 -> row (1 - 25/28) * 64 = 6.857 -> 6
    # straight left (+y) -> azimuth +90 -> column 0.5 * (1 - 0.5) * 900 = 225
    pts = np.array([[10, 0, 0, 0.5], [0, 20, 0, 0.7], [5, 0, 0, 0.9]], dtype=np.float32)
    img = project(pts, s, with_intensity=True)
    assert img[0, 6, 450] == pytest.approx(5.0)  # nearest of the two forward points wins
    assert img[1, 6, 450] == pytest.approx(0.9)  # ...and its intensity
    assert img[0, 6, 225] == pytest.approx(20.0)
    assert (img[0] != EMPTY).sum() == 2


def test_range_gate_and_fill():
    pts = np.array([[60, 0, 0, 1], [0, 0, 0, 1]], dtype=np.float32)  # beyond 50 m, and at the origin
    img = project(pts, "overlapnet")
    assert (img == EMPTY).all()


@pytest.mark.parametrize("sensor", ["hdl64", "overlapnet", "os1-64"])
@pytest.mark.parametrize("k", [1, 7, 225, 450, 899])
def test_yaw_rotation_is_column_roll(sensor, k):
    s = get_sensor(sensor)
    g = np.random.default_rng(k)
    # points at column centres (away from bin edges, where float rounding could flip a bin)
    cols = g.integers(0, s.cols, 4000)
    az = np.pi * (1 - 2 * (cols + 0.5) / s.cols)
    rows = g.integers(0, s.rows, 4000)
    el = np.radians(s.fov_up_deg) - (rows + 0.5) / s.rows * np.radians(s.fov_deg)
    r = g.uniform(2, 40, 4000)
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el), g.random(4000)], 1)
    pts = pts.astype(np.float32)
    yaw = k * 360.0 / s.cols
    rotated = rotate_points_yaw(pts, yaw)
    img = project(pts, s)
    img_rot = project(rotated, s)
    # same pixels filled; ranges equal up to the float32 rounding of the rotated coordinates
    np.testing.assert_array_equal(img_rot == EMPTY, np.roll(img, -k, axis=1) == EMPTY)
    np.testing.assert_allclose(img_rot, np.roll(img, -k, axis=1), rtol=1e-5)
    rolled, realised = rotate_image(img, yaw)
    np.testing.assert_allclose(rolled, img_rot, rtol=1e-5)
    assert realised == pytest.approx(yaw)


def test_real_scan_rotation_matches_roll_almost_everywhere(shared_data):
    pts = read_scan(shared_data / "kitti/sequences/00/velodyne/000000.bin")
    img = project(pts, "hdl64")
    rot = project(rotate_points_yaw(pts, 10 * 0.4), "hdl64")
    same = np.isclose(rot, np.roll(img, -10, axis=1), rtol=1e-5).mean()
    assert same > 0.99  # only pixels with points on a bin edge may differ
    assert np.isclose(rot, img, rtol=1e-5).mean() < 0.5  # and the roll really moved the image


def test_shift_yaw_conversions():
    assert yaw_to_shift(90.0, 900) == -225.0
    assert shift_to_yaw(-225.0, 900) == 90.0
    assert shift_to_yaw(yaw_to_shift(-33.3, 1024), 1024) == pytest.approx(-33.3)


def test_uint16_normalisation():
    img = np.array([[EMPTY, 0.5, 40.0, 90.0]], dtype=np.float32)
    u = to_uint16(img, 80.0)
    assert u.dtype == np.uint16 and list(u[0]) == [0, 410, 32768, 65535]
    n = normalize_range(img, 80.0)
    np.testing.assert_array_equal(n, from_uint16(u))
    assert n[0, 0] == 0.0 and n[0, 3] == 1.0 and abs(n[0, 2] - 0.5) < 1e-4


def test_bad_input():
    with pytest.raises(SensorError, match=r"points must be an \(N, 3\) or \(N, 4\) array"):
        project(np.zeros((10, 2), np.float32), "hdl64")
    with pytest.raises(SensorError, match="with_intensity needs an"):
        project(np.zeros((10, 3), np.float32), "hdl64", with_intensity=True)
    with pytest.raises(SensorError, match="unknown sensor 'hdl128'; choose one of"):
        get_sensor("hdl128")


def test_presets_are_consistent():
    for name, s in SENSORS.items():
        assert s.name == name
        el = s.beam_elevations()
        assert el.max() <= s.fov_up_deg + 1e-6 and el.min() >= s.fov_down_deg - 1e-6 - 0.3
        img = project(synthetic_scan(2000), s)
        assert img.shape == (s.rows, s.cols)
