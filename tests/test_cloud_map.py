"""A prebuilt point-cloud map + a trajectory as a dataset (build-map --from-cloud): the map the simulator's
scans make, rendered at each pose like the sensor would see it; a map built from it localizes real scans."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from oreos.datasets.cloud_map import CloudMapDataset, render_scan
from oreos.errors import ScanReadError
from oreos.geometry import transform_points, yaw_deg_of
from oreos.sensors import SENSORS


def test_render_keeps_the_nearest_point_of_a_pixel_and_the_field_of_view():
    hdl64 = SENSORS["hdl64"]
    az = np.radians(np.linspace(-30, 30, 400))
    el = np.radians(np.linspace(-20, 1, 60))
    a, e = np.meshgrid(az, el)
    front = np.c_[(10 * np.cos(e) * np.cos(a)).ravel(), (10 * np.cos(e) * np.sin(a)).ravel(), (10 * np.sin(e)).ravel()]
    behind = front * 2.0  # the same directions, 20 m away: hidden by the first wall
    above = np.array([[10.0, 0.0, 5.0]])  # 26.6 deg up: outside the HDL-64E's +2 deg
    cloud = np.c_[np.concatenate([front, behind, above]), np.zeros(len(front) * 2 + 1)].astype(np.float32)
    seen = render_scan(cloud, hdl64)
    r = np.linalg.norm(seen[:, :3], axis=1)
    assert np.all(r < 10.01)  # the far wall is hidden, the point above the field of view left out
    assert len(seen) > 1000 and seen.dtype == np.float32 and seen.shape[1] == 4
    flat = project_pixels(seen, hdl64)
    assert len(np.unique(flat)) == len(flat)  # one point a pixel


def project_pixels(points: np.ndarray, sensor) -> np.ndarray:
    from oreos.sensors.projection import _pixel_coordinates

    return _pixel_coordinates(points, sensor)[0]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """Two simulated drives through one town; the map cloud is the first drive's scans in the world frame."""
    from oreos.datasets.factory import open_dataset
    from oreos.sim.realism import Realism
    from oreos.sim.sessions import simulate

    root = tmp_path_factory.mktemp("cloudmap")
    # no realism effects: with the mounting attitude (a pitch a session and a scan, c1f9049) only 86 % of a
    # rendered scan's points lay within 25 cm of the real one; this test is about rendering, not the simulator
    simulate(root / "sim", trajectory="loop", sessions=1, every=1, workers=1, max_frames=8, change=0.0, seed=3,
             realism=Realism.none())
    drive = open_dataset(root / "sim" / "sequences" / "00")
    cloud = np.concatenate([np.c_[transform_points(drive.read_points(i)[:, :3], drive.poses[i]),
                                  drive.read_points(i)[:, 3]] for i in range(len(drive))]).astype(np.float32)
    cloud = cloud[:: 2]  # a SLAM map is thinner than the scans it was made of
    np.save(root / "map_cloud.npy", cloud)
    traj = root / "traj.txt"
    traj.write_text("".join(" ".join(f"{v:.9e}" for v in T[:3].ravel()) + "\n" for T in drive.poses[::2]))
    return {"root": root, "drive": drive, "cloud": root / "map_cloud.npy", "traj": traj}


def test_rendered_scans_look_like_the_real_scan_of_the_pose(sim):
    ds = CloudMapDataset(sim["cloud"], sim["traj"], sensor="hdl64")
    assert len(ds) == 4 and ds.poses is not None and np.allclose(ds.poses, sim["drive"].poses[::2])
    rendered, real = ds.read_points(1), sim["drive"].read_points(2)
    dist, _ = cKDTree(real[:, :3]).query(rendered[:, :3])
    assert np.mean(dist < 0.25) > 0.9  # in the place's LiDAR frame, where the real scan is
    assert 0.3 * len(real) < len(rendered) <= SENSORS["hdl64"].rows * SENSORS["hdl64"].cols


def test_a_pose_outside_the_map_is_one_error(sim, tmp_path):
    far = tmp_path / "far.txt"
    far.write_text("1 0 0 5000 0 1 0 5000 0 0 1 0\n")
    with pytest.raises(ScanReadError, match="a pose outside the map"):
        CloudMapDataset(sim["cloud"], far).read_points(0)


def test_a_map_from_the_cloud_localizes_the_scans_between_its_places(sim):
    from oreos.localization.localizer import Localizer, load_model
    from oreos.map.place_map import PlaceMap

    model = load_model()  # the shipped weights
    pm = PlaceMap.build(CloudMapDataset(sim["cloud"], sim["traj"], sensor="hdl64"), model, every_m=None)
    assert len(pm) == 4 and pm.info["dataset_name"] == "cloud-map_cloud"
    loc = Localizer(pm, model)
    drive = sim["drive"]
    ok = 0
    for i in (1, 3, 5):  # the real scans of the poses between the map's places (about 1 m from the nearest)
        res, T = loc.localize(drive.read_points(i)), drive.poses[i]
        if res.success:
            ok += 1
            assert np.hypot(res.x_m - T[0, 3], res.y_m - T[1, 3]) < 0.2
            assert abs((res.yaw_deg - yaw_deg_of(T) + 180) % 360 - 180) < 1.0
    assert ok >= 2


def test_build_map_of_a_cloud_file_and_a_poses_file(sim):
    from typer.testing import CliRunner

    from oreos.cli.main import app

    runner = CliRunner()
    out = sim["root"] / "map"
    r = runner.invoke(app, ["build-map", str(sim["cloud"]), "--poses", str(sim["traj"]), "--every-m", "0",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "4 places from" in r.output and "cloud-map_cloud" in r.output
    r = runner.invoke(app, ["localize", str(out), "--json", str(sim["root"] / "sim/sequences/00/velodyne/000003.bin")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["build-map", str(sim["cloud"]), "--out", str(sim["root"] / "map2")])
    assert r.exit_code == 1 and "with the poses of places (--poses FILE) is a prebuilt map" in r.output


def test_from_cloud_is_the_positional_cloud_and_needs_its_poses(sim):
    from typer.testing import CliRunner

    from oreos.cli.main import app
    from oreos.map.place_map import PlaceMap

    runner = CliRunner()
    outs = [sim["root"] / "map_pos", sim["root"] / "map_opt"]
    r = runner.invoke(app, ["build-map", str(sim["cloud"]), "--poses", str(sim["traj"]), "--every-m", "0",
                            "--out", str(outs[0])])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["build-map", "--from-cloud", str(sim["cloud"]), "--poses", str(sim["traj"]), "--every-m",
                            "0", "--out", str(outs[1])])
    assert r.exit_code == 0, r.output
    a, b = (PlaceMap.load(o) for o in outs)
    assert len(a) == len(b) == 4 and np.array_equal(a.v, b.v) and np.array_equal(a.poses, b.poses)
    for args, msg in (
        (["--from-cloud", str(sim["cloud"])], "give the places' poses with --poses FILE"),
        ([str(sim["cloud"]), "--from-cloud", str(sim["cloud"]), "--poses", str(sim["traj"])], "not both"),
        (["--from-cloud", str(sim["root"]), "--poses", str(sim["traj"])], "a map cloud is one .pcd, .ply, .npy or .bin"),
        ([], "give the dataset (DATA) or a map cloud with --from-cloud"),
    ):
        r = runner.invoke(app, ["build-map", *args, "--out", str(sim["root"] / "map_bad")])
        assert r.exit_code == 1 and msg in " ".join(r.output.split()) and "Traceback" not in r.output, r.output
