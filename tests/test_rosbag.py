"""ROS bags: PointCloud2 decoding, bags written by rosbags' own Writer (ROS 1, ROS 2 sqlite3 / MCAP, a bare MCAP),
poses from topics and files matched by time, every user error, and build-map / localize on bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from localize_helpers import StreetDataset, street_world
from typer.testing import CliRunner

pytest.importorskip("rosbags", reason="the ros extra (rosbags) is not installed: pip install -e '.[dev]'")


from oreos.cli.main import app  # noqa: E402
from oreos.datasets.factory import open_dataset  # noqa: E402
from oreos.datasets.bag_reader import header_stamp_ns, is_bag  # noqa: E402
from oreos.datasets.pose_tracks import PoseTrack, interpolate_poses  # noqa: E402
from oreos.datasets.rosbag import RosbagDataset  # noqa: E402
from oreos.errors import DatasetError, ScanReadError  # noqa: E402
from oreos.geometry import rotate_points_yaw, se2_to_matrix, wrap_deg, yaw_deg_of  # noqa: E402
from oreos.io import pointcloud2 as pc2  # noqa: E402
from oreos.io.bag_writer import (  # noqa: E402,F401 (the tests write their bags with oreos' own writer)
    CLOUD,
    KINDS,
    cloud_msg,
    odometry_msg,
    pose_stamped_msg,
    typestore,
    write_bag,
)

runner = CliRunner()
T0_NS = 1_700_000_000_000_000_000
"""Header stamps of the test bags start here (a Unix time, ns)."""


# --------------------------------------------------------------------------- writing bags with rosbags
def cloud_bag(path: Path, kind: str, scans: list[np.ndarray], *, topic: str = "/points", dt_ns: int = 100_000_000,
              fields: tuple[pc2.Field, ...] = pc2.XYZI_FLOAT32, extra: list[tuple[str, str, int, object]] = ()) -> Path:
    ts = typestore(kind)
    msgs = [(topic, CLOUD, T0_NS + i * dt_ns + 5_000_000, cloud_msg(ts, pc2.encode_pointcloud2(s, fields), T0_NS + i * dt_ns))
            for i, s in enumerate(scans)]
    return write_bag(path, kind, sorted([*msgs, *extra], key=lambda m: m[2]))


def scans3(seed: int = 0) -> list[np.ndarray]:
    g = np.random.default_rng(seed)
    return [np.c_[g.uniform(-30, 30, (400, 3)), g.random(400)].astype(np.float32) for _ in range(3)]


# --------------------------------------------------------------------------- PointCloud2 layouts
OUSTER = (pc2.Field("x", 0, pc2.FLOAT32), pc2.Field("y", 4, pc2.FLOAT32), pc2.Field("z", 8, pc2.FLOAT32),
          pc2.Field("intensity", 16, pc2.FLOAT32), pc2.Field("t", 20, pc2.UINT32),
          pc2.Field("reflectivity", 24, pc2.UINT16), pc2.Field("ring", 26, pc2.UINT8),
          pc2.Field("ambient", 28, pc2.UINT16), pc2.Field("range", 32, pc2.UINT32))
LAYOUTS = {
    "xyzi-float32": dict(fields=pc2.XYZI_FLOAT32),
    "ouster-48-bytes": dict(fields=OUSTER, point_step=48),
    "xyz-float64-no-intensity": dict(fields=pc2.packed_fields("xyz", [pc2.FLOAT64] * 3)[0]),
    "big-endian": dict(fields=pc2.XYZI_FLOAT32, is_bigendian=True),
    "organized-padded-rows": dict(fields=pc2.XYZI_FLOAT32, height=8, row_padding=12),
    "intensity-first-uint8": dict(fields=(pc2.Field("intensity", 0, pc2.UINT8), pc2.Field("z", 4, pc2.FLOAT32),
                                          pc2.Field("y", 8, pc2.FLOAT32), pc2.Field("x", 12, pc2.FLOAT32)),
                                  point_step=20),
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_pointcloud2_round_trip(layout):
    g = np.random.default_rng(1)
    pts = np.c_[g.uniform(-80, 80, (64, 3)), g.integers(0, 255, 64)].astype(np.float32)
    buf = pc2.encode_pointcloud2(pts, **LAYOUTS[layout])
    out = pc2.decode_pointcloud2(buf, "test")
    assert out.dtype == np.float32 and out.shape == (64, 4)
    has_i = any(f.name == "intensity" for f in buf.fields)
    np.testing.assert_array_equal(out[:, :3], pts[:, :3])
    np.testing.assert_array_equal(out[:, 3], pts[:, 3] if has_i else 0.0)


def test_pointcloud2_big_endian_bytes_are_big_endian():
    buf = pc2.encode_pointcloud2(np.array([[1.0, 2.0, 3.0, 4.0]], np.float32), is_bigendian=True)
    assert buf.data[:4] == np.array([1.0], ">f4").tobytes() == b"\x3f\x80\x00\x00"


def test_pointcloud2_keeps_no_return_pixels_for_the_cleaning():
    pts = np.array([[1, 2, 3, 0], [np.nan, np.nan, np.nan, 0]], np.float32)
    out = pc2.decode_pointcloud2(pc2.encode_pointcloud2(pts))
    assert np.isnan(out[1, :3]).all() and (out[0] == pts[0]).all()


@pytest.mark.parametrize("change, message", [
    (dict(point_step=10), "field 'z' (offset 8, 4 bytes) does not fit in point_step 10"),
    (dict(data=b"\0" * 40), "data is truncated (40 bytes, 64 needed"),
    (dict(row_step=32), "row_step 32 is less than width 4 x point_step 16"),
    (dict(fields=(pc2.Field("x", 0, 9), *pc2.XYZI_FLOAT32[1:])), "field 'x' has unknown datatype 9"),
    (dict(fields=pc2.XYZI_FLOAT32[1:]), "has no 'x' field (fields: y z intensity)"),
    (dict(fields=(*pc2.XYZI_FLOAT32, pc2.Field("x", 0, pc2.FLOAT32))), "more than one 'x' field"),
])
def test_pointcloud2_malformed_is_one_scan_read_error(change, message):
    from dataclasses import replace

    buf = replace(pc2.encode_pointcloud2(np.zeros((4, 4), np.float32)), **change)
    with pytest.raises(ScanReadError, match="^bag.bag:/points#3: PointCloud2 ") as err:
        pc2.decode_pointcloud2(buf, "bag.bag:/points#3")
    assert message in str(err.value)


def test_header_stamp_from_raw_bytes():
    for kind in ("ros1", "db3"):
        ts = typestore(kind)
        msg = cloud_msg(ts, pc2.encode_pointcloud2(np.zeros((2, 4), np.float32)), T0_NS + 123)
        raw = ts.serialize_ros1(msg, CLOUD) if kind == "ros1" else ts.serialize_cdr(msg, CLOUD)
        assert header_stamp_ns(bytes(raw), ros2=kind != "ros1") == T0_NS + 123


# --------------------------------------------------------------------------- reading bags
@pytest.mark.parametrize("kind", KINDS)
def test_bag_scans_read_back_exactly_in_any_order(tmp_path, kind):
    scans = scans3()
    bag = cloud_bag(tmp_path / "b", kind, scans, fields=OUSTER if kind == "ros1" else pc2.XYZI_FLOAT32)
    assert is_bag(bag)
    with open_dataset(bag) as ds:
        assert isinstance(ds, RosbagDataset) and len(ds) == 3 and ds.frame_ids == [0, 1, 2] and ds.poses is None
        assert ds.topic == "/points" and ds.label(1) == f"{bag}:/points#1"
        np.testing.assert_array_equal(ds.times_s, (T0_NS + np.arange(3) * 100_000_000) / 1e9)  # header stamps
        for i in (0, 1, 2, 2, 0, 1):
            np.testing.assert_array_equal(ds.read_points(i), scans[i])


def test_a_bag_message_out_of_range_is_one_clear_error(tmp_path):
    from oreos.errors import OreosError

    scans = scans3()
    bag = cloud_bag(tmp_path / "b", "ros1", scans)
    with open_dataset(bag) as ds:
        np.testing.assert_array_equal(ds.read_frame(2), scans[2])
        with pytest.raises(OreosError, match=rf"^{bag}: no position 3: it has 3 frames, positions 0\.\.2$"):
            ds.read_points(3)
        with pytest.raises(OreosError, match=rf"^{bag}: no frame 7: its 3 frames are 0-2$"):
            ds.by_frame(7)


def test_db3_or_mcap_file_inside_its_folder_opens_the_folder(tmp_path):
    bag = cloud_bag(tmp_path / "b", "db3", scans3())
    with RosbagDataset(next(bag.glob("*.db3"))) as ds:
        assert len(ds) == 3


def test_messages_with_one_record_time_and_a_zero_stamp(tmp_path):
    """Two clouds recorded at the same instant, one with a zero header stamp (the record time is used)."""
    ts = typestore("ros1")
    a, b = scans3()[:2]
    msgs = [("/points", CLOUD, T0_NS, cloud_msg(ts, pc2.encode_pointcloud2(a), T0_NS - 7)),
            ("/points", CLOUD, T0_NS, cloud_msg(ts, pc2.encode_pointcloud2(b), 0))]
    with RosbagDataset(write_bag(tmp_path / "same", "ros1", msgs)) as ds:
        assert [r.rank for r in ds.refs] == [0, 1]
        np.testing.assert_array_equal(ds.times_s, [(T0_NS - 7) / 1e9, T0_NS / 1e9])
        np.testing.assert_array_equal(ds.read_points(1), b)
        np.testing.assert_array_equal(ds.read_points(0), a)


def _track_poses(n: int) -> np.ndarray:
    return np.stack([se2_to_matrix(2.0 * i, 0.5 * i, 10.0 * i, 1.7) for i in range(n)])


@pytest.mark.parametrize("kind, pose_type", [("ros1", "nav_msgs/msg/Odometry"), ("mcap", "geometry_msgs/msg/PoseStamped"),
                                             ("db3", "nav_msgs/msg/Odometry")])
def test_poses_from_a_topic_interpolated_at_the_scan_stamps(tmp_path, kind, pose_type):
    """Poses at 20 Hz, offset by 25 ms from the 10 Hz scans: each scan gets the pose halfway between two."""
    ts = typestore(kind)
    make = odometry_msg if pose_type.startswith("nav") else pose_stamped_msg
    track = _track_poses(8)
    stamps = [T0_NS - 25_000_000 + i * 50_000_000 for i in range(8)]
    extra = [("/odom", pose_type, s + 1000, make(ts, T, s)) for s, T in zip(stamps, track)]
    bag = cloud_bag(tmp_path / "p", kind, scans3(), extra=extra)
    with open_dataset(bag, pose_topic="/odom") as ds:
        assert ds.poses.shape == (3, 4, 4)
        for i in range(3):  # scan i at T0 + 100 ms * i, between poses 2i and 2i+1
            want = se2_to_matrix(2.0 * (2 * i + 0.5), 0.5 * (2 * i + 0.5), 10.0 * (2 * i + 0.5), 1.7)
            np.testing.assert_allclose(ds.poses[i], want, atol=1e-5)  # float64 seconds near 1.7e9 s: 0.24 us steps


def test_scans_beyond_the_pose_track_are_left_out(tmp_path, caplog):
    ts = typestore("ros1")
    extra = [("/odom", "nav_msgs/msg/Odometry", T0_NS + s, odometry_msg(ts, np.eye(4), T0_NS + s)) for s in (0, 50_000_000)]
    bag = cloud_bag(tmp_path / "q", "ros1", scans3(), extra=extra)
    with RosbagDataset(bag, pose_topic="/odom") as ds:
        assert len(ds) == 2 and ds.frame_ids == [0, 1] and ds.label(1).endswith("#1")  # scan 2 is 150 ms past the last
    assert "1 of 3 scans of /points have no pose" in caplog.text


def test_poses_from_a_tum_file_by_time_and_a_kitti_file_by_order(tmp_path):
    bag = cloud_bag(tmp_path / "f", "db3", scans3())
    tum = tmp_path / "traj.tum"
    tum.write_text("# t x y z qx qy qz qw\n" + "".join(
        f"{(T0_NS + i * 100_000_000) / 1e9:.9f} {i} {2 * i} 0 0 0 {np.sin(np.radians(15 * i)):.12f} "
        f"{np.cos(np.radians(15 * i)):.12f}\n" for i in range(3)))
    with RosbagDataset(bag, poses_file=tum) as ds:
        assert len(ds) == 3
        for i in range(3):
            np.testing.assert_allclose(ds.poses[i], se2_to_matrix(i, 2 * i, 30.0 * i), atol=1e-6)
    kitti = tmp_path / "traj.kitti"
    kitti.write_text("".join(" ".join(f"{v:.9f}" for v in T[:3].ravel()) + "\n" for T in _track_poses(3)))
    with RosbagDataset(bag, poses_file=kitti) as ds:
        np.testing.assert_allclose(ds.poses, _track_poses(3))
    kitti.write_text(kitti.read_text().split("\n", 1)[1])
    with pytest.raises(DatasetError, match="2 KITTI poses for 3 messages of /points"):
        RosbagDataset(bag, poses_file=kitti)
    far = tmp_path / "far.tum"
    far.write_text("10.0 0 0 0 0 0 0 1\n11.0 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"no pose of .*far.tum matches a scan of /points \(poses 10.000..11.000 s"):
        RosbagDataset(bag, poses_file=far)


def test_interpolation_rule():
    track = PoseTrack(np.array([0.0, 0.1, 1.0]), _track_poses(3), "t")
    poses, found = interpolate_poses(track, np.array([-0.2, -0.05, 0.05, 0.1, 0.5, 1.08]), max_dt_s=0.1)
    assert found.tolist() == [False, True, True, True, False, True]  # 0.5: its neighbours are 0.9 s apart
    np.testing.assert_allclose(poses[2], se2_to_matrix(1.0, 0.25, 5.0, 1.7), atol=1e-9)
    # a pose a TUM file's rounding away from the stamp is the scan's own, also beside a gap of 0.9 s
    poses, found = interpolate_poses(track, np.array([0.1000004, 0.9999996]), max_dt_s=0.1)
    assert found.tolist() == [True, True]
    np.testing.assert_array_equal(poses, track.poses[[1, 2]])


# --------------------------------------------------------------------------- user errors
def test_bag_errors_are_one_line_dataset_errors(tmp_path):
    ts = typestore("ros1")
    odom = [("/odom", "nav_msgs/msg/Odometry", T0_NS, odometry_msg(ts, np.eye(4), T0_NS))]
    bag = cloud_bag(tmp_path / "e", "ros1", scans3(), extra=odom)
    cases = [
        (dict(topic="/velodyne_points"), f"{bag}: no topic '/velodyne_points' in the bag (topics: /odom "
                                         "(nav_msgs/Odometry), /points (sensor_msgs/PointCloud2))"),
        (dict(topic="/odom"), f"{bag}: topic /odom holds nav_msgs/msg/Odometry messages, not sensor_msgs/PointCloud2"),
        (dict(pose_topic="/points"), "topic /points holds sensor_msgs/msg/PointCloud2 messages, not nav_msgs/Odometry"),
        (dict(pose_topic="/tf"), "no topic '/tf' in the bag"),
        (dict(pose_topic="/odom", poses_file="x.txt"), "not both"),
    ]
    for kwargs, message in cases:
        with pytest.raises(DatasetError) as err:
            RosbagDataset(bag, **kwargs)
        assert message in str(err.value) and "\n" not in str(err.value), (kwargs, str(err.value))
    two = cloud_bag(tmp_path / "two", "mcap", scans3(),
                    extra=[("/other", CLOUD, T0_NS, cloud_msg(typestore("mcap"), pc2.encode_pointcloud2(scans3()[0]), T0_NS))])
    with pytest.raises(DatasetError, match="2 PointCloud2 topics; name one with --topic"):
        RosbagDataset(two)
    with pytest.raises(DatasetError, match="no PointCloud2 topics"):
        RosbagDataset(write_bag(tmp_path / "odom_only", "ros1", odom))
    with pytest.raises(DatasetError, match="no such bag"):
        RosbagDataset(tmp_path / "missing.bag")


@pytest.mark.parametrize("kind", ["ros1", "bare-mcap", "db3"])
def test_corrupt_bags(tmp_path, kind):
    bag = cloud_bag(tmp_path / "c", kind, scans3())
    victim = bag if bag.is_file() else next(bag.glob("*.db3"))
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])  # cut in the middle
    garbage = tmp_path / f"garbage{bag.suffix or '.bag'}"
    garbage.write_bytes(b"this is no bag at all" * 10)
    for path in (bag, garbage if kind != "db3" else bag):
        try:
            ds = RosbagDataset(path)
        except DatasetError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc)
            continue
        with ds:  # the index survived (ROS 1 keeps it at the end): reading the messages says what is wrong
            with pytest.raises(ScanReadError, match=f"{path}:/points#"):
                for i in range(len(ds)):
                    ds.read_points(i)


def test_db3_file_without_its_metadata_and_a_plain_folder(tmp_path):
    bag = cloud_bag(tmp_path / "m", "db3", scans3())
    (bag / "metadata.yaml").unlink()
    with pytest.raises(DatasetError, match="needs the metadata.yaml of its rosbag2 folder"):
        RosbagDataset(next(bag.glob("*.db3")))
    with pytest.raises(DatasetError, match="a folder without metadata.yaml is no rosbag2 bag"):
        RosbagDataset(bag)


def test_a_message_of_too_few_points_is_a_scan_read_error(tmp_path):
    bag = cloud_bag(tmp_path / "few", "ros1", [np.ones((3, 4), np.float32), np.full((5, 4), np.nan, np.float32)])
    with RosbagDataset(bag) as ds:
        for i in range(2):
            with pytest.raises(ScanReadError, match=f"{bag}:/points#{i}: only"):
                ds.read_points(i)


# --------------------------------------------------------------------------- the CLI on bags
@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A 4-place street as a ROS 1 bag with odometry at 20 Hz, a query bag (MCAP), and a tiny oreos-eq."""
    import torch

    from oreos.models.base import ModelConfig
    from oreos.models.registry import build_model
    from oreos.models.weights import save_weights

    root = tmp_path_factory.mktemp("bags")
    ds = StreetDataset(street_world(), n=4, step_m=15.0)
    scans = [ds.read_points(i) for i in range(4)]
    ts = typestore("ros1")
    odom = []  # the car drives 15 m per 100 ms along +x; poses every 50 ms, 10 ms before the scans
    for j in range(-1, 8):
        s = T0_NS + j * 50_000_000 - 10_000_000
        odom.append(("/odom", "nav_msgs/msg/Odometry", s, odometry_msg(ts, se2_to_matrix(10.0 + 7.5 * j - 1.5, 0, 0, 1.73), s)))
    bag = cloud_bag(root / "drive", "ros1", scans, extra=odom)
    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", place_dim=32, orient_dim=8,
                      extra={"trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 32, "orient_hidden": 8})
    weights, _ = save_weights(build_model(cfg), root / "tiny_eq")
    elsewhere = StreetDataset(street_world(seed=5), n=3, step_m=15.0).read_points(1)
    queries = cloud_bag(root / "queries", "mcap", [rotate_points_yaw(scans[2], 90.0), elsewhere], topic="/os_cloud")
    return {"root": root, "bag": bag, "weights": weights, "ds": ds, "queries": queries}


@pytest.fixture(scope="module")
def bag_map(street):
    out = street["root"] / "map"
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--topic", "/points", "--pose-topic", "/odom",
                            "--every-m", "0", "--weights", str(street["weights"]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "4 places from bag-drive-points" in r.output
    return out


def test_build_map_from_a_bag_uses_the_interpolated_poses(street, bag_map):
    from oreos.map.place_map import PlaceMap

    pm = PlaceMap.load(bag_map, verify=False)
    np.testing.assert_allclose(pm.poses, street["ds"].poses, atol=1e-5)
    assert pm.frame_ids.tolist() == [0, 1, 2, 3]


def test_a_bag_map_records_its_pose_source_and_merges_only_with_its_frame(street, bag_map, tmp_path):
    """A map's world frame is its dataset and its pose source (issue 26): the same bag with poses from a TUM file
    may be another frame, and merging says so."""
    import json

    frame = json.loads((bag_map / "manifest.json").read_text())["build"]["world_frame"]
    assert frame == {"dataset": str(street["bag"].resolve()), "poses": "topic /odom"}
    tum = tmp_path / "gt.tum"
    tum.write_text("".join(f"{t:.9f} {10.0 + 150.0 * (t - T0_NS / 1e9):.6f} 0 1.73 0 0 0 1\n"
                           for t in (T0_NS + np.arange(-1, 8) * 50_000_000) / 1e9))
    by_file = tmp_path / "by_file"
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--poses", str(tum), "--every-m", "0", "--weights",
                            str(street["weights"]), "--out", str(by_file)])
    assert r.exit_code == 0, r.output
    other = json.loads((by_file / "manifest.json").read_text())["build"]["world_frame"]
    assert other == {"dataset": str(street["bag"].resolve()), "poses": str(tum.resolve())}
    r = runner.invoke(app, ["map", "merge", str(bag_map), str(by_file), "--out", str(tmp_path / "ab")])
    assert r.exit_code == 1 and f"from {tum.resolve()}, against the poses of" in r.output, r.output
    r = runner.invoke(app, ["map", "merge", str(bag_map), str(bag_map), "--out", str(tmp_path / "aa")])
    assert r.exit_code == 0, r.output  # one frame: no flag


