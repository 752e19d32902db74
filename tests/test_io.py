"""Scan readers: every format round-trips, every bad input has its own message."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.errors import OreosError, ScanReadError
from oreos.io.readers import read_scan
from oreos.io.writers import write_kitti_bin, write_pcd, write_ply


@pytest.mark.parametrize("kind", ["bin", "pcd-binary", "pcd-ascii", "ply-binary", "ply-ascii", "npy"])
def test_round_trip(tmp_path, kind):
    pts = synthetic_scan(300)
    if kind == "bin":
        path = tmp_path / "000000.bin"
        write_kitti_bin(path, pts)
    elif kind.startswith("pcd"):
        path = tmp_path / "scan.pcd"
        write_pcd(path, pts, binary=kind.endswith("binary"))
    elif kind.startswith("ply"):
        path = tmp_path / "scan.ply"
        write_ply(path, pts, binary=kind.endswith("binary"))
    else:
        path = tmp_path / "scan.npy"
        np.save(path, pts)
    out = read_scan(path)
    assert out.dtype == np.float32 and out.shape == (300, 4)
    np.testing.assert_allclose(out, pts, rtol=1e-6, atol=1e-6)


def test_npy_xyz_only_gets_zero_intensity(tmp_path):
    pts = synthetic_scan(200)[:, :3].astype(np.float64)
    np.save(tmp_path / "a.npy", pts)
    out = read_scan(tmp_path / "a.npy")
    assert out.shape == (200, 4) and (out[:, 3] == 0).all()


def test_nclt_decoding(tmp_path):
    # hand-made NCLT points: x, y, z = value * 0.005 - 100
    raw = np.zeros(120, dtype=[("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("i", "u1"), ("l", "u1")])
    raw["x"], raw["y"], raw["z"], raw["i"] = 20400, 19600, 20200, 255  # 2.0, -2.0, 1.0 m
    folder = tmp_path / "velodyne_sync"
    folder.mkdir()
    raw.tofile(folder / "1000000.bin")
    pts = read_scan(folder / "1000000.bin", fmt="nclt")
    np.testing.assert_allclose(pts[0], [2.0, -2.0, 1.0, 1.0], atol=1e-5)


def test_real_kitti_and_nclt(shared_data):
    k = read_scan(shared_data / "kitti/sequences/00/velodyne/000000.bin")
    assert k.shape == (124668, 4)
    path = shared_data / "nclt/2012-01-15/velodyne_sync/1326652795280148.bin"
    n = read_scan(path)
    assert n.shape == (23546, 4)
    # z-up: the HDL-32E's lowest laser (id 0, -30.67 deg nominal) points down; nothing far above the +10.67 deg top beam
    laser = np.fromfile(path, dtype=np.uint8).reshape(-1, 8)[:, 7]
    elevation_deg = np.degrees(np.arcsin(n[:, 2] / np.linalg.norm(n[:, :3], axis=1)))
    assert np.median(elevation_deg[laser == 0]) < -25.0
    assert (elevation_deg < 12.0).mean() > 0.999


def test_not_whole_points(tmp_path):
    path = tmp_path / "bad.bin"
    path.write_bytes(b"\0" * 18)
    with pytest.raises(ScanReadError, match=r"bad\.bin: size 18 bytes is not a whole number of KITTI points"):
        read_scan(path)
    folder = tmp_path / "velodyne_sync"
    folder.mkdir()
    (folder / "1.bin").write_bytes(b"\0" * 13)
    with pytest.raises(ScanReadError, match="not a whole number of NCLT points"):
        read_scan(folder / "1.bin")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.bin"
    path.touch()
    with pytest.raises(ScanReadError, match=r"empty\.bin: the file is empty"):
        read_scan(path)


def test_unknown_extension(tmp_path):
    path = tmp_path / "scan.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(ScanReadError, match=r"scan\.xyz: unknown scan extension '\.xyz'"):
        read_scan(path)


def test_missing_file(tmp_path):
    with pytest.raises(ScanReadError, match="no such scan file"):
        read_scan(tmp_path / "nope.bin")


def test_nan_inf_dropped_and_counted(tmp_path, caplog):
    pts = synthetic_scan(300)
    pts[:5, 0] = np.nan
    pts[5:7, 2] = np.inf
    write_kitti_bin(tmp_path / "n.bin", pts)
    with caplog.at_level(logging.WARNING, logger="oreos"):
        out = read_scan(tmp_path / "n.bin")
    assert len(out) == 293 and np.isfinite(out).all()
    assert "dropped 7 of 300 points with NaN or inf" in caplog.text


def test_too_few_points(tmp_path):
    pts = synthetic_scan(50)
    write_kitti_bin(tmp_path / "few.bin", pts)
    with pytest.raises(ScanReadError, match="only 50 valid points, fewer than the minimum of 100"):
        read_scan(tmp_path / "few.bin")
    assert len(read_scan(tmp_path / "few.bin", min_points=10)) == 50


def test_truncated_pcd_and_ply(tmp_path):
    pts = synthetic_scan(300)
    write_pcd(tmp_path / "a.pcd", pts)
    data = (tmp_path / "a.pcd").read_bytes()
    (tmp_path / "a.pcd").write_bytes(data[:-100])
    with pytest.raises(ScanReadError, match="PCD binary data is truncated"):
        read_scan(tmp_path / "a.pcd")
    write_ply(tmp_path / "a.ply", pts)
    data = (tmp_path / "a.ply").read_bytes()
    (tmp_path / "a.ply").write_bytes(data[:-100])
    with pytest.raises(ScanReadError, match="PLY binary data is truncated"):
        read_scan(tmp_path / "a.ply")


def test_malformed_headers(tmp_path):
    (tmp_path / "a.pcd").write_text("VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n")
    with pytest.raises(ScanReadError, match="PCD has no 'x' field"):
        read_scan(tmp_path / "a.pcd")
    (tmp_path / "b.ply").write_text("not a ply\n")
    with pytest.raises(ScanReadError, match="not a PLY file"):
        read_scan(tmp_path / "b.ply")
    (tmp_path / "c.npy").write_bytes(b"garbage")
    with pytest.raises(ScanReadError, match=r"c\.npy: not a readable \.npy array"):
        read_scan(tmp_path / "c.npy")


def test_errors_are_oreos_errors():
    assert issubclass(ScanReadError, OreosError)
