"""Evaluating one's own data (issue 26): ``oreos localize --gt FILE|auto --pose-topic --rotate DEG|random``,
every row's error against the truth and right / wrong / failed, and ``oreos poses`` (the truth of exactly the
scans ``--poses-out`` writes, in the LiDAR frame), checked by hand-computed poses and against each other."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from localize_helpers import StreetDataset, street_kitti_map, street_world
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.cli.options import Refused, _turn
from oreos.datasets.folder import read_poses_file
from oreos.evaluation.truth import (RIGHT_DEG, RIGHT_M, PoseError, pose_error, tally, turn_of_scan, turned_points,
                                    turned_truth)
from oreos.geometry import se2_to_matrix, transform_points, wrap_deg, yaw_deg_of
from oreos.io.trajectory_writers import StampedPose, write_trajectory

runner = CliRunner()


# --------------------------------------------------------------------------- the maths, by hand
def test_pose_error_by_hand():
    e = pose_error(se2_to_matrix(1.0, 2.0, 30.0), se2_to_matrix(1.3, 2.4, 27.0))  # 0.3-0.4-0.5 triangle
    assert math.isclose(e.error_m, 0.5, abs_tol=1e-12) and math.isclose(e.error_yaw_deg, 3.0, abs_tol=1e-9)
    assert e.right  # within 1 m and 5 deg
    assert not pose_error(se2_to_matrix(1.0, 2.0, 30.0), se2_to_matrix(1.3, 2.4, 27.0), right_m=0.4).right
    across = pose_error(se2_to_matrix(0, 0, 179.0), se2_to_matrix(0, 0, -179.0))  # 2 deg apart, not 358
    assert math.isclose(across.error_yaw_deg, 2.0, abs_tol=1e-9)
    assert not pose_error(se2_to_matrix(0, 0, 0.0), se2_to_matrix(0, 0, 6.0)).right


def test_the_thresholds_are_the_benchmarks():
    from oreos.evaluation.benchmark_pose import RIGHT_DEG as POSE_DEG, RIGHT_M as POSE_M
    from oreos.evaluation.benchmark_run import LOCALIZED_DEG, LOCALIZED_M

    assert (RIGHT_M, RIGHT_DEG) == (POSE_M, POSE_DEG) == (LOCALIZED_M, LOCALIZED_DEG) == (1.0, 5.0)


def test_a_turned_scan_and_its_truth():
    T = se2_to_matrix(5.0, 6.0, 30.0, 1.7)
    Tt = turned_truth(T, 90.0)
    assert math.isclose(yaw_deg_of(Tt), 120.0, abs_tol=1e-9)  # the true yaw is the original's + the turn
    np.testing.assert_allclose(Tt[:3, 3], [5.0, 6.0, 1.7])  # at the same place
    ahead = np.array([[1.0, 0.0, 0.0, 0.5]], np.float32)
    np.testing.assert_allclose(turned_points(ahead, 90.0), [[0.0, -1.0, 0.0, 0.5]], atol=1e-6)  # now on its right
    pts = np.random.default_rng(0).uniform(-30, 30, (200, 4)).astype(np.float32)
    for turn in (90.0, -37.5, 180.0):  # the world sees the same points
        np.testing.assert_allclose(transform_points(turned_points(pts, turn), turned_truth(T, turn))[:, :3],
                                   transform_points(pts, T)[:, :3], atol=1e-4)


def test_random_turns_are_seeded_per_scan():
    turns = [turn_of_scan("random", i, 7) for i in range(50)]
    assert all(-180.0 <= t < 180.0 for t in turns) and len(set(turns)) == 50
    assert turns[:3] == [turn_of_scan("random", i, 7) for i in range(3)]  # scan i's turn: the seed and i only
    assert turn_of_scan("random", 0, 8) != turns[0]
    assert turn_of_scan(-45.0, 3, 7) == -45.0


def test_tally_counts_right_wrong_failed():
    t = tally([PoseError(0.1, 1.0, True), PoseError(2.0, 3.0, False), None, PoseError(0.3, 0.5, True)])
    assert (t.right, t.wrong, t.failed) == (2, 1, 1)
    assert (t.median_m, t.max_m, t.median_deg, t.max_deg) == (0.3, 2.0, 1.0, 3.0)
    assert t.line() == ("against the ground truth (1 m, 5 deg): 2 right, 1 wrong, 1 failed; "
                        "error median 0.30 m, 1.00 deg, max 2.00 m, 3.00 deg")
    assert tally([None, None]).line() == "against the ground truth (1 m, 5 deg): 0 right, 0 wrong, 2 failed"


def test_the_rotate_option():
    assert _turn("random") == "random" and _turn("90") == 90.0 and _turn("-45.5") == -45.5 and _turn(None) is None
    for bad, why in [("400", "400 is out of range"), ("north", "'north' is neither"), ("nan", "nan is not a finite"),
                     ("inf", "inf is not a finite")]:
        refused = _turn(bad)
        assert isinstance(refused, Refused) and refused.message.startswith(f"--rotate: {why}"), refused
        assert "--rotate must be random or in -360..360 deg" in refused.message


# --------------------------------------------------------------------------- the CLI
@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A 4-place street map (KITTI layout with poses/00.txt and times.txt) and a scan of another street."""
    root = tmp_path_factory.mktemp("truth")
    ds, seq, out = street_kitti_map(root)
    elsewhere = root / "elsewhere.bin"
    StreetDataset(street_world(seed=5), n=3, step_m=15.0).read_points(1).astype(np.float32).tofile(elsewhere)
    scans = [seq / "velodyne" / f"{i:06d}.bin" for i in range(4)]
    return {"root": root, "ds": ds, "seq": seq, "map": out, "scans": scans, "elsewhere": elsewhere}