def test_build_map_from_a_bag_without_poses_says_how_to_give_them(street, tmp_path):
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--weights", str(street["weights"]), "--out", str(tmp_path / "m")])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "a map needs the pose of every scan; give --pose-topic TOPIC (pose topics in the bag: /odom)" in r.output
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--topic", "/nope", "--pose-topic", "/odom",
                            "--weights", str(street["weights"]), "--out", str(tmp_path / "m")])
    assert r.exit_code == 1 and "error:" in r.output and "no topic '/nope' in the bag" in r.output
    assert not (tmp_path / "m").exists()


def test_build_map_bag_options_on_other_data_are_refused(street, tmp_path):
    folder = tmp_path / "scans"
    folder.mkdir()
    r = runner.invoke(app, ["build-map", str(folder), "--topic", "/points", "--out", str(tmp_path / "m")])
    assert r.exit_code == 1 and "--topic and --pose-topic are for ROS bags" in r.output


def test_localize_every_message_of_a_bag(street, bag_map):
    r = runner.invoke(app, ["localize", str(bag_map), str(street["queries"]), "--topic", "/os_cloud", "--json", "--k", "4"])
    assert r.exit_code == 3, r.output  # the second message is of another street
    good, other = (json.loads(line) for line in r.stdout.splitlines())
    assert good["scan"] == f"{street['queries']}:/os_cloud#0" and other["scan"].endswith("/os_cloud#1")
    assert good["time_s"] == T0_NS / 1e9 and other["time_s"] == (T0_NS + 100_000_000) / 1e9
    T = street["ds"].poses[2]
    assert good["success"] is True and good["candidate"] == 2, good
    assert abs(good["x"] - T[0, 3]) < 0.1 and abs(wrap_deg(good["yaw_deg"] - (yaw_deg_of(T) - 90.0))) < 0.5
    M = np.array(good["T_world_scan"])
    assert M.shape == (4, 4) and M[3].tolist() == [0, 0, 0, 1]
    assert abs(M[0, 3] - good["x"]) < 1e-4 and abs(yaw_deg_of(M) - good["yaw_deg"]) < 1e-3
    assert other["success"] is False and other["T_world_scan"] is None
    t = runner.invoke(app, ["localize", str(bag_map), str(street["queries"]), "--k", "4"])
    assert t.exit_code == 3 and "queries#0" in t.stdout and "queries#1" in t.stdout
    assert "2 scans: 1 localized, 1 not localized, 0 unreadable" in t.output


