"""Datasets: the real KITTI/NCLT files, the folder format, the factory, sampling helpers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.datasets import open_dataset
from oreos.datasets.folder import FolderDataset, read_poses_file
from oreos.datasets.kitti import KittiSequence, kitti_poses_in_lidar_frame, read_calib_tr, write_kitti_poses_text
from oreos.datasets.nclt import NcltSession
from oreos.datasets.sampling import nearest_within, sample_by_distance, split_by_time
from oreos.errors import DatasetError
from oreos.geometry import pose2d, relative, se2_to_matrix
from oreos.io.writers import write_kitti_bin, write_pcd


def test_kitti00_partial_indexed_by_file_name(shared_data):
    ds = open_dataset(shared_data / "kitti/sequences/00")
    assert isinstance(ds, KittiSequence)
    assert ds.frame_ids == [0, 1, 2, 3, 4, 5, 15, 94, 95, 198, 199]
    # frame 15 gets timestamp 15 and pose 15 of the full files, not the 7th
    times = np.loadtxt(shared_data / "kitti/sequences/00/times.txt")
    assert ds.times_s[6] == times[15]
    assert np.allclose(ds.poses[0], np.eye(4), atol=1e-6)  # frame 0 is the origin of the LiDAR frame
    # z up: consecutive frames move in the plane, about 0.86 m apart
    step = relative(ds.poses[0], ds.poses[1])
    assert abs(step[2, 3]) < 0.05 and 0.8 < np.hypot(*step[:2, 3]) < 0.95
    fr = ds[6]
    assert fr.frame_id == 15 and fr.points.shape[1] == 4


def test_kitti08_reverse_loop_ground_truth(shared_data):
    ds = open_dataset(shared_data / "kitti/sequences/08")
    assert ds.frame_ids == [720, 1500]
    rel = pose2d(relative(ds.poses[0], ds.poses[1]))
    # the README's figures: t = (-2.06, -2.06, -1.05) m, yaw -148.5 deg
    assert rel.x_m == pytest.approx(-2.06, abs=0.01) and rel.y_m == pytest.approx(-2.06, abs=0.01)
    assert rel.yaw_deg == pytest.approx(-148.5, abs=0.1)


def test_kitti_pose_conversion_round_trip(shared_data):
    Tr = read_calib_tr(shared_data / "kitti/sequences/00/calib.txt")
    T = np.stack([se2_to_matrix(1, 2, 30), se2_to_matrix(-4, 0.5, -170)])
    text = write_kitti_poses_text(T, Tr)
    P = np.array([[float(v) for v in line.split()] for line in text.splitlines()]).reshape(-1, 3, 4)
    P4 = np.tile(np.eye(4), (2, 1, 1))
    P4[:, :3] = P
    np.testing.assert_allclose(kitti_poses_in_lidar_frame(P4, Tr), T, atol=1e-7)


def test_nclt_session(shared_data, tmp_path):
    ds = open_dataset(shared_data / "nclt/2012-01-15")
    assert isinstance(ds, NcltSession) and len(ds) == 1 and ds.poses is None
    assert ds.times_s[0] == pytest.approx(1326652795.280148)
    assert ds[0].points.shape == (23546, 4)


def test_nclt_groundtruth_matching(tmp_path):
    velo = tmp_path / "2012-01-15" / "velodyne_sync"
    velo.mkdir(parents=True)
    raw = np.zeros(200, dtype=[("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("i", "u1"), ("l", "u1")])
    raw["x"] = 21000
    for ut in (1_000_000, 2_000_000, 9_000_000):
        raw.tofile(velo / f"{ut}.bin")
    # ground truth at 1.02 s and 2.0 s, z-down NED with yaw 90 deg; none near 9 s
    gt = "1020000,1.0,2.0,-0.5,0,0,1.5707963\n2000000,3.0,4.0,-0.5,0,0,0\n"
    (tmp_path / "2012-01-15" / "groundtruth_2012-01-15.csv").write_text(gt)
    ds = NcltSession(tmp_path / "2012-01-15")
    assert ds.frame_ids == [1_000_000, 2_000_000]  # the 9 s scan has no ground truth within 0.1 s
    assert ds.poses.shape == (2, 4, 4)
    # z-up: positions (x, -y), height flipped (+0.5 body, velodyne 0.957 above it)
    assert ds.poses[1][0, 3] == pytest.approx(3.0 + 0.004, abs=0.01)
    assert ds.poses[1][1, 3] == pytest.approx(-4.0 - 0.002, abs=0.01)
    assert ds.poses[1][2, 3] == pytest.approx(0.5 + 0.957, abs=0.01)


def test_folder_dataset_kitti_and_tum(tmp_path):
    for i in range(3):
        write_pcd(tmp_path / f"{i:06d}.pcd", synthetic_scan(200, seed=i))
    T = [se2_to_matrix(i, 0, 10 * i) for i in range(3)]
    (tmp_path / "poses.txt").write_text("".join(" ".join(map(str, t[:3].ravel())) + "\n" for t in T))
    ds = open_dataset(tmp_path)
    assert isinstance(ds, FolderDataset) and len(ds) == 3
    np.testing.assert_allclose(ds.poses[2], T[2])
    tum = tmp_path / "tum.txt"
    # 90 deg about z: qz = sin(45), qw = cos(45)
    tum.write_text("0.5 1 2 3 0 0 0.70710678 0.70710678\n" * 3)
    poses, times = read_poses_file(tum)
    assert times[0] == 0.5 and pose2d(poses[0]).yaw_deg == pytest.approx(90.0)
    np.testing.assert_allclose(poses[0][:3, 3], [1, 2, 3])


def test_folder_errors(tmp_path):
    with pytest.raises(DatasetError, match="holds no scans"):
        open_dataset(tmp_path)
    write_kitti_bin(tmp_path / "000000.bin", synthetic_scan(200))
    (tmp_path / "poses.txt").write_text("1 2 3\n")
    with pytest.raises(DatasetError, match=r"poses\.txt:1: 3 numbers; expected 12 \(KITTI 3x4\) or 8"):
        open_dataset(tmp_path)
    (tmp_path / "poses.txt").write_text(("1 0 0 0 0 1 0 0 0 0 1 0\n") * 2)
    with pytest.raises(DatasetError, match="2 poses for 1 scans"):
        open_dataset(tmp_path)
    write_pcd(tmp_path / "x.pcd", synthetic_scan(200))
    with pytest.raises(DatasetError, match="mixes scan formats"):
        open_dataset(tmp_path)


def test_factory_errors(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_dataset(tmp_path / "missing")
    (tmp_path / "sequences" / "05").mkdir(parents=True)
    with pytest.raises(DatasetError, match=r"a KITTI root; point at one sequence, e\.g\. .*sequences/05"):
        open_dataset(tmp_path)
    f = tmp_path / "a.bin"
    f.write_bytes(b"")
    with pytest.raises(DatasetError, match="a dataset is a folder"):
        open_dataset(f)
    seq = tmp_path / "seq" / "velodyne"
    seq.mkdir(parents=True)
    (seq / "abc.bin").write_bytes(b"\0" * 16)
    with pytest.raises(DatasetError, match="scan file names must be frame numbers"):
        open_dataset(tmp_path / "seq")


def test_sample_by_distance_hand_case():
    xy = np.array([[0, 0], [1, 0], [2.9, 0], [3.0, 0], [3.1, 0], [6.0, 0], [0, 3.5]])
    kept = sample_by_distance(xy, 3.0)
    assert kept.tolist() == [0, 3, 5, 6]
    d = np.linalg.norm(xy[kept][:, None] - xy[kept][None], axis=2)
    assert (d[np.triu_indices(len(kept), 1)] >= 3.0).all()


def test_split_by_time_and_nearest():
    t = np.arange(0, 300, 10.0) + 5.0
    m, q = split_by_time(t, 170.0)
    assert m.tolist() == list(range(17)) and q[0] == 17
    j = nearest_within(np.array([[0.0, 1.4], [0.0, 1.6]]), np.array([[0.0, 0.0], [10.0, 0.0]]), 1.5)
    assert j.tolist() == [0, -1]


# ------------------------------------------------------------------ frame access: by position or by frame number
def test_kitti00_frames_by_their_number_and_out_of_range_is_one_clear_error(shared_data):
    """The README says frames are indexed by file name; read_points(95) was an IndexError traceback (issue 26)."""
    from oreos.errors import OreosError
    from oreos.io.readers import read_scan

    seq = shared_data / "kitti/sequences/00"
    ds = open_dataset(seq)
    np.testing.assert_array_equal(ds.read_frame(95), read_scan(seq / "velodyne" / "000095.bin"))
    fr = ds.by_frame(95)
    assert (fr.index, fr.frame_id, fr.path.name) == (8, 95, "000095.bin")
    np.testing.assert_array_equal(fr.pose, ds.poses[8])
    assert fr.time_s == float(np.loadtxt(seq / "times.txt")[95])
    assert ds.position_of(199) == 10 and ds.by_frame(0).index == 0
    with pytest.raises(OreosError) as err:
        ds.read_points(95)
    msg = str(err.value)
    assert msg.startswith(f"{seq}: ") and "position 95" in msg and "0..10" in msg and "11 frames" in msg
    assert "frame 95 is at position 8" in msg and "read_frame(95)" in msg and "\n" not in msg
    assert isinstance(err.value, IndexError)  # code that caught IndexError still does
    with pytest.raises(OreosError, match=r"no frame 96: its 11 frames are 0-5, 15, 94-95, 198-199"):
        ds.read_frame(96)
    with pytest.raises(OreosError, match=r"no position 11: .*positions 0\.\.10"):
        ds[11]
    with pytest.raises(OreosError, match=r"no position -12: "):
        ds.read_points(-12)
    assert ds[-1].frame_id == 199 and ds.read_points(-1).shape == ds.read_frame(199).shape


def _scan_folder(tmp_path, names):
    (tmp_path / "scans").mkdir()
    for i, name in enumerate(names):
        write_kitti_bin(tmp_path / "scans" / name, synthetic_scan(2000, seed=i))
    return tmp_path / "scans"


def _cloud_map(tmp_path):
    from oreos.datasets.cloud_map import CloudMapDataset

    write_pcd(tmp_path / "area.pcd", synthetic_scan(20000))
    (tmp_path / "places.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 2 0 1 0 0 0 0 1 0\n")
    return CloudMapDataset(tmp_path / "area.pcd", tmp_path / "places.txt")


@pytest.mark.parametrize("kind", ["kitti", "folder", "folder-named", "cloud"])
def test_every_dataset_class_refuses_an_out_of_range_position_and_frame(tmp_path, kind):
    from oreos.errors import OreosError

    if kind == "kitti":
        seq = tmp_path / "sequences" / "07"
        (seq / "velodyne").mkdir(parents=True)
        for f in (3, 9):
            write_kitti_bin(seq / "velodyne" / f"{f:06d}.bin", synthetic_scan(2000, seed=f))
        ds, where, ids = open_dataset(seq), seq, [3, 9]
    elif kind == "cloud":
        ds, where, ids = _cloud_map(tmp_path), tmp_path / "area.pcd", [0, 1]
    else:
        names = ["000010.bin", "000012.bin"] if kind == "folder" else ["a.bin", "b.bin"]
        where = _scan_folder(tmp_path, names)
        ds, ids = open_dataset(where), ([10, 12] if kind == "folder" else [0, 1])
    assert ds.frame_ids == ids and len(ds) == 2
    np.testing.assert_array_equal(ds.read_frame(ids[1]), ds.read_points(1))
    assert ds.by_frame(ids[0]).index == 0
    for bad in (2, -3, 10**6):
        with pytest.raises(OreosError, match=rf"^{re.escape(str(where))}: no position {bad}: .*positions 0\.\.1"):
            ds.read_points(bad)
    with pytest.raises(OreosError, match=rf"^{re.escape(str(where))}: no frame 5: its 2 frames are "):
        ds.read_frame(5)


def test_nclt_frames_are_microsecond_stamps(shared_data):
    from oreos.errors import OreosError

    ds = open_dataset(shared_data / "nclt/2012-01-15")
    assert ds.by_frame(1326652795280148).points.shape == (23546, 4)
    with pytest.raises(OreosError, match=r"no position 1: it has 1 frame, positions 0\.\.0$"):
        ds.read_points(1)
