"""Does a scan fit a sensor (oreos.sensors.fit): the one decision of `sensor detect`, `project` and the
localizer, on hand-made scans with hand-computed shares."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.sensors import get_sensor
from oreos.sensors.fit import FitLimits, ScanFit, does_not_fit, misfit, outside_fov_share, scan_fit


def _at(az_deg: np.ndarray, el_deg: np.ndarray, r_m: float = 10.0) -> np.ndarray:
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.stack([r_m * np.cos(e) * np.cos(a), r_m * np.cos(e) * np.sin(a), r_m * np.sin(e)], -1).astype(np.float32)


def _ring_scan(elevations_deg, az_from: float = -180.0, az_to: float = 180.0, n: int = 1800) -> np.ndarray:
    az = np.linspace(az_from, az_to, n, endpoint=False)
    return np.concatenate([_at(az, np.full(n, e)) for e in elevations_deg])


def test_outside_counts_both_directions_of_a_limited_field_of_view():
    avia = get_sensor("avia")  # -35.2..35.2 deg azimuth, +-38.6 elevation; 3 deg of margin
    az = np.array([0.0, 37.0, 39.0, -39.0, 120.0, 0.0, 0.0, 0.0])
    el = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 41.0, 42.0, -45.0])
    assert outside_fov_share(_at(az, el), avia) == pytest.approx(5 / 8)  # 39, -39, 120 deg; +42, -45 deg
    # a spinning LiDAR's field of view is vertical only
    assert outside_fov_share(_at(az, np.zeros(8)), get_sensor("hdl64")) == 0.0


def test_a_scan_of_the_sensor_fits_and_each_check_names_its_numbers():
    hdl32 = get_sensor("hdl32")
    own = _ring_scan(hdl32.beam_elevations())
    assert does_not_fit(own, hdl32) == ("", "")
    # an HDL-32E scan in the HDL-64E's +2..-24.8 deg: the rings above +5 and below -27.8 deg are outside
    check, why = does_not_fit(own, get_sensor("hdl64"))
    above = (hdl32.beam_elevations() > 5.0).sum() + (hdl32.beam_elevations() < -27.8).sum()  # 4 + 3 of 32 rings
    assert check == "outside" and why.startswith(f"{round(100 * above / 32)}% of its points lie outside the "
                                                 "vertical field of view -24.8..2 deg, more than the 10% allowed")
    # 8 rings in the field of view: fewer than 40 % of the 64 rows (ceil(0.4 * 64) = 26)
    check, why = does_not_fit(_ring_scan(np.linspace(0.0, -20.0, 8)), get_sensor("hdl64"))
    assert (check, why) == ("rows", "it fills only 8 of the 64 image rows, fewer than the 26 required "
                                    "(a scan of another LiDAR?)")
    # a 70 deg wide scan in a spinning sensor: a fifth of its columns, u = floor((180 - az) / 360 * 900) from
    # 362 (az +35) to 537 (az -35): 176 columns
    check, why = does_not_fit(_ring_scan(hdl32.beam_elevations(), -35.0, 35.0), hdl32)
    assert check == "columns" and why.startswith("it fills only 176 of the 900 image columns, fewer than the 450")


def test_a_scan_with_every_other_ring_removed_is_still_the_sensors_own():
    # the benchmark's rings_half damage on a real OS1-64 keyframe fills 30-31 of the 64 rows (MulRan's own scans
    # fill 60): still the sensor's own scan, never "another LiDAR"; a quarter of the rings (16 of 64) is not
    os1 = get_sensor("os1-64")
    elevations = os1.beam_elevations()
    assert does_not_fit(_ring_scan(elevations[2:-2:2]), os1) == ("", "")  # 30 rings: 30 rows
    check, why = does_not_fit(_ring_scan(elevations[::4]), os1)
    assert (check, why) == ("rows", "it fills only 16 of the 64 image rows, fewer than the 26 required "
                                    "(a scan of another LiDAR?)")


def test_a_reference_relaxes_only_what_its_own_scans_miss():
    hdl64, limits = get_sensor("hdl64"), FitLimits()
    fit = ScanFit(outside_fov=0.30, row_share=0.4, col_share=1.0, fill=0.2)
    # the map's scans are the sensor's own (2 % outside): as strict as without a reference
    assert misfit(fit, hdl64, limits, ScanFit(0.02, 1.0, 1.0, 0.7))[0] == "outside"
    assert misfit(fit, hdl64)[0] == "outside"
    # a map of another LiDAR's scans with 25 % outside: 35 % allowed; then the rows, relaxed to half of its 34 %
    check, why = misfit(fit, hdl64, limits, ScanFit(0.25, 0.34, 1.0, 0.3), checks=("outside",))
    assert (check, why) == ("", "")
    assert misfit(fit, hdl64, limits, ScanFit(0.25, 0.34, 1.0, 0.3)) == ("", "")
    assert misfit(ScanFit(0.3, 0.4, 1.0, 0.1), hdl64, limits, ScanFit(0.25, 0.34, 1.0, 0.3))[0] == "fill"
    # without a reference there is no fill check (project, sensor detect)
    assert misfit(ScanFit(0.0, 1.0, 1.0, 0.01), hdl64) == ("", "")


def test_scan_fit_of_points_and_of_a_given_image_agree():
    s = get_sensor("vlp16")
    pts = _ring_scan(s.beam_elevations())
    from oreos.sensors.projection import project

    assert scan_fit(pts, s) == scan_fit(pts, s, project(pts, s))
    assert scan_fit(pts, s).row_share == 1.0 and scan_fit(pts, s).col_share == 1.0
