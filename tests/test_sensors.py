"""Every sensor a user has: presets, YAML sensor files, real scans projected, each preset simulated."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import synthetic_scan
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.errors import SensorError
from oreos.io.readers import read_scan
from oreos.sensors.projection import EMPTY, project
from oreos.sensors.file import load_sensor_file, sensor_record, sensor_to_yaml, write_sensor_file
from oreos.sensors import SENSORS, SensorPreset, get_sensor, rows_centred_fov
from oreos.sim.beams import SIM_SENSORS, LidarParams, ego_mask
from oreos.sim.lidar import cast_scan
from oreos.sim.scenes import SceneCache
from oreos.sim.trajectory import LoopSpec, loop
from oreos.sim.world import World, WorldConfig

runner = CliRunner()

# name: rows, cols, beams, top beam, bottom beam (deg), from the datasheets / manuals cited in sensors.py
SPINNING = {
    "hdl64": (64, 900, 64, 2.0, -24.8),
    "hdl32": (32, 900, 32, 10.67, -30.67),
    "vlp16": (16, 900, 16, 15.0, -15.0),
    "vlp32c": (32, 900, 32, 15.0, -25.0),
    "os1-64": (64, 1024, 64, 16.6, -16.6),
    "os1-64-mulran": (64, 1024, 64, 17.84, -15.654),
    "os1-128": (128, 1024, 128, 22.5, -22.5),
    "os0-64": (64, 1024, 64, 45.0, -45.0),
    "overlapnet": (64, 900, 64, 2.0, -24.8),
}
# no rings (rows spread over the field of view): rows, cols, rows, top and bottom of the field of view (deg)
NON_REPETITIVE = {
    "avia": (154, 141, 154, 38.6, -38.6),
    "mid360": (118, 720, 118, 52.0, -7.0),
}
PRESETS = SPINNING | NON_REPETITIVE


def beam_points(sensor: SensorPreset, r: float = 20.0, n_az: int = 360) -> np.ndarray:
    """One point per beam and azimuth at range ``r``, exactly on the beams."""
    el = np.radians(sensor.beam_elevations().astype(np.float64))[:, None]
    az = np.radians(np.arange(n_az) + 0.5)[None, :]
    xyz = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.broadcast_to(np.sin(el), (len(el), n_az))], -1)
    return (r * xyz.reshape(-1, 3)).astype(np.float32)


def rows_with_returns(image: np.ndarray) -> int:
    return int((image != EMPTY).any(axis=1).sum())


# ------------------------------------------------------------------ presets
def test_every_preset_is_listed_and_simulable():
    assert set(SENSORS) == set(PRESETS)
    assert set(SIM_SENSORS) == set(SENSORS)


@pytest.mark.parametrize("name", list(PRESETS))
def test_preset_shape_and_beams(name):
    rows, cols, beams, top, bottom = PRESETS[name]
    s = get_sensor(name)
    el = s.beam_elevations()
    assert (s.name, s.rows, s.cols, s.n_beams, len(el)) == (name, rows, cols, beams, beams)
    assert el[0] == pytest.approx(top, abs=1e-3) and el[-1] == pytest.approx(bottom, abs=1e-3)
    assert np.all(np.diff(el) < 0), "beams top first"
    # the image's field of view holds every beam
    assert s.fov_up_deg >= el[0] - 1e-5 and s.fov_down_deg <= el[-1] + 1e-5
    assert s.azimuth_samples >= 512 and s.max_range_m > 0 and 0.5 < s.mount_height_m < 2.5
    assert s.range_noise_m > 0 and s.platform in ("car", "small")


def test_field_of_view_from_the_elevations():
    spans = {n: float(get_sensor(n).beam_elevations()[0] - get_sensor(n).beam_elevations()[-1]) for n in SPINNING}
    assert spans["os0-64"] == pytest.approx(90.0, abs=1e-4)
    assert spans["os1-128"] == pytest.approx(45.0, abs=1e-4)
    assert spans["os1-64"] == pytest.approx(33.2, abs=1e-4)
    assert spans["hdl32"] == pytest.approx(41.34, abs=1e-4)
    assert spans["vlp32c"] == pytest.approx(40.0, abs=1e-4)
    assert np.allclose(-np.diff(get_sensor("hdl32").beam_elevations()), 1.3335, atol=1e-3)
    assert np.allclose(-np.diff(get_sensor("vlp16").beam_elevations()), 2.0, atol=1e-5)
    # VLP-32C: 1/3 deg apart around the horizon (+1.667..-4), sparse towards both ends
    d = -np.diff(get_sensor("vlp32c").beam_elevations())
    assert np.allclose(d[6:23], 1 / 3, atol=2e-3) and d[0] > 4.5 and d[-1] > 9
    # new presets: rows centred on the beams, half a row of margin above and below
    for n in ("vlp32c", "os1-128", "os0-64", "os1-64-mulran"):
        s = get_sensor(n)
        el = s.beam_elevations()
        half = 0.5 * (el[0] - el[-1]) / (s.rows - 1)
        assert (s.fov_up_deg, s.fov_down_deg) == pytest.approx((el[0] + half, el[-1] - half), abs=1e-5)


@pytest.mark.parametrize("name", ["hdl32", "vlp16", "os1-64", "os1-64-mulran", "os1-128", "os0-64"])
def test_each_beam_has_its_own_row(name):
    s = get_sensor(name)
    img = project(beam_points(s), s)
    assert rows_with_returns(img) == s.rows


def test_vlp32c_middle_beams_share_rows():
    # uniform rows over +15..-25 deg are 1.33 deg high: the 1/3 deg beams around the horizon share rows
    s = get_sensor("vlp32c")
    assert 10 < rows_with_returns(project(beam_points(s), s)) < s.rows


def test_unknown_sensor_names_the_presets_and_files():
    with pytest.raises(SensorError, match=r"unknown sensor 'hdl128'; choose one of: hdl64, .*os0-64.*\.yaml"):
        get_sensor("hdl128")
    with pytest.raises(SensorError, match=r"nope\.yaml: no such sensor file"):
        get_sensor("nope.yaml")
    assert get_sensor(SENSORS["vlp16"]) is SENSORS["vlp16"]


# ------------------------------------------------------------------ YAML sensor files
MY = {"name": "my-lidar", "rows": 16, "cols": 720, "vertical_angles_deg": [12.0, 9.0, 6.0, 3.0, 0.0, -3.0,
      -6.0, -9.0, -12.0, -15.0, -18.0, -21.0, -24.0, -27.0, -30.0, -33.0], "max_range_m": 90.0,
      "min_range_m": 0.4, "mount_height_m": 1.5, "range_noise_m": 0.025}


def write_yaml(path: Path, data) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def test_yaml_sensor_from_vertical_angles(tmp_path):
    s = get_sensor(str(write_yaml(tmp_path / "my.yaml", MY)))
    assert (s.name, s.rows, s.cols, s.n_beams, s.max_range_m, s.min_range_m) == ("my-lidar", 16, 720, 16, 90.0, 0.4)
    assert (s.mount_height_m, s.range_noise_m, s.azimuth_samples, s.platform) == (1.5, 0.025, 720, "car")
    assert (s.fov_up_deg, s.fov_down_deg) == pytest.approx((13.5, -34.5))
    assert rows_with_returns(project(beam_points(s), s)) == 16


def test_yaml_sensor_from_field_of_view(tmp_path):
    data = {k: v for k, v in MY.items() if k != "vertical_angles_deg"} | {"fov_up_deg": 10, "fov_down_deg": -20}
    s = get_sensor(Path(write_yaml(tmp_path / "fov.yml", data)))
    assert (s.fov_up_deg, s.fov_down_deg) == (10.0, -20.0)
    np.testing.assert_allclose(s.beam_elevations(), np.linspace(10, -20, 16), atol=1e-5)


@pytest.mark.parametrize("name", list(PRESETS))
def test_yaml_round_trip_of_every_preset(tmp_path, name):
    mine = dataclasses.replace(get_sensor(name), name=f"my-{name}")
    path = write_sensor_file(mine, tmp_path / f"{name}.yaml")
    assert get_sensor(str(path)) == mine
    assert sensor_to_yaml(get_sensor(str(path))) == path.read_text(encoding="utf-8")


def test_a_changed_file_is_read_again(tmp_path):
    path = write_yaml(tmp_path / "my.yaml", MY)
    assert load_sensor_file(path).max_range_m == 90.0
    write_yaml(path, MY | {"max_range_m": 45.5})
    assert load_sensor_file(path).max_range_m == 45.5


BAD = [
    ({"rows": None}, "rows: missing"),
    ({"rows": 0}, "rows: Input should be greater than or equal to 1"),
    ({"rows": "16"}, "rows: Input should be a valid integer"),
    ({"rows": True}, "rows: Input should be a valid integer"),
    ({"cols": 2.5}, "cols: Input should be a valid integer"),
    ({"name": None}, "name: missing"),
    ({"name": "my lidar"}, "name: String should match pattern"),
    ({"name": "hdl64"}, "name: 'hdl64' is a preset's name"),
    ({"vertical_angles_deg": None}, "vertical_angles_deg: missing: give vertical_angles_deg"),
    ({"vertical_angles_deg": [5.0, 6.0]}, "vertical_angles_deg: must decrease, top beam first: item 1"),
    ({"vertical_angles_deg": [5.0, "x"]}, r"vertical_angles_deg\[1\]: Input should be a valid number"),
    ({"vertical_angles_deg": [95.0, 0.0]}, "vertical_angles_deg: item 0 .95. is not within -90..90"),
    ({"vertical_angles_deg": []}, "vertical_angles_deg: List should have at least 1 item"),
    ({"fov_up_deg": 10.0}, "fov_down_deg: missing: fov_up_deg and fov_down_deg go together"),
    ({"fov_up_deg": 10.0, "fov_down_deg": 12.0}, "fov_down_deg: 12 must be below fov_up_deg 10"),
    ({"fov_up_deg": 5.0, "fov_down_deg": -10.0}, "vertical_angles_deg: beams 12..-33 deg leave the field of view"),
    ({"max_range_m": None}, "max_range_m: missing"),
    ({"max_range_m": -1.0}, "max_range_m: Input should be greater than 0"),
    ({"max_range_m": float("inf")}, "max_range_m: Input should be a finite number"),
    ({"min_range_m": 100.0}, "min_range_m: 100 must be below max_range_m 90"),
    ({"mount_height_m": 0.0}, "mount_height_m: Input should be greater than 0"),
    ({"range_noise_m": -0.1}, "range_noise_m: Input should be greater than or equal to 0"),
    ({"azimuth_samples": 4}, "azimuth_samples: Input should be greater than or equal to 8"),
    ({"platform": "boat"}, "platform: Input should be 'car', 'small' or 'none'"),
    ({"beam_z_offsets_m": [0.1, 0.2]}, "beam_z_offsets_m: 2 values for 16 beams"),
    ({"blocked_fov_deg": [[10.0, -10.0, -90.0, 90.0]]}, "blocked_fov_deg: item 0: azimuth 10..-10 must rise"),
    ({"blocked_fov_deg": [[-10.0, 10.0, 5.0, 95.0]]}, "blocked_fov_deg: item 0: elevation 5..95 must rise within"),
    ({"blocked_fov_deg": [[-10.0, 10.0, 5.0]]},
     "blocked_fov_deg: item 0: give .azimuth from, to, elevation from, to., not 3 numbers"),
    ({"max_range": 90.0}, r"max_range: unknown field \(did you mean max_range_m\?\)"),
]


@pytest.mark.parametrize(("change", "message"), BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(BAD)])
def test_malformed_field_is_one_line_naming_file_and_field(tmp_path, change, message):
    data = {k: v for k, v in (MY | change).items() if v is not None}
    path = write_yaml(tmp_path / "bad.yaml", data)
    with pytest.raises(SensorError, match=rf"^{path}: {message}") as info:
        get_sensor(str(path))
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("text", "message"), [
    ("name: [unclosed\n", r"not valid YAML at line 2"),
    ("", "a sensor file holds one mapping of fields .name, rows, cols, ...., not NoneType"),
    ("- 1\n- 2\n", "a sensor file holds one mapping of fields .* not list"),
])
def test_malformed_file_is_one_line(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(SensorError, match=rf"^{path}: {message}") as info:
        get_sensor(str(path))
    assert "\n" not in str(info.value)


def test_a_folder_is_not_a_sensor_file(tmp_path):
    (tmp_path / "d.yaml").mkdir()
    with pytest.raises(SensorError, match="d.yaml: is not a file"):
        get_sensor(str(tmp_path / "d.yaml"))


def test_map_of_a_yaml_sensor_loads_without_the_file(tmp_path):
    from test_mapping import tiny_map

    from oreos.map.place_map import PlaceMap

    path = write_yaml(tmp_path / "my.yaml", MY | {"cols": 900})
    mine = get_sensor(str(path))
    pm = dataclasses.replace(tiny_map(), sensor=mine)
    pm.save(tmp_path / "map")
    path.unlink()
    back = PlaceMap.load(tmp_path / "map")
    assert back.sensor == mine and back.sensor.n_beams == 16
    assert sensor_record(back.sensor)["vertical_angles_deg"] == MY["vertical_angles_deg"]


# ------------------------------------------------------------------ real scans, no rows lost
def _ring_elevations(points: np.ndarray) -> np.ndarray:
    """Median elevation of each ring of a scan, top first (rings split at gaps of the elevation histogram)."""
    r = np.linalg.norm(points[:, :3], axis=1)
    keep = r > 3.0
    e = np.sort(np.degrees(np.arcsin(points[keep, 2] / r[keep])))[::-1]
    groups = [g for g in np.split(e, np.flatnonzero(-np.diff(e) > 0.15) + 1) if len(g) > 20]
    return np.array([np.median(g) for g in groups])


def test_mulran_scans_fill_every_row_of_their_sensor(shared_data):
    files = sorted((shared_data / "mulran/KAIST03/Scans").glob("*.pcd"))
    if not files:
        pytest.skip(f"no MulRan scans in {shared_data / 'mulran/KAIST03/Scans'}")
    scans = [read_scan(f) for f in files[:4]]
    rings = _ring_elevations(np.concatenate(scans))
    mulran = get_sensor("os1-64-mulran")
    assert len(rings) == 64
    np.testing.assert_allclose(rings, mulran.beam_elevations(), atol=0.05)
    for pts in scans:
        assert rows_with_returns(project(pts, mulran)) == 64
    # the datasheet's OS1-64 (+-16.6 deg) sits 1.2 deg below MulRan's beams: rows are lost
    assert rings[0] > get_sensor("os1-64").fov_up_deg + 1.0
    assert rows_with_returns(project(scans[0], "os1-64")) < 64


def test_hdl32_pair_fills_every_row_of_hdl32(shared_data):
    files = sorted((shared_data / "hdl32_pair").glob("*.pcd"))
    if not files:
        pytest.skip(f"no HDL-32E scans in {shared_data / 'hdl32_pair'}")
    for f in files:
        pts = read_scan(f)
        assert rows_with_returns(project(pts, "hdl32")) == 32
        np.testing.assert_allclose(_ring_elevations(pts), get_sensor("hdl32").beam_elevations(), atol=0.03)


def test_kitti_fills_every_row_of_hdl64(shared_data):
    files = sorted((shared_data / "kitti/sequences").glob("*/velodyne/*.bin"))
    assert files
    for f in files[:4]:
        assert rows_with_returns(project(read_scan(f), "hdl64")) == 64


# ------------------------------------------------------------------ oreos project with every sensor
@pytest.mark.parametrize("name", list(PRESETS) + ["yaml"])
def test_project_cli_with_every_sensor(tmp_path, name):
    scan = tmp_path / "scan.npy"
    np.save(scan, synthetic_scan(3000))
    sensor = str(write_yaml(tmp_path / "my.yaml", MY)) if name == "yaml" else name
    out = tmp_path / "img.npy"
    r = runner.invoke(app, ["project", str(scan), "--sensor", sensor, "--out", str(out)])
    assert r.exit_code == 0, r.output
    s = get_sensor(sensor)
    img = np.load(out)
    assert img.shape == (s.rows, s.cols) and (img != EMPTY).any()
    said = " ".join(r.output.split())  # rich wraps long lines
    assert f"{s.rows}x{s.cols} {s.name} range image" in said
    assert f"{rows_with_returns(img)}/{s.rows} rows hold returns" in said


def test_project_cli_malformed_sensor_file(tmp_path):
    scan = tmp_path / "scan.npy"
    np.save(scan, synthetic_scan(100))
    bad = write_yaml(tmp_path / "bad.yaml", MY | {"rows": -3})
    r = runner.invoke(app, ["project", str(scan), "--sensor", str(bad), "--out", str(tmp_path / "o.npy")])
    said = " ".join(r.output.split())
    assert r.exit_code == 1 and "bad.yaml: rows: Input should be greater than or equal to 1" in said
    assert "Traceback" not in r.output and not (tmp_path / "o.npy").exists()


# ------------------------------------------------------------------ every sensor simulated
AZ = 48


@pytest.fixture(scope="module")
def town():
    traj = loop(LoopSpec(length_m=200, laps=1, n_poses=20), seed=4)
    world = World(traj.route_xyz, WorldConfig(seed=5))
    return traj, SceneCache(world, world.static, 80.0)


def _on_beams(points: np.ndarray, params: LidarParams) -> np.ndarray:
    """Index of the beam each point lies on (elevation seen from that beam's origin), -1 if none."""
    beams = np.asarray(params.elevations_deg)
    z0 = np.asarray(params.beam_z_offsets_m)
    q = points[:, None, :3] - np.stack([np.zeros_like(z0), np.zeros_like(z0), z0], -1)[None]
    el = np.degrees(np.arcsin(q[..., 2] / np.linalg.norm(q, axis=-1)))
    err = np.abs(el - beams[None, :])
    best = err.argmin(1)
    return np.where(err[np.arange(len(points)), best] < 0.01, best, -1)


@pytest.mark.parametrize("name", list(SPINNING) + ["yaml"])
def test_simulated_scan_lies_on_the_sensors_beams(town, tmp_path, name):
    traj, cache = town
    sensor = str(write_yaml(tmp_path / "my.yaml", MY)) if name == "yaml" else name
    p = LidarParams.from_sensor(sensor, AZ)
    s = get_sensor(sensor)
    assert p.elevations_deg == pytest.approx(tuple(s.beam_elevations()), abs=1e-5) and p.n_beams == s.n_beams
    hit = set()
    for k, i in enumerate((2, 9)):
        pts = cast_scan(cache, traj.poses[i], p, np.random.default_rng(k))
        beam = _on_beams(pts, p)
        assert len(pts) > 0.3 * p.n_beams * AZ and np.all(beam >= 0), "every return lies on one of the beams"
        hit |= set(beam.tolist())
    # every beam that looks down reaches the road, unless the ego vehicle blocks it all round
    # (the OS0-64's steepest beams end on the car's roof)
    blocked = ego_mask(p).reshape(p.n_beams, AZ).all(axis=1)
    down = np.flatnonzero((np.asarray(p.elevations_deg) < -3.0) & ~blocked)
    assert len(down) >= 0.25 * p.n_beams and set(down.tolist()) <= hit


def test_simulate_with_a_sensor_file(tmp_path):
    from oreos.sim.sessions import simulate

    path = write_yaml(tmp_path / "my.yaml", MY)
    seqs = simulate(tmp_path / "sim", sessions=1, seed=3, workers=1, trajectory="loop", sensor=str(path),
                    loop_spec=LoopSpec(length_m=150, laps=1, n_poses=6), azimuth_samples=AZ, every=3)
    scans = sorted((seqs[0] / "velodyne").glob("*.bin"))
    assert len(scans) == 2
    p = LidarParams.from_sensor(str(path), AZ)
    for f in scans:
        pts = read_scan(f)
        assert len(pts) > 0 and np.all(_on_beams(pts, p) >= 0)
    with pytest.raises(SensorError, match="unknown sensor 'hdl128'"):
        simulate(tmp_path / "sim3", sensor="hdl128", trajectory="loop", loop_spec=LoopSpec(length_m=150, laps=1,
                                                                                           n_poses=6))


def test_rows_centred_fov_of_one_row():
    assert rows_centred_fov((3.0,), 1) == (3.5, 2.5)


def test_yaml_sensor_with_a_blocked_field_simulates_no_return_there(town, tmp_path):
    path = write_yaml(tmp_path / "my.yaml", MY | {"blocked_fov_deg": [[-45.0, 45.0, -90.0, 90.0]]})
    s = get_sensor(str(path))
    assert s.blocked_fov_deg == ((-45.0, 45.0, -90.0, 90.0),)
    traj, cache = town
    p = LidarParams.from_sensor(str(path), AZ)
    pts = cast_scan(cache, traj.poses[2], p, np.random.default_rng(0))
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    assert len(pts) > 0.2 * p.n_beams * AZ and not (np.abs(az) < 44.0).any()
    free = cast_scan(cache, traj.poses[2], dataclasses.replace(p, blocked_fov_deg=()), np.random.default_rng(0))
    assert (np.abs(np.degrees(np.arctan2(free[:, 1], free[:, 0]))) < 44.0).mean() > 0.1


# ------------------------------------------------------------------ limited-field and non-repetitive LiDARs (issue 28)
def _at(az_deg: float, el_deg: float, r: float = 10.0) -> np.ndarray:
    a, e = np.radians(az_deg), np.radians(el_deg)
    return np.array([[r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a), r * np.sin(e)]], np.float32)


