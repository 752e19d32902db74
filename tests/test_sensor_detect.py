"""`oreos sensor detect`: rings, field of view and columns of real scans; the YAML it writes loads back;
a scan of another sensor says which preset fits (project, localize)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.io.readers import read_scan
from oreos.sensors.detect import best_preset, detect_sensor, detected_sensor, rank_presets, ring_ids_of_file
from oreos.sensors.file import load_sensor_file
from oreos.sensors import SENSORS

runner = CliRunner()

# scan, the preset of its sensor, what tells the rings, the preset's azimuth samples or the sensor's
REAL = [
    ("kitti/sequences/00/velodyne/000000.bin", "hdl64", "point ordering"),
    ("kitti/sequences/08/velodyne/001500.bin", "hdl64", "point ordering"),
    ("mulran/KAIST03/Scans/000000.pcd", "os1-64-mulran", "elevation histogram"),
    ("hdl32_pair/251370668.pcd", "hdl32", "elevation histogram"),
    ("nclt/2012-01-15/velodyne_sync/1326652795280148.bin", "hdl32", "laser ids"),
]


def _detect(path):
    return detect_sensor(read_scan(path, min_points=1), ring_ids_of_file(path))


@pytest.mark.parametrize(("rel", "preset", "source"), REAL, ids=[r[0].split("/")[0] for r in REAL])
def test_real_scans_fit_their_preset(shared_data, rel, preset, source):
    det = _detect(shared_data / rel)
    p = SENSORS[preset]
    assert det.rings == p.n_beams and det.ring_source == source
    # the beams, top and bottom within a degree of the preset's (NCLT: after its 1 m origin offset is found)
    assert abs(det.fov_up_deg - max(p.beam_elevations())) < 1.0
    assert abs(det.fov_down_deg - min(p.beam_elevations())) < 1.6
    best = best_preset(det)
    assert best is not None and best.name == preset
    yaml_sensor = detected_sensor(det, "mine")
    assert (yaml_sensor.rows, yaml_sensor.cols) == (p.rows, p.cols)


def test_azimuth_resolution_of_real_scans(shared_data):
    # HDL-64E of KITTI: 0.17-0.18 deg (preset 2083 a turn); OS1-64: 1024 columns exactly; HDL-32E at 10 Hz: ~0.16 deg
    assert abs(_detect(shared_data / REAL[0][0]).azimuth_samples / SENSORS["hdl64"].azimuth_samples - 1) < 0.06
    assert _detect(shared_data / REAL[2][0]).azimuth_samples == 1024
    assert 2000 <= _detect(shared_data / REAL[3][0]).azimuth_samples <= 2300


def test_nclt_origin_offset(shared_data):
    det = _detect(shared_data / REAL[4][0])
    assert -1.2 < det.origin_height_m < -0.9  # the points are in a frame about 1 m above the HDL-32E
    assert _detect(shared_data / REAL[3][0]).origin_height_m == 0.0


def test_uniform_simulated_beams_and_shuffled_order():
    """A 16-ring scan with no preset of its own beam pattern (+10..-20 deg), points shuffled: the histogram
    tells its rings, no preset fits, and the YAML sensor has its 16 beams."""
    g = np.random.default_rng(0)
    beams = np.linspace(10.0, -20.0, 16)
    az = np.radians(np.arange(0, 360, 0.4))
    el, a = np.meshgrid(np.radians(beams), az, indexing="ij")
    r = g.uniform(5.0, 40.0, el.shape)
    pts = np.stack([r * np.cos(el) * np.cos(a), r * np.cos(el) * np.sin(a), r * np.sin(el)], -1).reshape(-1, 3)
    pts = pts[g.permutation(len(pts))].astype(np.float32)
    det = detect_sensor(pts)
    assert det.rings == 16 and det.ring_source == "elevation histogram"
    assert np.allclose(det.ring_elevations_deg, beams, atol=0.02)
    assert det.azimuth_samples == 900
    assert best_preset(det) is None and rank_presets(det)[0].ring_difference == 0  # vlp16 has 16 rings, other beams
    s = detected_sensor(det, "mine")
    assert (s.rows, s.cols) == (16, 900) and s.max_range_m == 40.0


def test_cli_writes_a_sensor_file_that_loads(shared_data, tmp_path):
    scan = shared_data / REAL[3][0]
    out = tmp_path / "my_lidar.yaml"
    r = runner.invoke(app, ["sensor", "detect", str(scan), "--out", str(out), "--name", "pair32"])
    assert r.exit_code == 0, r.output
    assert "32 rings" in r.output and "best fit: preset hdl32" in r.output
    s = load_sensor_file(out)
    assert (s.name, s.rows, s.cols) == ("pair32", 32, 900)
    assert abs(s.beam_elevations()[0] - 10.67) < 0.1 and abs(s.beam_elevations()[-1] + 30.67) < 0.1
    # the file works with --sensor
    r = runner.invoke(app, ["project", str(scan), "--sensor", str(out), "--out", str(tmp_path / "x.npy")])
    assert r.exit_code == 0 and "32/32 rows hold returns" in r.output
    # an existing file only with --force; a bad name is one error line
    r = runner.invoke(app, ["sensor", "detect", str(scan), "--out", str(out)])
    assert r.exit_code == 1 and "exists; pass --force" in r.output
    r = runner.invoke(app, ["sensor", "detect", str(scan), "--out", str(tmp_path / "b.yaml"), "--name", "hdl32"])
    assert r.exit_code == 1 and "preset's name" in r.output and not (tmp_path / "b.yaml").exists()


def test_project_says_which_preset_fits(shared_data, tmp_path):
    r = runner.invoke(app, ["project", str(shared_data / REAL[3][0]), "--sensor", "hdl64", "--out",
                            str(tmp_path / "x.npy")])
    assert r.exit_code == 0
    assert "not hdl64: preset hdl32 fits (--sensor hdl32)" in r.output
    r = runner.invoke(app, ["project", str(shared_data / REAL[0][0]), "--sensor", "hdl64", "--out",
                            str(tmp_path / "y.npy")])
    assert r.exit_code == 0 and "fits" not in r.output


def test_detect_errors_are_one_line(tmp_path):
    few = tmp_path / "few.npy"
    np.save(few, np.ones((50, 3), np.float32))
    r = runner.invoke(app, ["sensor", "detect", str(few)])
    assert r.exit_code == 1 and "error:" in r.output and "too few" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["sensor", "detect", str(tmp_path)])
    assert r.exit_code == 1 and "is a folder" in r.output


@pytest.mark.parametrize("preset", ["vlp32c", "os1-128", "os0-64"])
def test_simulated_scans_of_presets(tmp_path, preset):
    """The simulator's scan of a preset is detected as that preset: the VLP-32C's uneven beams, the OS1-128's 128
    rings, and the OS0-64 whose top beams see only sky (a fit with beams that had no return; its YAML has all 64)."""
    from oreos.datasets.factory import open_dataset
    from oreos.sim.sessions import simulate

    simulate(tmp_path / "sim", trajectory="loop", sessions=1, every=1, workers=1, max_frames=1, change=0.0, seed=3,
             sensor=preset)
    det = detect_sensor(open_dataset(tmp_path / "sim" / "sequences" / "00").read_points(0))
    fit = best_preset(det)
    assert fit is not None and fit.name == preset
    assert det.azimuth_samples == SENSORS[preset].azimuth_samples
    if preset == "os0-64":
        assert det.rings < 64 and fit.unseen_beams == 64 - det.rings
    else:
        assert det.rings == SENSORS[preset].n_beams and fit.unseen_beams == 0
    s = detected_sensor(det, "mine")
    assert (s.rows, s.cols) == (SENSORS[preset].rows, SENSORS[preset].cols)


# ------------------------------------------------------------------ detect, project and localize agree (issue 28)
# scan, its right preset, a clearly wrong one; all three judge it by oreos.sensors.fit.does_not_fit
AGREE = [
    ("kitti/sequences/00/velodyne/000000.bin", "hdl64", "vlp16"),
    ("kitti/sequences/08/velodyne/001500.bin", "hdl64", "vlp16"),
    ("nclt/2012-01-15/velodyne_sync/1326652795280148.bin", "hdl32", "mid360"),
    ("hdl32_pair/251370668.pcd", "hdl32", "hdl64"),
    ("hdl32_pair/251371071.pcd", "hdl32", "hdl64"),
    ("mulran/KAIST03/Scans/000000.pcd", "os1-64-mulran", "hdl64"),
    ("avia/hku_mb/scans/000000.pcd", "avia", "hdl64"),
    ("avia/hku_mb/scans/000200.pcd", "avia", "hdl64"),
    ("avia/hku_mb/scans/000456.pcd", "avia", "hdl64"),
]


class _OneScan:
    """A one-place dataset of ``points`` (the map the localizer judges a query with)."""

    def __init__(self, points):
        self.name, self.sensor, self.frame_ids, self.points = "one", None, [0], points
        self.poses = np.eye(4)[None]

    def __len__(self):
        return 1

    def read_points(self, i):
        return self.points


def _map_of(points, sensor):
    from localize_helpers import ProfileModel

    from oreos.localization.localizer import Localizer
    from oreos.map.place_map import PlaceMap

    model = ProfileModel()
    return Localizer(PlaceMap.build(_OneScan(points), model, sensor=sensor, every_m=None), model)


@pytest.fixture(scope="module")
def own_scans(shared_data):
    """A scan of each wrong preset's own LiDAR for its map: KITTI for hdl64, simulated ones for vlp16, mid360."""
    from oreos.sim.beams import LidarParams
    from oreos.sim.lidar import cast_scan
    from oreos.sim.scenes import SceneCache
    from oreos.sim.trajectory import LoopSpec, loop
    from oreos.sim.world import World, WorldConfig

    traj = loop(LoopSpec(length_m=200, laps=1, n_poses=20), seed=4)
    world = World(traj.route_xyz, WorldConfig(seed=5))
    cache = SceneCache(world, world.static, 80.0)
    scans = {n: cast_scan(cache, traj.poses[3], LidarParams.from_sensor(n), np.random.default_rng(0))
             for n in ("vlp16", "mid360")}
    scans["hdl64"] = read_scan(shared_data / "kitti/sequences/00/velodyne/000001.bin")
    return scans


