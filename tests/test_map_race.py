"""Issue 29: a map loaded while ``oreos map add`` / ``map remove`` rewrite it is one version, whole.

A rewrite builds the new version in a temp folder and swaps it in; a load that opened the manifest of one
version and arrays of the other (or mapped an array again by path after the swap) raised "mmap length is
greater than file size" or called a healthy map corrupt. Bounded: a few seconds, a few hundred loads.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from oreos.errors import MapError
from oreos.map import store
from oreos.map.place_map import PlaceMap
from test_mapping import tiny_map

VERSIONS = {5: tiny_map(5, seed=0), 9: tiny_map(9, seed=1)}
"""Two versions of one map, told apart by their number of places."""


def assert_one_version(pm: PlaceMap) -> int:
    """The version ``pm`` is, after checking every array (and its search) against it."""
    want = VERSIONS[len(pm)]
    for name in ("poses", "frame_ids", "v", "w", "cloud_offsets", "cloud_cm"):
        np.testing.assert_array_equal(np.asarray(getattr(pm, name)), np.asarray(getattr(want, name)), err_msg=name)
    idx, _ = pm.search(want.v[3], 1)
    assert int(idx[0]) == 3
    return len(pm)


def test_loads_racing_rewrites_never_err_and_see_one_version(tmp_path):
    path = tmp_path / "map"
    VERSIONS[5].save(path, index="hnsw")  # an index file too: opened lazily, after the load
    stop, writes, failures = threading.Event(), [0], []

    def rewrite() -> None:
        try:
            while not stop.is_set():
                VERSIONS[9 if writes[0] % 2 == 0 else 5].save(path, index="hnsw")
                writes[0] += 1
        except BaseException as exc:  # pragma: no cover - reported below
            failures.append(exc)

    writer = threading.Thread(target=rewrite, daemon=True)
    writer.start()
    seen, errors, loads, t0 = set(), [], 0, time.monotonic()
    try:
        while loads < 300 and time.monotonic() - t0 < 4.0:
            loads += 1
            try:
                seen.add(assert_one_version(PlaceMap.load(path)))
            except Exception as exc:  # MapError, ValueError: a mix of versions
                errors.append(f"{type(exc).__name__}: {exc}")
    finally:
        stop.set()
        writer.join(timeout=30)
    assert not failures, failures
    assert not errors, f"{len(errors)} of {loads} loads failed during {writes[0]} rewrites: {errors[:3]}"
    assert writes[0] >= 5 and seen == {5, 9}, (writes[0], seen)


def test_a_rewrite_between_two_array_files_is_loaded_again(tmp_path, monkeypatch):
    """Deterministic: the map is rewritten after the load opened its first array; the load is done again
    and gives the new version, whole."""
    path = tmp_path / "map"
    VERSIONS[5].save(path)
    real_open_entry, calls = store.open_entry, [0]

    def open_entry_then_rewrite(folder, entry):
        rows = real_open_entry(folder, entry)
        calls[0] += 1
        if calls[0] == 1:
            VERSIONS[9].save(path)
        return rows

    import oreos.map.folder as map_folder

    monkeypatch.setattr(map_folder, "open_entry", open_entry_then_rewrite)
    assert assert_one_version(PlaceMap.load(path)) == 9


def test_a_loaded_map_keeps_reading_its_version_after_a_rewrite(tmp_path):
    path = tmp_path / "map"
    VERSIONS[5].save(path)
    pm = PlaceMap.load(path)
    VERSIONS[9].save(path)  # swapped in; the old files are gone from the folder, not from pm
    assert assert_one_version(pm) == 5
    np.testing.assert_array_equal(pm.cloud(4), VERSIONS[5].cloud(4))
    assert assert_one_version(PlaceMap.load(path)) == 9


def test_a_map_rewritten_at_every_load_gives_up_with_one_error(tmp_path, monkeypatch):
    path = tmp_path / "map"
    VERSIONS[5].save(path)
    monkeypatch.setattr(store, "_same_folder", lambda path, dir_fd: False)
    with pytest.raises(MapError, match=f"rewritten {store.LOAD_TRIES} times while it was being loaded"):
        PlaceMap.load(path)