def test_the_avias_columns_span_its_own_field_of_view():
    """70.4 deg over 141 columns (0.499 deg each), clockwise from its left edge like a spinning LiDAR's image;
    a point beside the view is outside it (dropped), not squeezed into the edge column."""
    avia = get_sensor("avia")
    assert (avia.azimuth_min_deg, avia.azimuth_max_deg, avia.full_circle, avia.has_rings) == (-35.2, 35.2, False, False)
    assert avia.deg_per_col == pytest.approx(70.4 / 141)

    def col(az: float) -> int:
        img = project(_at(az, 0.0), avia)
        hit = np.argwhere(img != EMPTY)
        return int(hit[0, 1]) if len(hit) else -1

    assert col(0.1) == 70 and col(-0.1) == 70  # the axis: u = (35.2 - az) / 70.4 * 141 = 70.3 / 70.5
    assert col(35.0) == 0 and col(-35.0) == 140
    assert col(36.0) == -1 and col(90.0) == -1 and col(-120.0) == -1
    # rows over +-38.6 deg: v = floor((1 - (el + 38.6) / 77.2) * 154): +38 deg in row 1, 0 deg in row 77
    assert np.argwhere(project(_at(0.0, 38.0), avia) != EMPTY)[0, 0] == 1
    assert np.argwhere(project(_at(0.0, 0.0), avia) != EMPTY)[0, 0] == 77