def test_localize_bag_errors(street, bag_map, tmp_path):
    r = runner.invoke(app, ["localize", str(bag_map), str(street["queries"]), "--topic", "/points"])
    assert r.exit_code == 1 and "error:" in r.output and "no topic '/points' in the bag" in r.output
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 50)
    r = runner.invoke(app, ["localize", str(bag_map), str(broken)])
    assert r.exit_code == 1 and f"error: {broken}: cannot read the bag" in r.output and "Traceback" not in r.output
    scan = tmp_path / "s.bin"
    street["ds"].read_points(0).tofile(scan)
    r = runner.invoke(app, ["localize", str(bag_map), str(scan), "--topic", "/points"])
    assert r.exit_code == 1 and "no bag is given" in r.output


def test_real_kitti_scans_through_a_bag(shared_data, tmp_path):
    """Real HDL-64E scans in an Ouster-like layout, ROS 1 and MCAP: read back bit for bit, poses by KITTI file."""
    from oreos.datasets.kitti import KittiSequence

    seq = KittiSequence(shared_data / "kitti" / "sequences" / "00")
    scans = [seq.read_points(i) for i in range(3)]
    kitti = tmp_path / "poses.txt"
    kitti.write_text("".join(" ".join(f"{v:.12f}" for v in T[:3].ravel()) + "\n" for T in seq.poses[:3]))
    for kind in ("ros1", "mcap"):
        bag = cloud_bag(tmp_path / f"k_{kind}", kind, scans, fields=OUSTER)
        with open_dataset(bag, poses_file=kitti) as ds:
            for i in range(3):
                np.testing.assert_array_equal(ds.read_points(i), scans[i])
            np.testing.assert_allclose(ds.poses, seq.poses[:3], atol=1e-9)


