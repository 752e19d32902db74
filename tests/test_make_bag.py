"""scripts/make_bag.py: a dataset's scans and poses as a bag (oreos.io.bag_writer) read back as they were."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, synthetic_scan
from oreos.geometry import se2_to_matrix

pytest.importorskip("rosbags", reason="the ros extra (rosbags) is not installed: pip install -e '.[dev]'")

from oreos.datasets.factory import open_dataset  # noqa: E402
from oreos.io.readers import read_scan  # noqa: E402


def _make_bag():
    spec = importlib.util.spec_from_file_location("make_bag", ROOT / "scripts" / "make_bag.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    d = tmp_path / "scans"
    d.mkdir()
    poses = [se2_to_matrix(2.0 * i, 0.5 * i, 30.0 * i) for i in range(4)]
    for i in range(4):
        synthetic_scan(3000, seed=i).tofile(d / f"{i:06d}.bin")
    (d / "poses.txt").write_text("".join(" ".join(f"{v:.9g}" for v in T[:3].ravel()) + "\n" for T in poses))
    return d


@pytest.mark.parametrize("kind, name", [("ros1", "drive.bag"), ("mcap", "drive")])
def test_scans_and_poses_come_back_from_the_bag(folder: Path, tmp_path: Path, kind: str, name: str, capsys):
    main = _make_bag()
    assert main([str(folder), str(tmp_path / name), "--kind", kind, "--frames", "1-3", "--tum", str(tmp_path / "gt.tum"),
                 "--t0-s", "100"]) == 0
    assert "3 scans on /velodyne_points" in capsys.readouterr().out
    bag = open_dataset(tmp_path / name, topic="/velodyne_points", pose_topic="/odom")
    try:
        assert len(bag) == 3
        src = open_dataset(folder)
        for j, i in enumerate((1, 2, 3)):
            np.testing.assert_array_equal(bag.read_points(j), read_scan(folder / f"{i:06d}.bin"))
            np.testing.assert_allclose(bag.poses[j], src.poses[i], atol=1e-6)
        np.testing.assert_allclose(bag.times_s, [100.1, 100.2, 100.3], atol=1e-6)  # 0.1 s a frame number
    finally:
        bag.close()
    tum = np.loadtxt(tmp_path / "gt.tum")
    np.testing.assert_allclose(tum[:, 0], [100.1, 100.2, 100.3], atol=1e-6)
    np.testing.assert_allclose(tum[:, 1:3], [[2.0, 0.5], [4.0, 1.0], [6.0, 1.5]], atol=1e-6)


def test_refuses_an_existing_path_and_a_bag_suffix_for_a_folder(folder: Path, tmp_path: Path, capsys):
    main = _make_bag()
    (tmp_path / "old.bag").write_text("mine")
    assert main([str(folder), str(tmp_path / "old.bag")]) == 1
    assert main([str(folder), str(tmp_path / "new.bag"), "--kind", "mcap"]) == 1
    err = capsys.readouterr().err
    assert "old.bag: exists" in err and "a mcap bag is a rosbag2 folder; name it without .bag" in err
    assert (tmp_path / "old.bag").read_text() == "mine"
