"""Issue 29, text inputs: files that are not UTF-8, a bad ``times.txt``, poses that are no rotation and
frame names that are no frame number are each one DatasetError naming the file (and the line) when the
dataset is opened, and one ``error:`` line from ``oreos build-map`` / ``oreos localize``."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import one_error_line, synthetic_scan
from oreos.cli.main import app
from oreos.datasets.factory import open_dataset
from oreos.datasets.folder import FolderDataset, read_poses_file
from oreos.datasets.kitti import KittiSequence, read_times
from oreos.datasets.nclt import NcltSession, read_nclt_groundtruth
from oreos.errors import DatasetError
from oreos.io.writers import write_kitti_bin

runner = CliRunner()
EYE = "1 0 0 0 0 1 0 0 0 0 1 0"
LATIN1 = "# caf\xe9 au lait\n".encode("latin-1")


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A 4-scan KITTI sequence (poses, calib.txt, times.txt), tiny weights, and a map built from them."""
    from localize_helpers import street_map_with_queries

    return street_map_with_queries(tmp_path_factory.mktemp("street"))


def kitti_copy(street, tmp_path: Path) -> Path:
    """A fresh copy of the street's KITTI root; returns its sequence folder."""
    shutil.copytree(street["root"] / "kitti", tmp_path / "kitti")
    return tmp_path / "kitti" / "sequences" / "00"


def folder_of_scans(tmp_path: Path, n: int = 3, names: list[str] | None = None) -> Path:
    folder = tmp_path / "scans"
    folder.mkdir()
    for k, name in enumerate(names or [f"{i:06d}" for i in range(n)]):
        write_kitti_bin(folder / f"{name}.bin", synthetic_scan(200, seed=k))
    return folder


# ------------------------------------------------------------------ not UTF-8
def prepend_latin1(path: Path) -> None:
    path.write_bytes(LATIN1 + path.read_bytes())


@pytest.mark.parametrize("which", ["calib.txt", "poses/00.txt", "times.txt"])
def test_kitti_text_file_not_utf8_names_the_file_and_line(street, tmp_path, which):
    seq = kitti_copy(street, tmp_path)
    path = seq.parent.parent / which if which.startswith("poses/") else seq / which
    prepend_latin1(path)
    with pytest.raises(DatasetError, match=r"not UTF-8 text at line 1 \(byte 0xe9\)") as info:
        KittiSequence(seq)
    assert str(info.value).startswith(f"{path}: ")
    r = runner.invoke(app, ["build-map", str(seq), "--weights", str(street["root"] / "tiny_eq.safetensors"),
                            "--out", str(tmp_path / "map")])
    one_error_line(r, path, "not UTF-8 text at line 1")
    assert not (tmp_path / "map").exists()


@pytest.mark.parametrize("kind", ["kitti", "tum"])
def test_folder_and_tum_poses_not_utf8(tmp_path, kind):
    line = EYE if kind == "kitti" else "0.0 1 2 3 0 0 0 1"
    folder = folder_of_scans(tmp_path, 2)
    (folder / "poses.txt").write_bytes(f"{line}\n".encode() + b"# r\xe9sum\xe9\n" + f"{line}\n".encode())
    with pytest.raises(DatasetError, match=r"poses\.txt: not UTF-8 text at line 2"):
        FolderDataset(folder)
    with pytest.raises(DatasetError, match=r"poses\.txt: not UTF-8 text at line 2"):
        read_poses_file(folder / "poses.txt")


def test_nclt_groundtruth_not_utf8(tmp_path):
    gt = tmp_path / "groundtruth_s.csv"
    gt.write_bytes(b"1,0,0,0,0,0,0\n" + LATIN1)
    with pytest.raises(DatasetError, match=r"groundtruth_s\.csv: not UTF-8 text at line 2"):
        read_nclt_groundtruth(gt)


def test_utf8_comments_and_a_bom_still_read(tmp_path):
    folder = folder_of_scans(tmp_path, 2)
    (folder / "poses.txt").write_text("\ufeff# café, résumé\n" + f"{EYE}\r\n" * 2, encoding="utf-8")
    np.testing.assert_array_equal(FolderDataset(folder).poses, np.tile(np.eye(4), (2, 1, 1)))


