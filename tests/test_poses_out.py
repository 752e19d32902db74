"""``oreos localize --poses-out FILE --poses-format kitti|tum``: files evo reads, checked line by line against
hand-computed poses; what a row is; refusing to overwrite; the 4x4 in the JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from localize_helpers import StreetDataset, street_kitti_and_tiny_eq, street_world
from typer.testing import CliRunner

from oreos.cli.localize import file_time_s
from oreos.cli.main import app
from oreos.datasets.folder import read_poses_file
from oreos.errors import OutputError
from oreos.geometry import rotate_points_yaw, se2_to_matrix, yaw_deg_of
from oreos.io.trajectory_writers import (StampedPose, check_trajectory_out, format_trajectory, kitti_line,
                                         rotation_to_quaternion, tum_line, write_trajectory)

runner = CliRunner()


# --------------------------------------------------------------------------- the writers, by hand
def test_tum_line_of_a_known_yaw():
    # yaw 30 deg about z: q = (0, 0, sin 15, cos 15) = (0, 0, 0.258819045, 0.965925826)
    assert tum_line(1.5, se2_to_matrix(1.0, 2.0, 30.0, 0.5)) == \
        "1.500000 1.000000 2.000000 0.500000 0.000000000 0.000000000 0.258819045 0.965925826"
    # yaw -170 deg: q = (0, 0, sin -85, cos -85) = (0, 0, -0.996194698, 0.087155743); qw stays >= 0
    assert tum_line(1326652795.280148, se2_to_matrix(-3.25, 0.0, -170.0)) == \
        "1326652795.280148 -3.250000 0.000000 0.000000 0.000000000 0.000000000 -0.996194698 0.087155743"


def test_quaternion_sign_is_canonical():
    R = se2_to_matrix(0, 0, 200.0)[:3, :3]  # = yaw -160: q = (0, 0, sin -80, cos -80), not its negative
    q = rotation_to_quaternion(R)
    assert q[3] > 0 and math.isclose(q[2], -math.sin(math.radians(80)), abs_tol=1e-12)


def test_kitti_line_of_a_known_yaw():
    # yaw 90 deg: R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]], no "-0.000"
    assert kitti_line(se2_to_matrix(1.0, 2.0, 90.0, 0.5)) == (
        "0.000000000 -1.000000000 0.000000000 1.000000 "
        "1.000000000 0.000000000 0.000000000 2.000000 "
        "0.000000000 0.000000000 1.000000000 0.500000")


@pytest.mark.parametrize("fmt", ["kitti", "tum"])
def test_files_read_back_by_oreos_with_their_header(tmp_path, fmt):
    poses = [se2_to_matrix(i, -i, 25.0 * i, 0.1 * i) for i in range(5)]
    path = tmp_path / f"traj.{fmt}"
    write_trajectory(path, [StampedPose(100.0 + i, T) for i, T in enumerate(poses)], fmt, ["first line", "second\nthird"])
    lines = path.read_text().splitlines()
    assert lines[:3] == ["# first line", "# second", "# third"] and len(lines) == 8
    assert all(len(line.split()) == (12 if fmt == "kitti" else 8) for line in lines[3:])
    back, times = read_poses_file(path)
    np.testing.assert_allclose(back, np.stack(poses), atol=1e-6)
    if fmt == "tum":
        np.testing.assert_allclose(times, 100.0 + np.arange(5))
    else:
        assert times is None
    assert not list(tmp_path.glob(".*"))  # no temp file left


def test_format_refuses_a_non_finite_pose():
    with pytest.raises(ValueError, match="row 1"):
        format_trajectory([StampedPose(0.0, np.eye(4)), StampedPose(1.0, np.full((4, 4), np.nan))], "tum")


def test_check_trajectory_out(tmp_path):
    out = tmp_path / "poses.txt"
    assert check_trajectory_out(out) == out.resolve()
    out.write_text("mine")
    with pytest.raises(OutputError, match=r"--poses-out .*poses.txt: exists; pass --force"):
        check_trajectory_out(out)
    assert check_trajectory_out(out, force=True) == out.resolve()
    (tmp_path / "map").mkdir()
    for bad, message in [(tmp_path / "map", "is a folder"), (tmp_path / "map" / "p.txt", "is inside the input"),
                         (tmp_path / "nowhere" / "p.txt", "does not exist")]:
        with pytest.raises(OutputError, match=message):
            check_trajectory_out(bad, force=True, inputs=[tmp_path / "map"])
    scan = tmp_path / "scan.bin"
    scan.write_bytes(b"1234")
    with pytest.raises(OutputError, match="is the input"):
        check_trajectory_out(scan, force=True, inputs=[scan])
    assert out.read_text() == "mine" and scan.read_bytes() == b"1234"


def test_scan_times_from_the_layout(tmp_path):
    seq = tmp_path / "sequences" / "00" / "velodyne"
    seq.mkdir(parents=True)
    (seq.parent / "times.txt").write_text("0.0\n0.1036\n0.2073\n")
    cache: dict = {}
    assert file_time_s(seq / "000002.bin", cache) == 0.2073
    assert file_time_s(seq / "000009.bin", cache) is None  # beyond times.txt
    assert file_time_s(tmp_path / "velodyne_sync" / "1326652795280148.bin", cache) == 1326652795.280148
    assert file_time_s(tmp_path / "scans" / "000001.bin", cache) is None


# --------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 4-place map of a street, and queries: map scans 1 and 2 turned (in a KITTI layout with times), another street."""
    root = tmp_path_factory.mktemp("poses_out")
    ds, seq, weights = street_kitti_and_tiny_eq(root)
    out = root / "map"
    r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out", str(out)])
    assert r.exit_code == 0, r.output
    qseq = root / "queries" / "sequences" / "05"
    (qseq / "velodyne").mkdir(parents=True)
    (qseq / "times.txt").write_text("10.0\n10.5\n11.0\n")
    rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32).tofile(qseq / "velodyne" / "000001.bin")
    rotate_points_yaw(ds.read_points(1), -45.0).astype(np.float32).tofile(qseq / "velodyne" / "000002.bin")
    other = StreetDataset(street_world(seed=5), n=3, step_m=15.0).read_points(1).astype(np.float32)
    other.tofile(qseq / "velodyne" / "000000.bin")
    loose = root / "loose.bin"
    rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32).tofile(loose)
    queries = [qseq / "velodyne" / f"{i:06d}.bin" for i in range(3)]
    return {"root": root, "map": out, "ds": ds, "queries": queries, "loose": loose}


