"""Every malformed input named in issue 14 gives one OreosError naming the file and what is wrong."""

from __future__ import annotations

import builtins
import io
import logging

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.errors import ScanReadError
from oreos.io.readers import read_scan
from oreos.io.writers import write_kitti_bin, write_pcd, write_ply

PTS = synthetic_scan(200)
BODY = PTS.astype("<f4").tobytes()
PLY_PROPS = "property float x\nproperty float y\nproperty float z\nproperty float intensity\n"
PCD_HEAD = "VERSION 0.7\nFIELDS {fields}\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT {count}\nWIDTH 200\nHEIGHT 1\nPOINTS {points}\nDATA binary\n"


def ply(header: str, body: bytes = BODY) -> bytes:
    return ("ply\n" + header + "end_header\n").encode() + body


def pcd(fields: str = "x y z intensity", count: str = "1 1 1 1", points: str = "200", body: bytes = BODY) -> bytes:
    return PCD_HEAD.format(fields=fields, count=count, points=points).encode() + body


FMT = "format binary_little_endian 1.0\n"
CASES = {
    "no-format.ply": (ply("element vertex 200\n" + PLY_PROPS), "PLY header has no format line"),
    "count-abc.ply": (ply(FMT + "element vertex abc\n" + PLY_PROPS), "count 'abc' is not a whole number"),
    "no-count.ply": (ply(FMT + "element vertex\n" + PLY_PROPS), "an element needs a name and a count"),
    "no-name.ply": (ply(FMT + "element vertex 200\nproperty float\n" + PLY_PROPS[17:]), "a property needs a type and a name"),
    "ends-at-header.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                           b"property float z\nend_header", "fewer than the 3 vertices"),
    "negative.ply": (ply(FMT + "element vertex -5\n" + PLY_PROPS), "count is negative"),
    "dup.ply": (ply(FMT + "element vertex 200\n" + PLY_PROPS.replace(" y\n", " x\n")), "names the field 'x' twice"),
    "count2.pcd": (pcd(count="2 1 1 1", body=BODY * 2), "field 'x' has COUNT 2"),
    "points-neg.pcd": (pcd(points="-1"), "POINTS is negative"),
    "points-vs-width.pcd": (pcd(points="100"), "POINTS 100 is not WIDTH x HEIGHT"),
    "dup.pcd": (pcd(fields="x y z x"), "names the field 'x' twice"),
    "huge.npy": (b"\x93NUMPY\x01\x00v\x00" + b"{'descr': '<f4', 'fortran_order': False, 'shape': (100000000000, 4), }"
                 .ljust(117) + b"\n" + BODY, r"declares a 100000000000 x 4 float32 array \(1\.46 TiB\)"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_scan_files_name_the_file_and_the_fault(tmp_path, name):
    data, message = CASES[name]
    (tmp_path / name).write_bytes(data)
    with pytest.raises(ScanReadError, match=message) as info:
        read_scan(tmp_path / name)
    assert str(info.value).startswith(str(tmp_path / name)) and "\n" not in str(info.value)


def test_npz_named_npy(tmp_path):
    np.savez(tmp_path / "a.npz", a=PTS)
    (tmp_path / "a.npy").write_bytes((tmp_path / "a.npz").read_bytes())
    with pytest.raises(ScanReadError, match=r"a\.npy: is a zip archive \(an \.npz\?\)"):
        read_scan(tmp_path / "a.npy")


def test_npy_of_complex_or_wrong_shape(tmp_path):
    np.save(tmp_path / "c.npy", PTS.astype(np.complex64))
    with pytest.raises(ScanReadError, match="numeric"):
        read_scan(tmp_path / "c.npy")
    np.save(tmp_path / "s.npy", PTS[:, :2])
    with pytest.raises(ScanReadError, match=r"got shape \(200, 2\)"):
        read_scan(tmp_path / "s.npy")


def test_fortran_order_npy_reads_the_same(tmp_path):
    np.save(tmp_path / "f.npy", np.asfortranarray(PTS))
    np.testing.assert_array_equal(read_scan(tmp_path / "f.npy"), PTS)


def test_folder_given_as_a_scan(tmp_path):
    with pytest.raises(ScanReadError, match="is a folder, not a scan file"):
        read_scan(tmp_path)
    (tmp_path / "x.bin").mkdir()
    with pytest.raises(ScanReadError, match=r"x\.bin: is a folder"):
        read_scan(tmp_path / "x.bin")


@pytest.mark.parametrize("suffix", [".bin", ".pcd", ".ply", ".npy"])
def test_unreadable_file(tmp_path, monkeypatch, suffix):
    # the tests run as root, whom chmod 000 does not stop: deny the open itself
    path = tmp_path / f"a{suffix}"
    {".bin": write_kitti_bin, ".pcd": write_pcd, ".ply": write_ply, ".npy": np.save}[suffix](path, PTS)
    real_open = builtins.open

    def deny(file, *args, **kwargs):
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", deny)
    monkeypatch.setattr(io, "open", deny)
    with pytest.raises(ScanReadError, match=r"a\.\w+: cannot read the file \(Permission denied\)"):
        read_scan(path)


def test_points_at_float32_max_are_called_out_of_range_not_nan(tmp_path, caplog):
    pts = np.full((200, 4), np.finfo(np.float32).max, np.float32)
    np.save(tmp_path / "max.npy", pts)
    with pytest.raises(ScanReadError) as info:
        read_scan(tmp_path / "max.npy")
    msg = str(info.value)
    assert "beyond 10000 m of the sensor" in msg and "NaN" not in msg
    mixed = PTS.copy()
    mixed[:10, :3] = 1e6
    write_kitti_bin(tmp_path / "mixed.bin", mixed)
    with caplog.at_level(logging.WARNING, logger="oreos"):
        out = read_scan(tmp_path / "mixed.bin")
    assert len(out) == 190 and "dropped 10 of 200 points with coordinates beyond" in caplog.text