def test_localize_a_bag_poses_out_stamps_are_the_header_stamps(street, bag_map, tmp_path):
    out = tmp_path / "bag.tum"
    r = runner.invoke(app, ["localize", str(bag_map), str(street["queries"]), "--k", "4", "--poses-out", str(out)])
    assert r.exit_code == 3, r.output
    rows = [ln.split() for ln in out.read_text().splitlines() if not ln.startswith("#")]
    assert len(rows) == 1 and rows[0][0] == "1700000000.000000"
    assert "a bag message's header stamp" in out.read_text()


def test_localize_shows_a_progress_bar_on_a_terminal_and_keeps_stdout_clean(street, bag_map, monkeypatch):
    import io

    from rich.console import Console

    import oreos.cli.localize as cli_localize

    term = io.StringIO()
    monkeypatch.setattr(cli_localize, "err_console", Console(file=term, force_terminal=True, width=100))
    r = runner.invoke(app, ["localize", str(bag_map), str(street["queries"]), "--k", "4", "--json"])
    assert r.exit_code == 3
    assert [json.loads(line)["scan"][-2:] for line in r.stdout.splitlines()] == ["#0", "#1"]  # only JSON on stdout
    text = term.getvalue()
    assert "localizing" in text and "1 localized" in text
    assert "2 scans: 1 localized, 1 not localized, 0 unreadable" in text  # the summary line ends the run
    assert cli_localize._show_progress(5, as_json=False) and not cli_localize._show_progress(1, as_json=False)
    monkeypatch.setattr(cli_localize, "console", Console(file=io.StringIO(), force_terminal=True))
    assert not cli_localize._show_progress(5, as_json=True)  # JSON lines to the terminal already show the progress