@pytest.mark.parametrize(("rel", "right", "wrong"), AGREE, ids=[f"{r[0].split('/')[0]}-{r[0][-10:-4]}" for r in AGREE])
def test_detect_project_and_localize_agree_on_every_real_scan(shared_data, own_scans, tmp_path, rel, right, wrong):
    from oreos.sensors.detect import fitting_preset
    from oreos.sensors.fit import does_not_fit
    from oreos.cli.sensor import detect_points

    path = shared_data / rel
    points = read_scan(path, min_points=1)
    # detection: the right preset is the best fit, and the scan fits it as --sensor; the wrong one it does not
    det = detect_points(points, path)
    assert fitting_preset(points, det).name == right
    assert does_not_fit(points, SENSORS[right]) == ("", "")
    check, why = does_not_fit(points, SENSORS[wrong])
    assert check == "outside" and why
    r = runner.invoke(app, ["sensor", "detect", str(path)])
    assert r.exit_code == 0 and f"best fit: preset {right} (--sensor {right})" in r.output
    # project: no warning with the right preset, the same reason with the wrong one
    r = runner.invoke(app, ["project", str(path), "--sensor", right, "--out", str(tmp_path / "a.npy")])
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    r = runner.invoke(app, ["project", str(path), "--sensor", wrong, "--out", str(tmp_path / "b.npy")])
    said = " ".join(r.output.split())
    assert r.exit_code == 0 and f"does not fit sensor '{wrong}': {why}" in said, said
    assert f"not {wrong}: preset {right} fits (--sensor {right})" in said
    # localize: a map of the right sensor takes the scan; a map of the wrong sensor's own scans refuses it, same reason
    assert _map_of(points, right).localize(points).status != "other_sensor"
    res = _map_of(own_scans[wrong], wrong).localize(points)
    assert (res.status, res.reason) == ("other_sensor", f"scan does not fit the map's sensor '{wrong}': {why}")


