"""Maps that scale: lazy loading, the cache's byte bound, the persistent index, sessions, damage after load."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, scan_at, street_world
from test_mapping import tiny_map

from oreos.map import ops as map_ops
from oreos.errors import MapError
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.map.manifest import manifest_digest
from oreos.map.index import INDEX_FILE, DescriptorIndex
from oreos.map.store import Rows
from oreos.map.place_map import PlaceMap


@pytest.fixture(scope="module")
def world():
    return street_world()


@pytest.fixture(scope="module")
def model():
    return ProfileModel()


def test_load_reads_no_array(tmp_path, monkeypatch):
    out = tiny_map(6).save(tmp_path / "map")
    import oreos.map.store as store
    import oreos.map.folder as mapping

    def no_reading(*args, **kwargs):
        raise AssertionError("an array was read or hashed at load")

    monkeypatch.setattr(store.os, "preadv", no_reading)
    monkeypatch.setattr(mapping, "sha256_file", no_reading)
    monkeypatch.setattr(store, "sha256_file", no_reading)
    pm = PlaceMap.load(out)
    assert isinstance(pm.w, Rows) and isinstance(pm.cloud_cm, Rows)  # read on demand
    assert isinstance(pm.v, np.memmap) and isinstance(pm.poses, np.memmap)  # mapped, not read
    assert len(pm) == 6 and pm.w.shape == (6, 1, 900)
    monkeypatch.undo()
    np.testing.assert_array_equal(pm.w[[4, 1, 4]], tiny_map(6).w[[4, 1, 4]])  # read on demand, any order
    np.testing.assert_array_equal(pm.poses[3], tiny_map(6).poses[3])
    np.testing.assert_array_equal(pm.cloud(2), tiny_map(6).cloud(2))


def test_cache_is_bounded_in_bytes(world, model):
    pm = PlaceMap.build(StreetDataset(world, n=8), model, every_m=None)
    one = Localizer(pm, model)._target(0).nbytes
    loc = Localizer(pm, model, LocalizerConfig(cache_mb=2.5 * one / 1e6))
    for i in range(len(pm)):
        loc._target(i)
        assert loc.cache_bytes <= loc.config.cache_mb * 1e6 and loc.cache_bytes == loc._target_bytes
    assert sorted(loc._targets) == [6, 7]  # the two most recently used
    loc._target(6)  # a hit moves it to the end: 7 is dropped next
    loc._target(0)
    assert sorted(loc._targets) == [0, 6]
    tiny = Localizer(pm, model, LocalizerConfig(cache_mb=0.0))  # below one place: the newest is kept
    tiny._target(3)
    tiny._target(4)
    assert list(tiny._targets) == [4]
    pre = Localizer(pm, model, LocalizerConfig(preload=100, cache_mb=2.5 * one / 1e6))  # fills the cache, no more
    assert len(pre._targets) >= 2 and pre.cache_bytes <= pre.config.cache_mb * 1e6


@pytest.mark.parametrize("kind", ["ivf", "hnsw", "exact"])
def test_persistent_index_round_trip(tmp_path, monkeypatch, kind):
    g = np.random.default_rng(0)
    pm = tiny_map(400)
    pm.v = g.standard_normal((400, 8)).astype(np.float32)
    out = pm.save(tmp_path / "map", index=kind)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["index"]["kind"] == kind
    assert (out / INDEX_FILE).is_file() == (kind != "exact")
    queries = pm.v[::7] + 0.01 * g.standard_normal((len(pm.v[::7]), 8)).astype(np.float32)
    before, _ = pm.index(kind).search(queries, 3)
    if kind == "ivf":  # loading must not train again
        import faiss

        monkeypatch.setattr(faiss.IndexIVFScalarQuantizer, "train", lambda *a: pytest.fail("retrained"))
    back = PlaceMap.load(out, verify=True)
    index = back.index()
    assert index.kind == kind
    after, _ = index.search(queries, 3)
    np.testing.assert_array_equal(before, after)
    if kind == "ivf":
        assert index.params["nprobe"] == manifest["index"]["nprobe"]


def test_damaged_index_file_is_a_map_error(tmp_path):
    pm = tiny_map(400)
    out = pm.save(tmp_path / "map", index="ivf")
    (out / INDEX_FILE).write_bytes(b"not faiss")
    with pytest.raises(MapError, match="index.faiss"):
        PlaceMap.load(out, verify=True)
    with pytest.raises(MapError, match="index.faiss: not a readable faiss index"):
        PlaceMap.load(out).index()


def test_add_session_then_its_queries_localize(tmp_path, world, model):
    first = PlaceMap.build(StreetDataset(world, n=3, step_m=12.0), model, every_m=None)  # x = 10, 22, 34 m
    out = first.save(tmp_path / "map")
    query = scan_at(world, 70.3, 0.2, 40.0)  # 70 m: far from every place of the first session
    assert not Localizer(PlaceMap.load(out), model).localize(query).success
    later = StreetDataset(world, n=8, step_m=12.0)
    later.frame_ids = list(range(100, 108))
    new = PlaceMap.build(later, model, frames="105-107", every_m=None)  # x = 70, 82, 94 m
    map_ops.add_session(out, new, name="second drive")
    pm = PlaceMap.load(out, verify=True)
    assert len(pm) == 6 and [s["name"] for s in pm.sessions] == ["street", "second drive"]
    assert [s["num_places"] for s in pm.sessions] == [3, 3]
    np.testing.assert_array_equal(pm.session_ids(), [0, 0, 0, 1, 1, 1])
    res = Localizer(pm, model).localize(query)
    assert res.success and res.candidate_frame_id == 105
    assert abs(res.x_m - 70.3) < 0.2 and abs(res.y_m - 0.2) < 0.2
    map_ops.remove_session(out, 0)
    pm = PlaceMap.load(out, verify=True)
    assert len(pm) == 3 and [s["id"] for s in pm.sessions] == [1]
    assert Localizer(pm, model).localize(query).success
    with pytest.raises(MapError, match="its only one"):
        map_ops.remove_session(out, 1)


def test_merge_two_maps_and_refuse_other_models(tmp_path, world, model):
    a = PlaceMap.build(StreetDataset(world, n=2), model, every_m=None).save(tmp_path / "a")
    b = PlaceMap.build(StreetDataset(world, n=4), model, frames="2-3", every_m=None).save(tmp_path / "b")
    out = map_ops.merge_maps(a, b, tmp_path / "ab")
    pm = PlaceMap.load(out, verify=True)
    assert len(pm) == 4 and [s["id"] for s in pm.sessions] == [0, 1]
    np.testing.assert_array_equal(np.asarray(pm.frame_ids), [0, 1, 2, 3])
    np.testing.assert_array_equal(pm.cloud(3), PlaceMap.load(b).cloud(1))
    tiny_map(3).save(tmp_path / "other")
    with pytest.raises(MapError, match="another model"):
        map_ops.merge_maps(a, tmp_path / "other", tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize("name", ["cloud_cm", "w", "v", "poses"])
def test_truncated_after_load_is_a_map_error_not_a_pose(tmp_path, world, model, name):
    out = PlaceMap.build(StreetDataset(world, n=4), model, every_m=None).save(tmp_path / "map")
    loc = Localizer(PlaceMap.load(out), model)
    query = scan_at(world, 22.2, 0.1, 30.0)
    assert loc.localize(query).success
    path = out / f"{name}.npy"
    os.truncate(path, path.stat().st_size - 64)
    with pytest.raises(MapError, match=rf"{name}\.npy: changed since the map was loaded"):
        loc.localize(query)
    with pytest.raises(MapError, match=rf"{name}\.npy: its header declares"):
        PlaceMap.load(out)  # and a fresh load refuses it at once


def test_short_read_is_a_map_error(tmp_path):
    out = tiny_map(4).save(tmp_path / "map")
    pm = PlaceMap.load(out)
    pm.cloud_cm.file_bytes = pm.cloud_cm.file_bytes  # the guard agrees; only the read can tell
    os.truncate(out / "cloud_cm.npy", 140)
    pm.cloud_cm.check = lambda: None  # a race: the file shrank between the check and the read
    with pytest.raises(MapError, match="truncated after the map was loaded"):
        pm.cloud(3)


def test_a_layout_1_map_still_loads(tmp_path):
    out = tiny_map(5).save(tmp_path / "map")
    m = json.loads((out / "manifest.json").read_text())
    for key in ("layout", "sessions", "index", "manifest_sha256"):
        m.pop(key)
    m["arrays"].pop("session")
    (out / "session.npy").unlink()
    m["manifest_sha256"] = manifest_digest(m)
    (out / "manifest.json").write_text(json.dumps(m))
    pm = PlaceMap.load(out, verify=True)
    assert len(pm.sessions) == 1 and pm.index().kind == "exact"
    np.testing.assert_array_equal(pm.session_ids(), np.zeros(5))
    idx, _ = pm.search(np.asarray(pm.v)[2], 1)
    assert idx[0] == 2


def test_places_sharing_scans(tmp_path):
    base = tiny_map(3)
    shared = PlaceMap(sensor=base.sensor, model=base.model, poses=np.concatenate([base.poses, base.poses]),
                      frame_ids=np.arange(6), v=np.concatenate([base.v, -base.v]), w=base.w,
                      cloud_offsets=base.cloud_offsets, cloud_cm=base.cloud_cm, place_scan=np.r_[0, 1, 2, 0, 1, 2])
    out = shared.save(tmp_path / "map")
    pm = PlaceMap.load(out, verify=True)
    np.testing.assert_array_equal(pm.cloud(4), base.cloud(1))
    np.testing.assert_array_equal(pm.w_places[[5, 0]], base.w[[2, 0]])
    assert DescriptorIndex(np.asarray(pm.v), "exact").search(-base.v[2], 1)[0][0] == 5


def test_icp_tries_are_budgeted_and_a_hopeless_query_still_fails(world, model):
    pm = PlaceMap.build(StreetDataset(world, n=8), model, every_m=None)
    elsewhere = scan_at(street_world(seed=5), 40.0, 0.3, 90.0)  # a street the map does not hold
    budgeted = Localizer(pm, model, LocalizerConfig(max_icp_tries=3)).localize(elsewhere)
    assert not budgeted.success and budgeted.icp_tries == 3 and np.isnan(budgeted.x_m)
    unbounded = Localizer(pm, model, LocalizerConfig(max_icp_tries=100, confident_yaw=2.0)).localize(elsewhere)
    assert not unbounded.success and unbounded.icp_tries == 5 * 4  # every candidate, every hypothesis
    assert unbounded.fitness < 0.55 and budgeted.fitness < 0.55  # no wrong pose either way


def test_save_auto_keeps_an_approximate_index_but_not_an_exact_one_of_a_large_map(tmp_path, monkeypatch):
    import oreos.map.place_map as mapping

    pm = tiny_map(400)
    pm.index("hnsw")
    out = pm.save(tmp_path / "a")  # auto keeps the index the map has
    assert json.loads((out / "manifest.json").read_text())["index"]["kind"] == "hnsw"
    import oreos.map.index as map_index

    monkeypatch.setattr(mapping, "AUTO_APPROX_MIN_PLACES", 100)  # 400 places count as a large map
    monkeypatch.setattr(map_index, "AUTO_APPROX_MIN_PLACES", 100)
    big = tiny_map(400)
    big.index("exact")  # e.g. searched before saving
    out = big.save(tmp_path / "b")
    assert json.loads((out / "manifest.json").read_text())["index"]["kind"] == "ivf"
    assert PlaceMap.load(out).index().kind == "ivf"
