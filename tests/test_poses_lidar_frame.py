"""``oreos poses`` writes KITTI ground truth in the LiDAR frame (``Tr^-1 P Tr`` from ``calib.txt``), one row a
scan in the order of ``oreos localize --poses-out``, so ``evo_ape kitti truth.kitti loc.kitti`` pairs the right
poses (issue 26). Checked by hand from the raw files, without evo; with evo, by evo's own reader and APE."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from localize_helpers import street_kitti_map
from typer.testing import CliRunner

from oreos.cli.main import app

runner = CliRunner()

TR_3X4 = np.array([[0.0, -1.0, 0.0, -0.08], [0.0, 0.0, -1.0, -0.06], [1.0, 0.0, 0.0, -0.27]])
"""velodyne -> cam0 as KITTI's: x forward becomes z, y left becomes -x, z up becomes -y; and a lever arm."""


def _rows(path) -> np.ndarray:
    """The data lines of a KITTI file as (N, 4, 4), read by hand (no oreos reader)."""
    vals = np.array([[float(v) for v in ln.split()] for ln in path.read_text().splitlines()
                     if ln.strip() and not ln.startswith("#")])
    out = np.tile(np.eye(4), (len(vals), 1, 1))
    out[:, :3, :] = vals.reshape(-1, 3, 4)
    return out


def _tr(calib_text: str) -> np.ndarray:
    (line,) = [ln for ln in calib_text.splitlines() if ln.startswith("Tr:")]
    T = np.eye(4)
    T[:3, :] = np.array([float(v) for v in line.split()[1:]]).reshape(3, 4)
    return T


@pytest.fixture(scope="module")
def cam_street(tmp_path_factory):
    """The street's map, and the same scans as a KITTI sequence whose poses are cam0's under a calib with an
    axis swap: a forgotten calib puts them metres off (and on other axes)."""
    root = tmp_path_factory.mktemp("camframe")
    ds, seq, out = street_kitti_map(root)
    cam = root / "cam" / "sequences" / "00"
    shutil.copytree(seq / "velodyne", cam / "velodyne")
    shutil.copy(seq / "times.txt", cam / "times.txt")
    (cam / "calib.txt").write_text("Tr: " + " ".join(f"{v:.12e}" for v in TR_3X4.ravel()) + "\n")
    Tr = _tr((cam / "calib.txt").read_text())
    P = np.stack([Tr @ T @ np.linalg.inv(Tr) for T in ds.poses])  # cam0 poses, as KITTI ships them
    (root / "cam" / "poses").mkdir()
    (root / "cam" / "poses" / "00.txt").write_text("".join(" ".join(f"{v:.12e}" for v in p[:3].ravel()) + "\n"
                                                          for p in P))
    return {"ds": ds, "map": out, "cam": cam, "poses": root / "cam" / "poses" / "00.txt"}


def test_poses_is_the_lidar_frame_by_hand_and_pairs_with_poses_out(cam_street, tmp_path):
    cam = cam_street["cam"]
    truth, loc = tmp_path / "truth.kitti", tmp_path / "loc.kitti"
    r = runner.invoke(app, ["poses", str(cam), "--out", str(truth)])
    assert r.exit_code == 0 and f"wrote {truth}: 4 true poses (KITTI)" in r.output, r.output
    Tr, P = _tr((cam / "calib.txt").read_text()), _rows(cam_street["poses"])
    by_hand = np.stack([np.linalg.inv(Tr) @ p @ Tr for p in P])
    np.testing.assert_allclose(_rows(truth), by_hand, atol=1e-9)
    np.testing.assert_allclose(by_hand, cam_street["ds"].poses, atol=1e-9)  # the frame the map was built in
    r = runner.invoke(app, ["localize", str(cam_street["map"]), str(cam), "--k", "4", "--poses-out", str(loc)])
    assert r.exit_code == 0 and f"wrote {loc}: 4 poses (KITTI)" in r.output, r.output
    est, true = _rows(loc), _rows(truth)
    assert len(est) == len(true) == 4  # what evo_ape kitti pairs line by line
    assert np.linalg.norm(est[:, :3, 3] - true[:, :3, 3], axis=1).max() < 0.1  # same order, same frame
    assert np.linalg.norm(est[:, :3, 3] - P[:, :3, 3], axis=1).min() > 5.0  # the cam0 file is not that frame


def test_poses_of_real_kitti_by_hand(shared_data, tmp_path):
    seq = shared_data / "kitti/sequences/00"
    out = tmp_path / "k00.kitti"
    r = runner.invoke(app, ["poses", str(seq), "--out", str(out)])
    assert r.exit_code == 0, r.output
    frames = sorted(int(p.stem) for p in (seq / "velodyne").glob("*.bin"))
    Tr, P = _tr((seq / "calib.txt").read_text()), _rows(shared_data / "kitti/poses/00.txt")
    rows = _rows(out)
    assert len(rows) == len(frames) and len(P) > len(frames)  # a row a scan file, not a line a frame
    np.testing.assert_allclose(rows, [np.linalg.inv(Tr) @ P[f] @ Tr for f in frames], atol=1e-6)
    x, y = rows[frames.index(94), :2, 3]  # 82 m ahead (x forward, the table's 81.64, 5.25); in cam0 z is ahead
    assert 80.0 < x < 83.0 and 4.0 < y < 6.5 and abs(P[94, 0, 3]) < 10.0 and P[94, 2, 3] > 80.0


def test_evo_reads_the_pair_as_oreos_wrote_it(cam_street, tmp_path):
    pytest.importorskip("evo")
    from evo.core import metrics
    from evo.tools import file_interface

    truth, loc = tmp_path / "t.kitti", tmp_path / "l.kitti"
    assert runner.invoke(app, ["poses", str(cam_street["cam"]), "--out", str(truth)]).exit_code == 0
    r = runner.invoke(app, ["localize", str(cam_street["map"]), str(cam_street["cam"]), "--k", "4",
                            "--poses-out", str(loc)])
    assert r.exit_code == 0, r.output
    ref, est = file_interface.read_kitti_poses_file(str(truth)), file_interface.read_kitti_poses_file(str(loc))
    assert ref.num_poses == est.num_poses == 4
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ape.get_statistic(metrics.StatisticsType.max) < 0.1
    cam0 = file_interface.read_kitti_poses_file(str(cam_street["poses"]))
    ape.process_data((cam0, est))
    assert ape.get_statistic(metrics.StatisticsType.max) > 5.0  # the evo_ape on poses/00.txt: wrong frame

