"""The localizer: any heading, top-k verification, bad input, the real KITTI 08 reverse loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from localize_helpers import ProfileModel, StreetDataset, scan_at, street_world

from oreos.errors import LocalizationError, MapError
from oreos.geometry import invert, rotate_points_yaw, wrap_deg, yaw_deg_of
from oreos.localization.localizer import STAGES, LocalizationResult, Localizer, LocalizerConfig
from oreos.map.place_map import PlaceMap


@pytest.fixture(scope="module")
def world():
    return street_world()


@pytest.fixture(scope="module")
def localizer(world):
    ds = StreetDataset(world, n=8)
    model = ProfileModel()
    return Localizer(PlaceMap.build(ds, model, every_m=None), model)


def _assert_failed_without_pose(res: LocalizationResult, pattern: str) -> None:
    assert not res.success
    assert pattern in res.reason, res.reason
    assert math.isnan(res.x_m) and res.T_world_scan is None and res.candidate == -1
    assert "total" in res.timings_ms


@pytest.mark.parametrize("heading_deg", [0.0, 37.0, 90.0, 180.0, -120.0, 270.0])
def test_query_at_any_heading_localizes(localizer, world, heading_deg):
    # 0.5 m / -0.4 m off map place 3 (x = 46 m), at the given heading
    res = localizer.localize(scan_at(world, 46.5, -0.4, heading_deg))
    assert res.success, res.reason
    assert res.candidate == 3
    assert abs(res.x_m - 46.5) < 0.1 and abs(res.y_m + 0.4) < 0.1
    assert abs(wrap_deg(res.yaw_deg - heading_deg)) < 0.5
    assert abs(wrap_deg(res.yaw_estimate_deg - heading_deg)) < 2.0  # the model's yaw, before ICP
    assert res.fitness > 0.9
    np.testing.assert_allclose(res.T_world_scan[:2, 3], [res.x_m, res.y_m])
    assert set(res.timings_ms) == set(STAGES)
    assert res.timings_ms["total"] >= res.timings_ms["icp"]


def test_rotating_a_scan_rotates_only_the_pose(localizer, world):
    scan = scan_at(world, 34.3, 0.6, 10.0)
    a = localizer.localize(scan)
    b = localizer.localize(rotate_points_yaw(scan, -75.0))  # same place, sensor turned by +75 deg
    assert a.success and b.success
    assert abs(a.x_m - b.x_m) < 0.05 and abs(a.y_m - b.y_m) < 0.05
    assert abs(wrap_deg(b.yaw_deg - a.yaw_deg - 75.0)) < 0.3


def test_pose_is_in_world_frame_of_the_map(localizer, world):
    res = localizer.localize(scan_at(world, 70.2, 0.3, -30.0))
    assert res.success and res.candidate == 5  # the place at x = 70 m
    T_rel = invert(localizer.map.poses[res.candidate]) @ res.T_world_scan  # the query in the place's frame
    np.testing.assert_allclose(T_rel[:2, 3], [0.2, 0.3], atol=0.1)
    assert abs(wrap_deg(yaw_deg_of(T_rel) + 30.0)) < 0.5
    assert abs(yaw_deg_of(res.T_world_scan) - res.yaw_deg) < 1e-9


def test_reverse_hypothesis_rescues_a_wrong_yaw(world):
    """A yaw head that answers 180 deg off: the +180 hypothesis still verifies, the plain one fails."""

    class Reversed(ProfileModel):
        def estimate_yaw(self, w_query, w_map):
            d, c = super().estimate_yaw(w_query, w_map)
            return (d + 360.0) % 360.0 - 180.0, c

    model = Reversed()
    pm = PlaceMap.build(StreetDataset(world, n=8), model, every_m=None)
    scan = scan_at(world, 22.3, 0.2, 60.0)
    with_rev = Localizer(pm, model).localize(scan)
    assert with_rev.success and abs(wrap_deg(with_rev.yaw_deg - 60.0)) < 0.5 and with_rev.icp_tries >= 2
    without = Localizer(pm, model, LocalizerConfig(yaw_offsets_deg=(-10.0, 10.0))).localize(scan)
    assert not without.success and "no candidate verified" in without.reason


def test_a_scan_of_somewhere_else_is_not_a_success(localizer):
    other = street_world(seed=5)
    for x in (20.0, 60.0):
        res = localizer.localize(scan_at(other, x, 0.3, 90.0))
        assert not res.success, (res.fitness, res.best_guess)
        assert "no candidate verified" in res.reason and res.status == "not_verified"
        assert 1 < res.icp_tries <= localizer.config.max_icp_tries  # tried until the budget, then failed
        # no pose as the answer; ICP's best try only under best_guess (its place a diagnostic)
        assert math.isnan(res.x_m) and math.isnan(res.y_m) and math.isnan(res.yaw_deg) and res.T_world_scan is None
        guess = res.best_guess
        assert guess is not None and guess.candidate == res.candidate >= 0 and guess.fitness == res.fitness
        np.testing.assert_allclose(guess.T_world_scan[:2, 3], [guess.x_m, guess.y_m])
        d = res.to_json_dict("q.bin")
        assert d["x"] is None and d["y"] is None and d["yaw_deg"] is None and d["candidate"] == -1
        assert d["best_guess"]["x"] == pytest.approx(guess.x_m, abs=1e-3) and d["best_guess"]["candidate"] == guess.candidate


def test_a_nan_pose_in_the_map_is_never_a_success(world):
    model = ProfileModel()
    loc = Localizer(PlaceMap.build(StreetDataset(world, n=4), model, every_m=None), model)
    loc.map.poses[:, 0, 3] = np.nan  # a map whose poses went bad after loading
    res = loc.localize(scan_at(world, 34.3, 0.2, 30.0))
    assert not res.success and "pose is not finite" in res.reason, res.reason
    assert res.best_guess is None and math.isnan(res.x_m)
    assert res.to_json_dict()["success"] is False


def test_empty_scan(localizer):
    _assert_failed_without_pose(localizer.localize(np.zeros((0, 4), np.float32)), "empty scan")


def test_tiny_scan(localizer, world):
    scan = scan_at(world, 46.0, 0.0, 0.0)[:50]
    _assert_failed_without_pose(localizer.localize(scan), "tiny scan: 50 points")


def test_all_nan_scan(localizer):
    _assert_failed_without_pose(localizer.localize(np.full((5000, 4), np.nan, np.float32)), "all 5000 points are NaN")


def test_some_nan_points_are_dropped_and_noted(localizer, world):
    scan = scan_at(world, 46.5, -0.4, 90.0).copy()
    scan[::10, 0] = np.nan
    res = localizer.localize(scan)
    assert res.success and abs(res.x_m - 46.5) < 0.1
    assert any("NaN" in n for n in res.notes)


def test_scan_of_another_sensor(localizer, world):
    # a VLP-16-like scan: 16 beams over +-15 deg (half of them above the HDL-64E's +2 deg)
    g = np.random.default_rng(0)
    elev = np.radians(np.repeat(np.linspace(-15, 15, 16), 1800))
    az = np.radians(np.tile(np.linspace(-180, 180, 1800, endpoint=False), 16))
    r = g.uniform(5, 30, len(az))
    pts = np.c_[r * np.cos(elev) * np.cos(az), r * np.cos(elev) * np.sin(az), r * np.sin(elev), np.zeros(len(az))]
    _assert_failed_without_pose(localizer.localize(pts.astype(np.float32)), "does not fit the map's sensor 'hdl64'")
    # the same beams squeezed into the HDL-64E's field of view: too few image rows
    elev2 = np.radians(np.repeat(np.linspace(-24, 1.5, 16), 1800))
    pts2 = np.c_[r * np.cos(elev2) * np.cos(az), r * np.cos(elev2) * np.sin(az), r * np.sin(elev2), np.zeros(len(az))]
    _assert_failed_without_pose(localizer.localize(pts2.astype(np.float32)), "fills only 16 of the 64 image rows")


def test_sparse_scan_fails_the_fill_check_and_says_so(localizer, world):
    """Every 4th point: all image rows still filled, but far fewer pixels than the map's scans."""
    res = localizer.localize(scan_at(world, 46.5, -0.4, 0.0)[::4])
    _assert_failed_without_pose(res, "of the image pixels, fewer than the")
    assert res.status == "other_sensor" and "rows" not in res.reason
    fill = localizer.map.info["median_image_fill"]  # both numbers: the map's fill and the share required
    assert f"{100 * fill:.0f}% the map's scans fill" in res.reason and f"{50 * fill:.0f}% required" in res.reason