def test_a_real_avia_keyframe_fills_its_columns(shared_data):
    """Issue 28: in its own image an Avia scan is not mostly empty columns (in a 360 deg one it fills a fifth)."""
    pts = read_scan(shared_data / "avia/hku_mb/scans/000200.pcd")
    own = project(pts, "avia")
    assert ((own != EMPTY).mean(axis=0) >= 0.02).mean() > 0.95 and rows_with_returns(own) > 0.9 * own.shape[0]
    wide = project(pts, "os0-64")
    assert ((wide != EMPTY).any(axis=0)).mean() < 0.25


@pytest.mark.parametrize(("change", "message"), [
    ({"scan_pattern": "rosette", "points_per_s": 240000}, "vertical_angles_deg: a rosette LiDAR has no rings"),
    ({"scan_pattern": "spiral"}, "scan_pattern: Input should be 'spinning', 'rosette' or 'non-repetitive'"),
    ({"azimuth_min_deg": 30.0, "azimuth_max_deg": -30.0}, "azimuth_max_deg: -30 must be above azimuth_min_deg 30"),
])
def test_malformed_pattern_fields_are_one_line(tmp_path, change, message):
    path = write_yaml(tmp_path / "bad.yaml", MY | change)
    with pytest.raises(SensorError, match=rf"^{path}: {message}"):
        get_sensor(str(path))


def test_a_rosette_sensor_file_without_its_point_rate_is_refused(tmp_path):
    data = {k: v for k, v in MY.items() if k != "vertical_angles_deg"} | {
        "fov_up_deg": 38.6, "fov_down_deg": -38.6, "scan_pattern": "rosette", "azimuth_min_deg": -35.2,
        "azimuth_max_deg": 35.2}
    with pytest.raises(SensorError, match="points_per_s: a rosette LiDAR needs its returns a second"):
        get_sensor(str(write_yaml(tmp_path / "r.yaml", data)))
    s = get_sensor(str(write_yaml(tmp_path / "ok.yaml", data | {"points_per_s": 100000})))
    assert (s.scan_pattern, s.points_per_s, s.beam_elevations_deg, s.full_circle) == ("rosette", 100000, (), False)