# ------------------------------------------------------------------ times.txt
@pytest.mark.parametrize("text, fragment", [
    ("0.0\nnan\n0.2\n0.3\n", "times.txt:2: the time is nan"),
    ("0.0\n0.1\ninf\n0.3\n", "times.txt:3: the time is inf"),
    ("0.0 1\n0.1 1\n0.2 1\n0.3 1\n", "times.txt:1: expected one time in seconds a line, got 2 values"),
    ("0.0\n0.1\nabc\n0.3\n", "times.txt:3: 'abc' is not a time in seconds"),
])
def test_bad_times_txt_is_refused_when_the_dataset_is_opened(street, tmp_path, text, fragment):
    seq = kitti_copy(street, tmp_path)
    (seq / "times.txt").write_text(text)
    with pytest.raises(DatasetError, match=fragment):
        KittiSequence(seq)
    # oreos localize: before any scan is localized (it was a ValueError when --poses-out was written, or a
    # TypeError), one line naming the file and the line
    r = runner.invoke(app, ["localize", str(street["map"]), str(seq / "velodyne"), "--poses-out",
                            str(tmp_path / "p.tum")])
    one_error_line(r, seq / "times.txt", fragment.split(": ", 1)[1])
    assert not (tmp_path / "p.tum").exists() and "localized" not in r.output


def test_times_txt_with_comments_and_blank_lines(tmp_path):
    (tmp_path / "times.txt").write_text("# seconds\n0.0\n\n1.5e-01  # second frame\n")
    np.testing.assert_array_equal(read_times(tmp_path / "times.txt"), [0.0, 0.15])


# ------------------------------------------------------------------ poses that are no rotation
ZERO = "0 0 0 0 0 0 0 0 0 0 0 0"
SCALED = "5 0 0 1 0 5 0 2 0 0 5 3"
MIRROR = "1 0 0 0 0 1 0 0 0 0 -1 0"
SHEARED = "1 0.1 0 0 0 1 0 0 0 0 1 0"


@pytest.mark.parametrize("line, fragment", [
    (ZERO, "not a rotation: R^T R is 1 off the identity (rows of mean length 0"),
    (SCALED, "not a rotation: R^T R is 24 off the identity (rows of mean length 5"),
    (MIRROR, "not a rotation but a reflection (det -1)"),
    (SHEARED, "not a rotation: R^T R is 0.1 off the identity"),
    ("nan 0 0 0 0 1 0 0 0 0 1 0", "the pose holds NaN or inf"),
    ("0 1 2 3 0 0 0 5", "the quaternion (qx qy qz qw) has norm 5"),
    ("0 1 2 3 0 0 0 0", "the quaternion (qx qy qz qw) has norm 0"),
    ("0 1 2 3 0.5 0.5 0.5 0.4", "has norm 0.9539"),
    ("nan 1 2 3 0 0 0 1", "the time is nan"),
])
def test_folder_poses_must_be_rotations(tmp_path, line, fragment):
    folder = folder_of_scans(tmp_path, 3)
    good = EYE if len(line.split()) == 12 else "0 0 0 0 0 0 0 1"
    (folder / "poses.txt").write_text(f"# comment\n{good}\n{line}\n{good}\n")
    with pytest.raises(DatasetError) as info:
        FolderDataset(folder)
    assert str(info.value).startswith(f"{folder / 'poses.txt'}:3: ") and fragment in str(info.value), str(info.value)


def test_a_tum_quaternion_rounded_to_6_decimals_is_a_rotation(tmp_path):
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("zyx", [30.0, 4.0, -3.0], degrees=True).as_quat()
    (tmp_path / "p.tum").write_text("1.0 1 2 3 " + " ".join(f"{v:.6f}" for v in q) + "\n")
    poses, times = read_poses_file(tmp_path / "p.tum")
    R = poses[0, :3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-5)
    assert times.tolist() == [1.0] and poses[0, :3, 3].tolist() == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("which, line", [("poses/00.txt", ZERO), ("poses/00.txt", SCALED), ("calib.txt", f"Tr: {ZERO}"),
                                         ("calib.txt", f"Tr: {SCALED}")])