def test_malformed_array_is_an_error(localizer):
    with pytest.raises(LocalizationError, match=r"\(N, 3\) or \(N, 4\).*shape \(10,\)"):
        localizer.localize(np.zeros(10, np.float32))


def test_unreadable_scan_file_is_a_failed_result(localizer, tmp_path):
    bad = tmp_path / "broken.bin"
    bad.write_bytes(b"\x00" * 7)
    res = localizer.localize_file(bad)
    assert not res.success and "cannot read scan" in res.reason and "broken.bin" in res.reason
    res = localizer.localize_file(tmp_path / "missing.bin")
    assert not res.success and "no such scan file" in res.reason and res.status == "unreadable"


def test_an_os_error_of_the_reader_is_a_failed_result(localizer, tmp_path, monkeypatch):
    import oreos.io.readers as readers

    def denied(path, **kwargs):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(readers, "read_scan", denied)
    res = localizer.localize_file(tmp_path / "locked.bin")
    assert res.status == "unreadable" and res.reason == f"cannot read scan: {tmp_path / 'locked.bin'}: Permission denied"


def test_json_line_fields(localizer, world):
    res = localizer.localize(scan_at(world, 46.5, -0.4, 45.0))
    d = res.to_json_dict("a.bin")
    for key in ("scan", "x", "y", "yaw_deg", "candidate", "yaw_estimate_deg", "fitness", "success", "timings_ms"):
        assert key in d
    assert set(d["timings_ms"]) == set(STAGES)
    failed = localizer.localize(np.zeros((0, 3), np.float32)).to_json_dict("b.bin")
    assert failed["x"] is None and failed["success"] is False