def _json(r) -> list[dict]:
    return [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]


def _stderr_lines(r) -> list[str]:
    return [ln for ln in r.output.splitlines() if ln.strip() and not ln.startswith("{")]


def test_gt_auto_and_a_turn_give_every_row_its_error(street):
    scans = street["scans"][1:3]
    r = runner.invoke(app, ["localize", str(street["map"]), *map(str, scans), "--json", "--k", "4",
                            "--gt", "auto", "--rotate", "90"])
    assert r.exit_code == 0, r.output
    rows = _json(r)
    for row, i in zip(rows, (1, 2)):
        T = street["ds"].poses[i]  # heading +x, yaw 0: turned by 90, the truth's yaw is 90
        assert row["success"] and row["rotate_deg"] == 90.0
        assert row["truth"] == {"x": round(T[0, 3], 4), "y": round(T[1, 3], 4), "yaw_deg": 90.0}
        assert abs(wrap_deg(row["yaw_deg"] - 90.0)) < 0.5 and row["right"] is True
        err = math.hypot(row["x"] - T[0, 3], row["y"] - T[1, 3])
        assert abs(row["error_m"] - err) < 1e-3 and row["error_m"] < 0.1
        assert abs(row["error_yaw_deg"] - abs(wrap_deg(row["yaw_deg"] - 90.0))) < 2e-3
    assert "ground truth: each scan's own dataset (KITTI poses in the LiDAR frame)" in r.output
    assert "against the ground truth (1 m, 5 deg): 2 right, 0 wrong, 0 failed; error median" in r.output
    from test_result_schema import check_line

    for row in rows:  # the turn and the truth are fields of the one result schema (docs/result.schema.json)
        check_line(row)