def test_kitti_poses_and_calibration_must_be_rotations(street, tmp_path, which, line):
    seq = kitti_copy(street, tmp_path)
    path = seq.parent.parent / which if which.startswith("poses/") else seq / which
    lines = path.read_text().splitlines()
    lines[1 if which.startswith("poses/") else 0] = line
    path.write_text("\n".join(lines) + "\n")
    where = f"{path}:{2 if which.startswith('poses/') else 1}"
    with pytest.raises(DatasetError, match="not a rotation") as info:
        KittiSequence(seq)
    assert str(info.value).startswith(where + ":" if which.startswith("poses/") else where + ": Tr: ")
    # oreos build-map refuses the dataset; before, it made a map whose places had a zero rotation, and
    # oreos localize then reported success with fitness 1.0 and an all-zero rotation
    r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights",
                            str(street["root"] / "tiny_eq.safetensors"), "--out", str(tmp_path / "map")])
    one_error_line(r, Path(where), "not a rotation")
    assert not (tmp_path / "map").exists()


def test_bag_poses_from_a_file_and_a_topic_are_checked(tmp_path):
    from oreos.datasets.pose_tracks import pose_of_message, pose_track_from_file

    (tmp_path / "p.txt").write_text(f"{EYE}\n{SCALED}\n")
    with pytest.raises(DatasetError, match=r"p\.txt:2: not a rotation"):
        pose_track_from_file(tmp_path / "p.txt")

    def odom(qx, qy, qz, qw):
        return SimpleNamespace(pose=SimpleNamespace(pose=SimpleNamespace(
            position=SimpleNamespace(x=1.0, y=2.0, z=3.0), orientation=SimpleNamespace(x=qx, y=qy, z=qz, w=qw))))

    T = pose_of_message(odom(0.0, 0.0, np.sin(np.pi / 8), np.cos(np.pi / 8)))  # 45 deg about z
    np.testing.assert_allclose(T[:2, :2], [[np.sqrt(0.5), -np.sqrt(0.5)], [np.sqrt(0.5), np.sqrt(0.5)]], atol=1e-12)
    assert T[:3, 3].tolist() == [1.0, 2.0, 3.0]
    for bad in [(0.0, 0.0, 0.0, 5.0), (0.0, 0.0, 0.0, 0.0)]:  # a message left out of the track, with a warning
        with pytest.raises(ValueError, match="the quaternion"):
            pose_of_message(odom(*bad))


def test_real_poses_and_calibrations_are_rotations(shared_data):
    for seq in ("00", "08"):
        ds = KittiSequence(shared_data / "kitti" / "sequences" / seq)
        assert ds.poses is not None and len(ds.poses) == len(ds)
    for path in sorted((shared_data / "kitti" / "poses").glob("*.txt")):
        read_poses_file(path)


# ------------------------------------------------------------------ frame names
@pytest.mark.parametrize("name", ["-1", "+1", "1_0", "\u00b2", " 7"])
def test_kitti_scan_names_must_be_frame_numbers(street, tmp_path, name):
    seq = kitti_copy(street, tmp_path)
    bad = seq / "velodyne" / f"{name}.bin"
    shutil.copy(seq / "velodyne" / "000000.bin", bad)
    with pytest.raises(DatasetError, match="scan file names must be frame numbers like 000042.bin") as info:
        KittiSequence(seq)
    assert str(info.value).startswith(f"{bad}: ")
    if name == "-1":  # it got the pose of the last line
        r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights",
                                str(street["root"] / "tiny_eq.safetensors"), "--out", str(tmp_path / "map")])
        one_error_line(r, bad, "must be frame numbers")


def test_nclt_scan_names_must_be_microseconds(tmp_path):
    velo = tmp_path / "s" / "velodyne_sync"
    velo.mkdir(parents=True)
    for name in ("1326652795280148", "-5"):
        (velo / f"{name}.bin").write_bytes(bytes(8 * 200))
    with pytest.raises(DatasetError, match=r"-5\.bin: scan names must be microsecond timestamps"):
        NcltSession(tmp_path / "s")


def test_a_folder_of_scans_numbers_only_ascii_digits(tmp_path):
    folder = folder_of_scans(tmp_path, names=["000007", "\u00b2", "-3"])
    ds = open_dataset(folder)
    by_name = dict(zip((p.stem for p in ds.paths), ds.frame_ids))
    assert by_name["000007"] == 7 and by_name["\u00b2"] == ds.paths.index(folder / "\u00b2.bin")
    assert by_name["-3"] == ds.paths.index(folder / "-3.bin")