def test_load_checks_the_model(tmp_path, world):
    model = ProfileModel()
    out = PlaceMap.build(StreetDataset(world, n=3), model, every_m=None).save(tmp_path / "map")
    loc = Localizer.load(out, model)
    assert len(loc.map) == 3
    with pytest.raises(MapError, match="other weights"):
        Localizer.load(out, ProfileModel(bins=8))
    with pytest.raises(MapError, match="in-memory.*cannot be found"):
        Localizer.load(out)  # an in-memory model cannot be found again
    with pytest.raises(MapError, match="no such map folder"):
        Localizer.load(tmp_path / "nope", model)


# ------------------------------------------------------------------ the real reverse loop
def _load_shipped_model():
    from oreos.errors import OreosError

    try:
        from oreos.localization.localizer import load_model

        return load_model()  # shipped oreos-eq, else oreos
    except (OreosError, ImportError) as exc:
        pytest.skip(f"no shipped weights yet ({exc}); the done-when test needs them")


def test_kitti_08_reverse_loop_with_shipped_model(shared_data, tmp_path):
    """Done-when: a map from frame 720 localizes frame 1500 within 0.75 m and 2.5 deg, from the model's yaw."""
    from oreos.datasets.factory import open_dataset
    from oreos.io.readers import read_scan

    model = _load_shipped_model()
    seq = shared_data / "kitti" / "sequences" / "08"
    ds = open_dataset(seq)
    pm = PlaceMap.build(ds, model, frames="720", every_m=None)
    loc = Localizer(pm, model, LocalizerConfig(k=1))
    res = loc.localize(read_scan(seq / "velodyne" / "001500.bin"))
    assert res.success, res.reason
    T_1500 = ds.poses[ds.frame_ids.index(1500)]
    # KITTI's ground truth is 0.44 m off horizontally; the registration reference is sharper
    T_720 = ds.poses[ds.frame_ids.index(720)]
    ref_xy = (T_720 @ np.array([-1.785, -1.713, 0.013, 1.0]))[:2]
    ref_yaw = yaw_deg_of(T_720) - 148.62
    assert np.hypot(res.x_m - T_1500[0, 3], res.y_m - T_1500[1, 3]) < 0.75
    assert abs(wrap_deg(res.yaw_deg - yaw_deg_of(T_1500))) < 2.5
    assert np.hypot(res.x_m - ref_xy[0], res.y_m - ref_xy[1]) < 0.1
    assert abs(wrap_deg(res.yaw_deg - ref_yaw)) < 0.3
    # the model's own yaw, before ICP, put ICP into its basin (about +-15 deg here): oreos-eq directly
    # (issue 7 wants 5 deg); the faithful oreos may answer the reverse direction, which the +180 deg
    # hypothesis of the localizer turns into the right start (measured: 176 deg off, 3.8 deg from reverse)
    err = abs(wrap_deg(res.yaw_estimate_deg - ref_yaw))
    if model.config.arch == "oreos-eq":
        assert err < 5.0, err
    else:
        assert min(err, 180.0 - err) < 15.0, err
    offset = abs(wrap_deg(res.yaw_hypothesis_deg - res.yaw_delta_deg))
    assert min(offset, 180.0 - offset) < 1e-6  # ICP started from the model's yaw or its reverse