def test_the_sensor_file_detect_writes_is_taken_by_project_build_map_and_localize(shared_data, tmp_path):
    """Issue 28's NCLT circle: detect wrote a 32-ring file, project and localize called the scan 39 rings and
    sent the user back to write the file. Now the file is the map's sensor and its scan is localized."""
    nclt = shared_data / REAL[4][0]
    yaml_file = tmp_path / "nclt.yaml"
    r = runner.invoke(app, ["sensor", "detect", str(nclt), "--out", str(yaml_file), "--name", "segway32"])
    assert r.exit_code == 0 and "best fit: preset hdl32" in r.output
    r = runner.invoke(app, ["project", str(nclt), "--sensor", str(yaml_file), "--out", str(tmp_path / "x.npy")])
    assert r.exit_code == 0 and "warning" not in r.output and "rings" not in r.output.split("wrote")[0]
    from oreos.io.writers import write_pcd

    src = tmp_path / "src"
    src.mkdir()
    write_pcd(src / "000000.pcd", read_scan(nclt))  # a folder of the one NCLT scan, with its pose
    (src / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    r = runner.invoke(app, ["build-map", str(src), "--sensor", str(yaml_file), "--every-m", "0", "--out",
                            str(tmp_path / "map")])
    assert r.exit_code == 0, r.output
    manifest = (tmp_path / "map" / "manifest.json").read_text()
    assert '"name": "segway32"' in manifest and '"model_input"' in manifest
    import json

    yaml_file.unlink()  # the map keeps the whole sensor
    r = runner.invoke(app, ["localize", str(tmp_path / "map"), str(nclt), "--json"])
    row = json.loads(r.stdout.splitlines()[0])
    assert row["success"] and row["status"] == "ok" and "hint" not in r.output, row["reason"]