def test_a_wrong_truth_is_wrong_and_a_failure_has_no_error(street, tmp_path):
    """A truth 3 m off is a wrong row, a scan of another street a failed one (no pose, no error), in the JSON,
    the table and the summary; the KITTI file has a line a scan of the run."""
    T = street["ds"].poses
    gt = tmp_path / "gt.kitti"
    moved = T[2].copy()
    moved[0, 3] += 3.0
    write_trajectory(gt, [StampedPose(0.0, T[1]), StampedPose(0.0, moved), StampedPose(0.0, T[3])], "kitti")
    args = ["localize", str(street["map"]), str(street["scans"][1]), str(street["scans"][2]), str(street["elsewhere"]),
            "--k", "4", "--gt", str(gt)]
    r = runner.invoke(app, [*args, "--json"])
    assert r.exit_code == 3, r.output
    right, wrong, failed = _json(r)
    assert right["right"] is True and wrong["right"] is False and abs(wrong["error_m"] - 3.0) < 0.1
    assert failed["success"] is False and [failed[k] for k in ("error_m", "error_yaw_deg", "right", "x")] == [None] * 4
    assert failed["truth"]["x"] == round(T[3][0, 3], 4)  # the truth is there, the answer is not
    from test_result_schema import check_line

    for row in (right, wrong, failed):
        check_line(row)
    assert f"{gt} (KITTI, a line a scan of the run)" in r.output
    assert "against the ground truth (1 m, 5 deg): 1 right, 1 wrong, 1 failed" in r.output
    t = runner.invoke(app, args)
    cells = {}
    for line in t.stdout.splitlines():
        c = [x.strip() for x in line.split("│")[1:-1]]
        if len(c) == 11 and c[0]:
            cells[c[0]] = c
    assert "000001.bin" in cells, t.output
    assert cells["000001.bin"][7:10] == [f"{right['error_m']:.2f}", f"{right['error_yaw_deg']:.2f}", "yes"]
    assert cells["000002.bin"][9] == "no" and cells["000002.bin"][7].startswith("3.0")
    assert cells["elsewhere.bin"][1:5] == ["-"] * 4 and cells["elsewhere.bin"][7:10] == ["-", "-", "-"]
    r = runner.invoke(app, [*args, "--right-m", "5"])  # 3 m is right within 5 m
    assert "2 right, 0 wrong, 1 failed" in r.output


def test_random_turns_and_tum_truth_by_time(street, tmp_path):
    gt = tmp_path / "gt.tum"  # the sequence's times.txt says 0, 1, 2, 3 s; the file is in another order
    write_trajectory(gt, [StampedPose(float(i), street["ds"].poses[i]) for i in (3, 0, 2, 1)], "tum")
    r = runner.invoke(app, ["localize", str(street["map"]), str(street["seq"]), "--json", "--k", "4", "--gt", str(gt),
                            "--rotate", "random", "--seed", "3"])
    assert r.exit_code == 0, r.output
    rows = _json(r)
    assert [row["rotate_deg"] for row in rows] == [round(turn_of_scan("random", i, 3), 3) for i in range(4)]
    for i, row in enumerate(rows):
        assert abs(wrap_deg(row["truth"]["yaw_deg"] - row["rotate_deg"])) < 1e-3  # yaw 0 turned
        assert row["truth"]["x"] == round(street["ds"].poses[i][0, 3], 4) and row["right"] is True, row
    assert "(TUM, by time)" in r.output


def test_truth_errors_are_one_line_before_any_work(street, tmp_path):
    scans = [str(p) for p in street["scans"][1:4]]
    short = tmp_path / "two.kitti"  # 2 lines for 3 scans: line N is frame N, and frames 2 and 3 have none
    write_trajectory(short, [StampedPose(0.0, np.eye(4))] * 2, "kitti")
    kitti_own = street["seq"].parent.parent / "poses" / "00.txt"
    (tmp_path / "noposes").mkdir()
    loose = tmp_path / "noposes" / "scan.bin"
    street["ds"].read_points(1).astype(np.float32).tofile(loose)
    for args, says in [
        (["--gt", str(short)], f"error: --gt {short}: no ground truth for 2 of the 3 scans; the first is "
                               f"{scans[1]} (t = 2.000000 s)"),
        (["--gt", str(kitti_own)], "is KITTI's ground truth of the left camera (cam0 frame), not the LiDAR's; "
                                   "--gt auto reads it in the LiDAR frame"),
        (["--gt", str(tmp_path / "none.txt")], "no such poses file"),
        (["--gt-out", str(tmp_path / "g.tum")], "--gt-out writes the ground truth of the localized scans"),
        (["--pose-topic", "/odom"], "--pose-topic gives the ground truth of a bag's scans"),
        (["--gt", str(short), "--pose-topic", "/odom"], "two sources of ground truth"),
        (["--rotate", "north"], "error: --rotate: 'north' is neither a number of degrees nor 'random'"),
        (["--right-m", "0"], "error: --right-m: 0 is out of range"),
    ]:
        r = runner.invoke(app, ["localize", str(street["map"]), *scans, *args])
        lines = _stderr_lines(r)
        assert r.exit_code == 1 and len(lines) == 1 and says in lines[0], (args, r.output)
    r = runner.invoke(app, ["localize", str(street["map"]), str(loose), "--gt", "auto"])
    assert r.exit_code == 1 and "has no ground truth of its own (no poses.txt in it)" in r.output
    assert list(tmp_path.glob("g.tum")) == []


