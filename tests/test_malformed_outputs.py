"""Issue 29, outputs and batches: an ``--out`` / ``--poses-out`` on a read-only filesystem (EROFS), a
read-only mount point (EBUSY) or a folder (EISDIR) is one ``error:`` line naming it, the old content kept;
a corrupt bag in an ``oreos localize`` batch is a failed row and the other scans still get theirs."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import one_error_line, synthetic_scan
from oreos.cli.main import app
from oreos.io.writers import write_kitti_bin

runner = CliRunner()


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A map of a 4-scan street (tiny weights) and a folder of queries: a_turned.bin, b_broken.bin."""
    from localize_helpers import street_map_with_queries

    return street_map_with_queries(tmp_path_factory.mktemp("street"))


@pytest.fixture()
def scan(tmp_path) -> Path:
    path = tmp_path / "scan.bin"
    write_kitti_bin(path, synthetic_scan(2000))
    return path


def _under(path, folder: Path) -> bool:
    p = Path(os.fsdecode(path)).absolute()
    return p == folder or folder in p.parents


def read_only(monkeypatch, folder: Path, err: int = errno.EROFS) -> None:
    """Simulate a read-only filesystem at ``folder``: creating a file or a folder in it fails with ``err``
    (mkdir of one that exists still says it exists, as the kernel does)."""
    folder = folder.absolute()
    real_open, real_mkdir = os.open, os.mkdir

    def guarded_open(path, flags, *args, **kwargs):
        if flags & (os.O_CREAT | os.O_WRONLY | os.O_RDWR) and _under(path, folder):
            raise OSError(err, os.strerror(err), os.fsdecode(path))
        return real_open(path, flags, *args, **kwargs)

    def guarded_mkdir(path, *args, **kwargs):
        if _under(path, folder):
            if os.path.lexists(path):
                raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), os.fsdecode(path))
            raise OSError(err, os.strerror(err), os.fsdecode(path))
        return real_mkdir(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", guarded_open)
    monkeypatch.setattr(os, "mkdir", guarded_mkdir)


# ------------------------------------------------------------------ read-only filesystems (EROFS)
def test_project_out_on_a_read_only_filesystem(tmp_path, monkeypatch, scan):
    ro = tmp_path / "ro"
    ro.mkdir()
    read_only(monkeypatch, ro)
    for name in ("img.npy", "img.png"):
        r = runner.invoke(app, ["project", str(scan), "--out", str(ro / name)])
        one_error_line(r, ro / name, "the filesystem is read-only")
    monkeypatch.undo()
    assert list(ro.iterdir()) == []


def test_poses_out_on_a_read_only_filesystem_is_refused_before_the_run(street, tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    read_only(monkeypatch, ro)
    r = runner.invoke(app, ["localize", str(street["map"]), str(street["queries"] / "a_turned.bin"),
                            "--poses-out", str(ro / "p.tum")])
    line = one_error_line(r, ro / "p.tum", "the filesystem is read-only")
    assert line.startswith(f"error: --poses-out {ro / 'p.tum'}: ") and "localized" not in r.output


def test_folder_out_on_a_read_only_filesystem(street, tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    read_only(monkeypatch, ro)
    r = runner.invoke(app, ["map", "merge", str(street["map"]), str(street["map"]), "--out", str(ro / "merged")])
    one_error_line(r, ro / "merged", "the filesystem is read-only")


# ------------------------------------------------------------------ a read-only mount point (EBUSY)
def test_folder_out_that_is_a_mount_point(street, tmp_path, monkeypatch):
    import oreos.storage.atomic as atomic

    out = tmp_path / "mnt"
    out.mkdir()  # an empty folder a filesystem is mounted on: every step works but the swap

    def busy(a, b):
        raise OSError(errno.EBUSY, os.strerror(errno.EBUSY), str(a), None, str(b))

    monkeypatch.setattr(atomic, "exchange", busy)
    r = runner.invoke(app, ["map", "merge", str(street["map"]), str(street["map"]), "--out", str(out)])
    one_error_line(r, out, "a mount point maybe, and cannot be replaced")
    assert list(out.iterdir()) == [] and [p.name for p in tmp_path.iterdir()] == ["mnt"]  # no temp folder left


def test_file_out_that_is_a_mount_point(tmp_path, monkeypatch, scan):
    out = tmp_path / "img.npy"
    out.write_bytes(b"old")
    real_replace = os.replace

    def busy(src, dst, *args, **kwargs):
        if Path(dst) == out:
            raise OSError(errno.EBUSY, os.strerror(errno.EBUSY), str(src), None, str(dst))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", busy)
    r = runner.invoke(app, ["project", str(scan), "--out", str(out)])
    one_error_line(r, out, "cannot be replaced")
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["img.npy", "scan.bin"]


# ------------------------------------------------------------------ a folder where a file goes (EISDIR)
def test_map_show_out_that_is_a_folder(street, tmp_path):
    folder = tmp_path / "a_folder.png"
    (folder / "keep").mkdir(parents=True)
    r = runner.invoke(app, ["map", "show", str(street["map"]), "--out", str(folder), "--force"])
    one_error_line(r, folder, "is a folder; give a file name")
    assert (folder / "keep").is_dir()


def test_project_out_that_is_a_folder(tmp_path, scan):
    folder = tmp_path / "img.npy"
    folder.mkdir()
    r = runner.invoke(app, ["project", str(scan), "--out", str(folder)])
    one_error_line(r, folder, "it is a folder; give a file name")
    assert folder.is_dir() and list(folder.iterdir()) == []


# ------------------------------------------------------------------ a corrupt bag in a batch
def test_a_corrupt_bag_in_a_localize_batch_is_a_failed_row(street, tmp_path):
    broken = tmp_path / "broken.bag"
    broken.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 50)
    good = street["queries"] / "a_turned.bin"
    r = runner.invoke(app, ["localize", str(street["map"]), str(good), str(broken), str(good), "--json", "--k", "4"])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert [d["scan"] for d in rows] == [str(good), str(broken), str(good)]
    assert rows[0]["success"] and rows[2]["success"], rows
    bad = rows[1]
    assert bad["success"] is False and bad["status"] == "unreadable" and bad["x"] is None
    assert bad["reason"].startswith(f"cannot read scan: {broken}: ") and "\n" not in bad["reason"]
    assert "3 scans: 2 localized, 0 not localized, 1 unreadable" in r.output
    t = runner.invoke(app, ["localize", str(street["map"]), str(broken), str(good), "--k", "4"])
    assert t.exit_code == 1 and f"unreadable: {broken}: " in t.output and "error:" not in t.output, t.output
    assert "2 scans: 1 localized, 0 not localized, 1 unreadable" in t.output


def test_scans_after_a_corrupt_bag_keep_their_poses_out_rows(street, tmp_path):
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(b"\x89MCAP0\r\n" + bytes(64))
    good = street["queries"] / "a_turned.bin"
    out = tmp_path / "p.kitti"
    r = runner.invoke(app, ["localize", str(street["map"]), str(broken), str(good), "--k", "4", "--poses-out", str(out),
                            "--poses-format", "kitti"])
    assert r.exit_code == 1 and "Traceback" not in r.output, r.output
    rows = [line.split() for line in out.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 1 and len(rows[0]) == 12
    R = np.array(rows[0], dtype=float).reshape(3, 4)[:, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