def _rows(path):
    lines = path.read_text().splitlines()
    return [ln for ln in lines if ln.startswith("#")], [[float(v) for v in ln.split()] for ln in lines if not ln.startswith("#")]


def test_tum_rows_are_the_localized_scans_at_their_times(world, tmp_path):
    out = tmp_path / "loc.tum"
    r = runner.invoke(app, ["localize", str(world["map"]), *map(str, world["queries"]), "--json", "--k", "4",
                            "--poses-out", str(out), "--poses-format", "tum"])
    assert r.exit_code == 3, r.output  # query 0 is of another street
    results = [json.loads(line) for line in r.stdout.splitlines()]
    assert [d["success"] for d in results] == [False, True, True]
    assert [d["time_s"] for d in results] == [10.0, 10.5, 11.0]
    header, rows = _rows(out)
    assert "the 2 localized scans of 3 (failures have no row)" in header[0] and "T_world_lidar" in header[0]
    assert header[1].startswith("# format TUM: t x y z qx qy qz qw") and "KITTI times.txt" in header[2]
    assert f"wrote {out}: 2 poses (TUM, t = time)" in r.output
    for row, d, (place, turn) in zip(rows, results[1:], [(2, 90.0), (1, -45.0)]):
        T = world["ds"].poses[place]
        assert row[0] == d["time_s"]
        assert abs(row[1] - T[0, 3]) < 0.1 and abs(row[2] - T[1, 3]) < 0.1
        yaw = math.radians(yaw_deg_of(T) - turn)  # the scan was turned by `turn`: its pose by -turn
        np.testing.assert_allclose(row[4:], [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)], atol=0.01)
        M = np.array(d["T_world_scan"])  # the JSON's 4x4 is the same pose
        np.testing.assert_allclose([M[0, 3], M[1, 3], M[2, 3]], row[1:4], atol=2e-6)
        assert abs(yaw_deg_of(M) - d["yaw_deg"]) < 1e-3
    assert results[0]["T_world_scan"] is None