def _data_rows(path) -> list[list[float]]:
    return [[float(v) for v in ln.split()] for ln in path.read_text().splitlines() if not ln.startswith("#")]


def _ape_m(truth_file, est_file) -> np.ndarray:
    """evo's APE (translation part, poses paired by time) of two TUM files, by hand."""
    (A, ta), (B, tb) = read_poses_file(truth_file), read_poses_file(est_file)
    pairs = [(i, int(np.argmin(np.abs(tb - t)))) for i, t in enumerate(ta) if np.min(np.abs(tb - t)) < 1e-3]
    return np.array([np.linalg.norm(A[i, :3, 3] - B[j, :3, 3]) for i, j in pairs])


def test_poses_writes_the_truth_of_exactly_the_rows_of_poses_out(street, tmp_path):
    loc, gt_out, truth = tmp_path / "loc.tum", tmp_path / "gt_out.tum", tmp_path / "truth.tum"
    turn = ["--rotate", "random", "--seed", "5"]
    r = runner.invoke(app, ["poses", str(street["seq"]), "--out", str(truth), *turn])
    assert r.exit_code == 0 and f"wrote {truth}: 4 true poses (TUM, t = time)" in r.output, r.output
    r = runner.invoke(app, ["localize", str(street["map"]), str(street["seq"]), "--k", "4", "--gt", "auto", *turn,
                            "--poses-out", str(loc), "--gt-out", str(gt_out)])
    assert r.exit_code == 0, r.output
    rows_loc, rows_truth, rows_gt = _data_rows(loc), _data_rows(truth), _data_rows(gt_out)
    assert len(rows_loc) == len(rows_truth) == len(rows_gt) == 4
    assert [r[0] for r in rows_loc] == [r[0] for r in rows_truth] == [0.0, 1.0, 2.0, 3.0]  # times.txt
    assert rows_truth == rows_gt  # oreos poses and --gt-out: the same truth
    for row, i in zip(rows_truth, range(4)):
        T = turned_truth(street["ds"].poses[i], turn_of_scan("random", i, 5))
        np.testing.assert_allclose(row[1:4], T[:3, 3], atol=1e-6)
        yaw = math.radians(yaw_deg_of(T))  # the street heads along +x: the turned truth is a yaw about z
        assert min(np.abs(np.subtract(row[4:], [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)])).max(),
                   np.abs(np.add(row[4:], [0, 0, math.sin(yaw / 2), math.cos(yaw / 2)])).max()) < 1e-6
    assert np.all(_ape_m(truth, truth) == 0.0) and len(_ape_m(truth, truth)) == 4  # the truth against itself
    ape = _ape_m(truth, loc)
    assert len(ape) == 4 and ape.max() < 0.1  # and the localization against it
    header = truth.read_text().splitlines()[0]
    assert "the ground truth of 4 scans, in the order (and with the times) of oreos localize --poses-out" in header
    assert "--rotate random --seed 5" in header and "T_world_lidar" in header


