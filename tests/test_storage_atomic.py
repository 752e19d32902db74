"""``atomic_write_bytes``: the data is on disk before the rename makes it the file, and the rename is on disk
after it (``os.fsync`` / ``os.replace`` recorded in order, each fsync named by the inode it reached)."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import pytest

from oreos.errors import OutputError

from oreos.storage import atomic
from oreos.storage.atomic import atomic_write_bytes, atomic_write_json


def _record(monkeypatch: pytest.MonkeyPatch) -> list[tuple[Any, ...]]:
    """Every os.fsync and os.replace from now on, in order: ("fsync", "file" | "dir", inode, size) and
    ("replace", src, dst); the real calls still run."""
    calls: list[tuple[Any, ...]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        st = os.fstat(fd)
        calls.append(("fsync", "dir" if stat.S_ISDIR(st.st_mode) else "file", st.st_ino, st.st_size))
        real_fsync(fd)

    def replace(src: Any, dst: Any, *a: Any, **kw: Any) -> None:
        calls.append(("replace", Path(src), Path(dst)))
        real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(atomic.os, "fsync", fsync)
    monkeypatch.setattr(atomic.os, "replace", replace)
    return calls


@pytest.mark.parametrize("exists", [False, True])
def test_the_file_is_fsynced_before_the_rename_and_the_folder_after(tmp_path, monkeypatch, exists):
    target = tmp_path / "out" / "data.bin"
    if exists:
        target.parent.mkdir()
        target.write_bytes(b"old contents")
    data = b"x" * 10_000
    calls = _record(monkeypatch)
    atomic_write_bytes(target, data)

    assert target.read_bytes() == data
    assert [c[:2] for c in calls] == [("fsync", "file"), ("replace", calls[1][1]), ("fsync", "dir")], calls
    _, _, file_inode, size_at_fsync = calls[0]
    _, tmp, dst = calls[1]
    assert size_at_fsync == len(data)  # fsynced once every byte was written
    assert file_inode == target.stat().st_ino  # the fsynced file is the one renamed into place
    assert tmp.parent == target.parent and tmp != target and dst == target and not tmp.exists()
    assert calls[2][2] == target.parent.stat().st_ino  # then the folder holding the new name
    assert [p.name for p in target.parent.iterdir()] == ["data.bin"]  # no temp file left


def test_the_json_writer_goes_the_same_way(tmp_path, monkeypatch):
    calls = _record(monkeypatch)
    atomic_write_json(tmp_path / "a.json", {"b": 1})
    assert [c[:2] for c in calls] == [("fsync", "file"), ("replace", calls[1][1]), ("fsync", "dir")]
    assert (tmp_path / "a.json").read_text() == '{\n  "b": 1\n}\n'


def test_a_failed_rename_leaves_the_old_file_and_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "data.bin"
    target.write_bytes(b"old")

    def failing(src: Any, dst: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", failing)
    with pytest.raises(OutputError, match="data.bin: cannot write it .no space left"):  # one line naming the file
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["data.bin"]
