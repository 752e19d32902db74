"""The realism figures of a limited-field sensor and of where a range image is empty, on hand-made scans."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.evaluation import realism as R
from oreos.sensors.presets import SensorPreset


def _at(az_deg: np.ndarray, el_deg: np.ndarray, r_m: np.ndarray) -> np.ndarray:
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.stack([r_m * np.cos(e) * np.cos(a), r_m * np.cos(e) * np.sin(a), r_m * np.sin(e),
                     np.zeros_like(a)], -1).astype(np.float32)


def test_keep_every_thins_a_scan_in_its_own_order():
    pts = np.arange(40, dtype=np.float32).reshape(10, 4)
    assert R.keep_every(pts, 3)[:, 0].tolist() == [0.0, 12.0, 24.0, 36.0]
    assert len(R.keep_every(pts, 1)) == 10
    with pytest.raises(ValueError):
        R.keep_every(pts, 0)


def test_angular_spacing_does_not_depend_on_range_and_follows_the_thinning():
    az = np.arange(0.0, 30.0, 1.0)
    near, far = _at(az, np.zeros_like(az), np.full_like(az, 5.0)), _at(az, np.zeros_like(az), np.full_like(az, 50.0))
    assert R.angular_spacing_deg(near) == pytest.approx(1.0, abs=1e-3)
    assert R.angular_spacing_deg(far) == pytest.approx(1.0, abs=1e-3)
    assert R.angular_spacing_deg(R.keep_every(near, 2)) == pytest.approx(2.0, abs=1e-3)


def test_fov_figures_of_three_points_of_an_avia():
    # the Avia's 70.4 x 77.2 deg field in 5 deg cells: 14 x 15; two points share a cell, one is 10 deg up
    pts = _at(np.array([0.5, 0.6, 0.5]), np.array([0.5, 0.6, 10.0]), np.array([2.0, 30.0, 8.0]))
    f = R.fov_figures(pts, "avia")
    assert f["points"] == 3
    assert f["fov_covered"] == pytest.approx(2 / (14 * 15))
    assert f["above_horizon"] == pytest.approx(1.0)
    assert f["range_median_m"] == pytest.approx(8.0, abs=1e-4)
    assert (f["range_0_3"], f["range_5_10"], f["range_20_40"]) == pytest.approx((1 / 3, 1 / 3, 1 / 3))
    assert f["range_40_500"] == 0.0


def test_empty_above_and_below_the_horizon_leave_out_the_blocked_pixels():
    # 4 rows (centres +1.5, +0.5, -0.5, -1.5 deg) x 4 columns; one return above the horizon, three below
    tiny = SensorPreset(name="tiny", rows=4, cols=4, fov_up_deg=2.0, fov_down_deg=-2.0, max_range_m=100.0)
    pts = _at(np.array([10.0, 10.0, 100.0, -100.0]), np.array([1.5, -0.5, -1.5, -1.5]), np.full(4, 10.0))
    assert R.empty_above_below(pts, tiny) == pytest.approx((7 / 8, 5 / 8))
    blocked = np.zeros((4, 4), bool)
    blocked[2] = True  # the row of -0.5 deg: the rig
    assert R.empty_above_below(pts, tiny, blocked) == pytest.approx((7 / 8, 2 / 4))


def test_surface_holes_count_a_dropped_return_inside_a_wall_not_the_sky_above_it():
    # one column of 6 rows (centres +2.5 .. -2.5 deg): a wall 10 m away in rows 2-5 with row 3 dropped;
    # rows 0-1 are sky. The only hole is row 3, of the 4 rows that have a neighbour on both sides.
    col = SensorPreset(name="col", rows=6, cols=1, fov_up_deg=3.0, fov_down_deg=-3.0, max_range_m=100.0)
    el = np.array([0.5, -1.5, -2.5])  # rows 2, 4, 5
    pts = _at(np.zeros(3), el, 10.0 / np.cos(np.radians(el)))
    assert R.surface_holes(pts, col) == pytest.approx(1 / 4)
    blocked = np.zeros((6, 1), bool)
    blocked[3] = True
    assert R.surface_holes(pts, col, blocked) == 0.0