def test_gt_out_has_the_rows_of_poses_out_when_some_fail(street, tmp_path):
    """With a failure, --poses-out leaves it out: --gt-out too, so KITTI files (paired by line) line up."""
    gt = tmp_path / "gt.kitti"
    write_trajectory(gt, [StampedPose(0.0, street["ds"].poses[i]) for i in (1, 3)], "kitti")
    loc, gt_out = tmp_path / "loc.kitti", tmp_path / "gt_out.kitti"  # .kitti names: KITTI, no --poses-format
    r = runner.invoke(app, ["localize", str(street["map"]), str(street["scans"][1]), str(street["elsewhere"]),
                            "--k", "4", "--gt", str(gt), "--poses-out", str(loc), "--gt-out", str(gt_out)])
    assert r.exit_code == 3, r.output
    assert f"wrote {loc}: 1 poses (KITTI)" in r.output and f"wrote {gt_out}: 1 true poses (KITTI)" in r.output
    (est,), (true,) = _data_rows(loc), _data_rows(gt_out)
    np.testing.assert_allclose(true, street["ds"].poses[1][:3].ravel(), atol=1e-6)
    assert abs(est[3] - true[3]) < 0.1 and abs(est[7] - true[7]) < 0.1


def test_poses_kitti_and_its_errors(street, tmp_path):
    out = tmp_path / "t.kitti"
    r = runner.invoke(app, ["poses", *map(str, street["scans"][2:]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    rows = _data_rows(out)
    assert len(rows) == 2 and all(len(row) == 12 for row in rows)
    np.testing.assert_allclose(rows[1], street["ds"].poses[3][:3].ravel(), atol=1e-6)
    r = runner.invoke(app, ["poses", str(street["scans"][2]), "--out", str(out)])
    assert r.exit_code == 1 and "exists; pass --force" in r.output
    r = runner.invoke(app, ["poses", str(street["elsewhere"]), "--out", str(tmp_path / "x.tum")])
    assert r.exit_code == 1 and "has no ground truth of its own" in r.output and not (tmp_path / "x.tum").exists()


def test_pose_topic_of_a_bag(street, tmp_path):
    pytest.importorskip("rosbags")
    from oreos.io.bag_writer import scans_bag

    ds = street["ds"]
    stamps = [int(1e9 * (100 + i)) for i in range(4)]
    bag = scans_bag(tmp_path / "drive.bag", "ros1", [ds.read_points(i) for i in (1, 2)], stamps[1:3],
                    [ds.poses[1], ds.poses[2]])
    r = runner.invoke(app, ["localize", str(street["map"]), str(bag), "--json", "--k", "4", "--pose-topic", "/odom",
                            "--rotate", "-30"])
    assert r.exit_code == 0, r.output
    rows = _json(r)
    assert [row["truth"]["x"] for row in rows] == [round(ds.poses[i][0, 3], 4) for i in (1, 2)]
    assert all(row["truth"]["yaw_deg"] == -30.0 and row["right"] for row in rows), rows
    out = tmp_path / "bag.tum"
    r = runner.invoke(app, ["poses", str(bag), "--pose-topic", "/odom", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert [row[0] for row in _data_rows(out)] == [101.0, 102.0]  # the messages' stamps
    r = runner.invoke(app, ["poses", str(bag), "--out", str(tmp_path / "y.tum")])
    assert r.exit_code == 1 and "is a bag; its ground truth is a pose topic: give --pose-topic" in r.output


def test_the_table_does_not_cut_a_long_name(street, tmp_path):
    long = tmp_path / ("a_scan_with_a_rather_long_name_from_my_own_drive_000002_turned" + ".bin")
    long.write_bytes(street["scans"][2].read_bytes())
    gt = tmp_path / "gt.kitti"
    write_trajectory(gt, [StampedPose(0.0, street["ds"].poses[2])], "kitti")
    for extra in ([], ["--gt", str(gt), "--rotate", "-172.5"]):  # 8 columns, 12 columns: wider than 80
        r = runner.invoke(app, ["localize", str(street["map"]), str(long), "--k", "4", *extra])
        assert r.exit_code == 0, r.output
        assert "…" not in r.stdout
        (row,) = [[c.strip() for c in line.split("│")[1:-1]] for line in r.stdout.splitlines() if long.name in line]
        assert len(row) == 8 + len(extra) and all(row), row  # every cell, whole: the name and every number
        assert r.stdout.count(long.name) == 1
    assert row[1] == "-172.5" and row[-2] == "yes" and float(row[-4]) < 0.1