# ------------------------------------------------------------------ ray-cast simulated scans
@pytest.fixture(scope="module")
def sim_drive(tmp_path_factory):
    """Five ray-cast HDL-64E scans 2 m apart on a simulated loop (fewer azimuth samples: seconds).

    Without the ``rig`` effect: what KITTI's rig blocks (mostly ground within 5 m, ahead and behind)
    sits at another place in a query turned by the heading than in the map place, and one of the eight
    queries below then lands 0.17 m / 0.39 deg off (fitness 0.77; all others within 1.2 cm). This test
    is about the pipeline at any heading to within 5 cm; the benchmark measures scans with the rig.
    """
    from oreos.datasets.factory import open_dataset
    from oreos.sim.realism import Realism
    from oreos.sim.sessions import simulate
    from oreos.sim.trajectory import LoopSpec

    out = simulate(tmp_path_factory.mktemp("sim"), trajectory="loop", sessions=1, sensor="hdl64", every=2, seed=7,
                   change=0.0, workers=1, loop_spec=LoopSpec(length_m=120, laps=1), max_frames=5,
                   azimuth_samples=1024, realism=Realism(rig=False))
    return open_dataset(out[0])


@pytest.fixture(scope="module")
def sim_localizer(sim_drive):
    model = ProfileModel()
    return Localizer(PlaceMap.build(sim_drive, model, every_m=None, frames="0,2,4"), model)


@pytest.mark.parametrize("heading_deg", [0.0, 77.0, 180.0, -100.0])
def test_simulated_scan_between_map_places_at_any_heading(sim_drive, sim_localizer, heading_deg):
    """Map from frames 0, 2, 4; queries 1 and 3 sit 2 m from the nearest place, turned by the heading."""
    loc = sim_localizer
    for qi in (1, 3):
        T = sim_drive.poses[qi]
        res = loc.localize(rotate_points_yaw(sim_drive.read_points(qi), heading_deg))
        assert res.success, res.reason
        assert np.hypot(res.x_m - T[0, 3], res.y_m - T[1, 3]) < 0.05
        assert abs(wrap_deg(res.yaw_deg - (yaw_deg_of(T) - heading_deg))) < 0.2


def test_model_without_yaw_tries_guesses_around_the_circle(sim_drive):
    """A model that gives no yaw (NaN, like LocNet): 30-deg-spaced guesses, still localized."""

    class NoYaw(ProfileModel):
        def estimate_yaw(self, w_query, w_map):
            d, c = super().estimate_yaw(w_query, w_map)
            return torch.full_like(d, float("nan")), torch.zeros_like(c)

    model = NoYaw()
    loc = Localizer(PlaceMap.build(sim_drive, model, every_m=None, frames="0,2,4"), model)
    T = sim_drive.poses[1]
    res = loc.localize(rotate_points_yaw(sim_drive.read_points(1), 130.0))  # 2 m from places 0 and 2
    assert res.success, res.reason
    assert abs(wrap_deg(res.yaw_deg - (yaw_deg_of(T) - 130.0))) < 0.2
    assert np.hypot(res.x_m - T[0, 3], res.y_m - T[1, 3]) < 0.05
    assert math.isnan(res.yaw_estimate_deg) and res.to_json_dict()["yaw_estimate_deg"] is None
