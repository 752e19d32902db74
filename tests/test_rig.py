"""What a rig blocks, measured on scans (oreos.evaluation.rig) and carried by the presets."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.evaluation.rig import blocked_field, blocked_share, coverage
from oreos.sensors import SensorPreset, get_sensor

FOUR = SensorPreset(name="four", rows=4, cols=360, fov_up_deg=0.0, fov_down_deg=-30.0, max_range_m=80.0,
                    beam_elevations_deg=(0.0, -10.0, -20.0, -30.0))


def ring_scan(preset: SensorPreset, skip, az_step_deg: float = 0.5) -> np.ndarray:
    """One point a beam every ``az_step_deg`` at 10 m horizontal range, except where ``skip(beam, az_deg)``."""
    pts = []
    for k, e in enumerate(preset.beam_elevations_deg):
        for az in np.arange(-180.0, 180.0, az_step_deg) + az_step_deg / 2:
            if skip(k, az):
                continue
            a = np.radians(az)
            pts.append((10 * np.cos(a), 10 * np.sin(a), 10 * np.tan(np.radians(e))))
    return np.asarray(pts, np.float32)


def test_a_sector_no_scan_returns_in_is_found_with_the_elevations_between_lasers():
    # the two lowest lasers never return between -30 and +30 deg: one range from half-way to the
    # laser above them (-5 deg) down to -90 deg; azimuths on whole 3 deg bins
    scans = [ring_scan(FOUR, lambda k, az: k >= 2 and -30 < az < 30)] * 3
    assert blocked_field(scans, FOUR, az_step_deg=3.0, min_width_deg=9.0) == ((-30.0, 30.0, -90.0, -15.0),)
    assert blocked_share(FOUR, ((-30.0, 30.0, -90.0, -15.0),)) == pytest.approx(0.5 * 60 / 360)


def test_what_one_scan_sees_is_not_blocked_and_narrow_gaps_are_dropped():
    blocked = ring_scan(FOUR, lambda k, az: k >= 2 and -30 < az < 30)
    free = ring_scan(FOUR, lambda k, az: False)
    assert blocked_field([blocked, blocked, free], FOUR, az_step_deg=3.0) == ()
    narrow = ring_scan(FOUR, lambda k, az: k == 3 and 0 < az < 6)  # 6 deg: a dark object, not a rig
    assert blocked_field([narrow] * 2, FOUR, az_step_deg=3.0, min_width_deg=9.0) == ()
    assert blocked_field([narrow] * 2, FOUR, az_step_deg=3.0, min_width_deg=6.0) == ((0.0, 6.0, -90.0, -25.0),)


def test_a_laser_that_sees_mostly_sky_says_nothing():
    sky = ring_scan(FOUR, lambda k, az: k == 0 and not -20 < az < 20)  # the top laser returns on 40 deg only
    assert blocked_field([sky] * 2, FOUR, az_step_deg=3.0) == ()
    cov = coverage([sky], FOUR, az_step_deg=3.0)
    assert cov.shape == (4, 120) and cov[1:].min() == 1.0 and cov[0].mean() == pytest.approx(40 / 360, abs=0.02)


def test_the_hdl64_preset_carries_what_the_real_kitti_frames_show(shared_data):
    from oreos.io.readers import read_scan

    scans = [read_scan(f) for seq in ("00", "08")
             for f in sorted((shared_data / "kitti" / "sequences" / seq / "velodyne").glob("*.bin"))]
    assert len(scans) == 13
    hdl64 = get_sensor("hdl64")
    assert blocked_field(scans, hdl64, az_step_deg=3.0, min_width_deg=9.0, merge_deg=6.0) == hdl64.blocked_fov_deg
    # inside the ranges the simulator blocks the real frames return in few bins (merging neighbouring
    # lasers takes their union), outside in most
    cov = coverage(scans, hdl64, az_step_deg=1.0)
    elev = hdl64.beam_elevations()
    az = -180.0 + np.arange(360) + 0.5
    inside = np.zeros(cov.shape, bool)
    for a0, a1, e0, e1 in hdl64.blocked_fov_deg:
        inside |= ((az >= a0 + 1) & (az <= a1 - 1))[None, :] & ((elev >= e0) & (elev <= e1))[:, None]
    assert inside.sum() > 100 and cov[inside].mean() < 0.1 and cov[~inside].mean() > 0.7


def test_the_simulated_hdl64_returns_nothing_where_kitti_is_blocked():
    from oreos.sim.beams import LidarParams, blocked_rays

    p = LidarParams.from_sensor("hdl64", 900)
    assert p.blocked_fov_deg == get_sensor("hdl64").blocked_fov_deg
    d = p.directions(0.5)
    az = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
    el = np.degrees(np.arcsin(d[:, 2]))
    ahead_low = (np.abs(az) < 17) & (el < -22)
    assert ahead_low.any() and blocked_rays(d, p.blocked_fov_deg)[ahead_low].all()
    assert not blocked_rays(d, p.blocked_fov_deg)[el > -17].any()