def test_build_map_from_a_bag_with_a_tum_poses_file(street, tmp_path):
    from oreos.io.trajectory_writers import StampedPose, write_trajectory
    from oreos.map.place_map import PlaceMap

    tum = tmp_path / "gt.tum"
    write_trajectory(tum, [StampedPose((T0_NS + i * 100_000_000) / 1e9, T) for i, T in enumerate(street["ds"].poses)], "tum")
    out = tmp_path / "m"
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--poses", str(tum), "--every-m", "0",
                            "--weights", str(street["weights"]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    np.testing.assert_allclose(PlaceMap.load(out, verify=False).poses, street["ds"].poses, atol=1e-5)
    r = runner.invoke(app, ["build-map", str(street["bag"]), "--poses", str(tum), "--pose-topic", "/odom",
                            "--weights", str(street["weights"]), "--out", str(tmp_path / "m2")])
    assert r.exit_code == 1 and "not both" in r.output


def test_pointcloud2_fuzz_decodes_or_says_why():
    """Random layouts and bytes: an (h*w, 4) float32 array or one ScanReadError, nothing else."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    field = st.builds(pc2.Field, st.sampled_from(["x", "y", "z", "intensity", "t", "x"]), st.integers(-2, 40),
                      st.integers(0, 10), st.integers(0, 3))

    @settings(max_examples=200, deadline=None, derandomize=True, database=None)
    @given(st.integers(0, 4), st.integers(0, 6), st.lists(field, max_size=6), st.booleans(), st.integers(0, 48),
           st.integers(0, 300), st.binary(max_size=600))
    def check(height, width, fields, big, step, row_step, data):
        buf = pc2.CloudBuffer(height, width, tuple(fields), big, step, row_step, data)
        try:
            out = pc2.decode_pointcloud2(buf, "fuzz")
        except ScanReadError as exc:
            assert str(exc).startswith("fuzz: PointCloud2 ") and "\n" not in str(exc)
            return
        assert out.shape == (height * width, 4) and out.dtype == np.float32

    check()