def test_kitti_rows_and_index_times_when_a_time_is_unknown(world, tmp_path):
    kitti, tum = tmp_path / "loc.kitti", tmp_path / "loc.tum"
    args = ["localize", str(world["map"]), str(world["loose"]), *map(str, world["queries"]), "--k", "4"]
    r = runner.invoke(app, [*args, "--poses-out", str(kitti), "--poses-format", "kitti"])
    assert r.exit_code == 3, r.output
    header, rows = _rows(kitti)
    assert len(rows) == 3 and all(len(row) == 12 for row in rows)
    assert "no time column" in header[1]
    T = world["ds"].poses[2]
    M = np.vstack([np.array(rows[0]).reshape(3, 4), [0, 0, 0, 1]])
    assert abs(M[0, 3] - T[0, 3]) < 0.1 and abs(yaw_deg_of(M) - (yaw_deg_of(T) - 90.0)) < 0.5
    r = runner.invoke(app, [*args, "--poses-out", str(tum)])  # TUM is the default
    assert r.exit_code == 3 and "(TUM, t = scan index)" in r.output
    header, rows = _rows(tum)
    assert [row[0] for row in rows] == [0.0, 2.0, 3.0]  # the loose file has no time: every row gets its index
    assert "the scan's index in the run (0-based, failures counted)" in header[2]


def test_poses_out_is_not_overwritten_without_force(world, tmp_path):
    out = tmp_path / "mine.txt"
    out.write_text("a user's file\n")
    args = ["localize", str(world["map"]), str(world["queries"][1]), "--k", "4", "--poses-out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 1 and "error:" in r.output and "exists; pass --force" in r.output
    assert out.read_text() == "a user's file\n" and "localized" not in r.output  # refused before any work
    r = runner.invoke(app, [*args, "--force"])
    assert r.exit_code == 0, r.output
    assert len(_rows(out)[1]) == 1


def test_poses_out_refused_inside_the_map_or_as_an_input(world):
    for target in (world["map"] / "poses.txt", world["queries"][1]):
        r = runner.invoke(app, ["localize", str(world["map"]), str(world["queries"][1]), "--poses-out", str(target),
                                "--force"])
        assert r.exit_code == 1 and "write the poses outside the input" in r.output, r.output
    assert not (world["map"] / "poses.txt").exists()


def test_poses_format_options(world, tmp_path):
    r = runner.invoke(app, ["localize", str(world["map"]), str(world["queries"][1]), "--poses-format", "kitti"])
    assert r.exit_code == 1 and "give --poses-out FILE" in r.output
    r = runner.invoke(app, ["localize", str(world["map"]), str(world["queries"][1]), "--poses-out",
                            str(tmp_path / "p"), "--poses-format", "euroc"])
    assert r.exit_code == 2 and not (tmp_path / "p").exists()


def test_no_scan_localized_writes_only_the_header(world, tmp_path):
    out = tmp_path / "none.tum"
    r = runner.invoke(app, ["localize", str(world["map"]), str(world["queries"][0]), "--k", "4", "--poses-out", str(out)])
    assert r.exit_code == 3 and "0 poses" in r.output
    header, rows = _rows(out)
    assert rows == [] and "the 0 localized scans of 1" in header[0]
