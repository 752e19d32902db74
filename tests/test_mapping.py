"""The place map: frame selection, kNN, build, atomic save/load, integrity and model checks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, street_world

from oreos.storage.atomic import FORMAT_VERSION
from oreos.errors import ConfigError, MapError, SensorError
from oreos.geometry import se2_to_matrix
from oreos.map.place_map import (
    CLOUD_SCALE_M,
    DescriptorIndex,
    PlaceMap,
    model_identity,
    parse_frames,
)
from oreos.sensors import get_sensor


def tiny_map(n: int = 5, seed: int = 0) -> PlaceMap:
    g = np.random.default_rng(seed)
    v = g.standard_normal((n, 8)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    sizes = g.integers(3, 9, n)
    offsets = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    return PlaceMap(
        sensor=get_sensor("hdl64"),
        model={"arch": "oreos-eq", "weights_sha256": "state:abc", "weights_source": "in-memory", "config": {}},
        poses=np.stack([se2_to_matrix(float(i), 0.0, 10.0 * i) for i in range(n)]),
        frame_ids=np.arange(100, 100 + n, dtype=np.int64),
        v=v,
        w=g.standard_normal((n, 1, 900)).astype(np.float16),
        cloud_offsets=offsets,
        cloud_cm=g.integers(-3000, 3000, (int(offsets[-1]), 3)).astype(np.int16),
        info={"note": "tiny"},
    )


@pytest.fixture(scope="module")
def street():
    world = street_world()
    return world, StreetDataset(world, n=6)


# ------------------------------------------------------------------ frames
def test_parse_frames_specs():
    assert parse_frames("720") == [720]
    assert parse_frames("0-4") == [0, 1, 2, 3, 4]
    assert parse_frames("0-10:5, 3") == [0, 3, 5, 10]
    for bad in ("a-b", "5-2", "1-4:0", ""):
        with pytest.raises(ConfigError, match="--frames"):
            parse_frames(bad)


# ------------------------------------------------------------------ kNN
def test_exact_index_matches_hand_computed_neighbours():
    v = np.array([[1, 0], [0, 1], [-1, 0], [0.6, 0.8]], np.float32)
    idx, dist = DescriptorIndex(v, "exact").search(np.array([0.9, 0.1], np.float32), 2)
    assert idx.tolist() == [0, 3]
    np.testing.assert_allclose(dist, [np.hypot(0.1, 0.1), np.hypot(0.3, 0.7)], rtol=1e-5)
    idx_b, _ = DescriptorIndex(v, "exact").search(np.array([[0, 1], [-1, 0.1]], np.float32), 1)
    assert idx_b[:, 0].tolist() == [1, 2]
    # k larger than the map: all places, sorted
    idx_all, d_all = DescriptorIndex(v, "exact").search(np.array([0.0, 1.0], np.float32), 10)
    assert len(idx_all) == 4 and np.all(np.diff(d_all) >= 0)


@pytest.mark.parametrize("kind", ["hnsw", "ivf"])
def test_approximate_indexes_find_clear_neighbours(kind):
    g = np.random.default_rng(1)
    v = g.standard_normal((2000, 16)).astype(np.float32)
    q = v[[5, 77, 1999]] + 0.01 * g.standard_normal((3, 16)).astype(np.float32)
    idx, _ = DescriptorIndex(v, kind, nlist=16, nprobe=4).search(q, 1)
    assert idx[:, 0].tolist() == [5, 77, 1999]


def test_index_rejects_wrong_dims():
    with pytest.raises(ConfigError, match="3 dims, the map's have 2"):
        DescriptorIndex(np.zeros((3, 2), np.float32)).search(np.zeros(3, np.float32), 1)
    with pytest.raises(ConfigError, match="index kind"):
        DescriptorIndex(np.zeros((3, 2), np.float32), "kdtree")


# ------------------------------------------------------------------ build
def test_build_describes_selected_places(street):
    _, ds = street
    model = ProfileModel()
    pm = PlaceMap.build(ds, model, every_m=20.0)  # places 12 m apart -> every other one
    assert pm.frame_ids.tolist() == [0, 2, 4]
    assert len(pm) == 3 and pm.v.shape == (3, model.config.place_dim) and pm.w.dtype == np.float16
    np.testing.assert_allclose(np.linalg.norm(pm.v, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(pm.poses, ds.poses[[0, 2, 4]])
    assert pm.model["arch"] == "oreos-eq" and pm.model["weights_sha256"].startswith("state:")
    # clouds: voxel-downsampled, in the place's frame, centimetre precision
    c = pm.cloud(1)
    assert c.dtype == np.float32 and 100 < len(c) < len(ds.read_points(2))
    assert np.abs(c[:, :2]).max() < 80.0
    only = PlaceMap.build(ds, model, every_m=None, frames="1,3")
    assert only.frame_ids.tolist() == [1, 3]


def test_build_refuses_dataset_without_poses(street):
    _, ds = street

    class NoPoses(StreetDataset):
        pass

    bad = NoPoses(ds.world, n=2)
    bad.poses = None
    with pytest.raises(MapError, match="has no poses"):
        PlaceMap.build(bad, ProfileModel())


def test_build_with_the_users_sensor_records_it_and_the_models_own_input(street, tmp_path):
    """Issue 28: the user's sensor (16x900 here) is the map's; the model reads the scans through its own 64x900
    projection (before, the build refused any sensor but the model's). Saved and loaded, both are kept."""
    _, ds = street
    pm = PlaceMap.build(ds, ProfileModel(), sensor="vlp16", every_m=None)
    assert pm.sensor.name == "vlp16" and pm.input_sensor.name == "hdl64"
    ref = PlaceMap.build(ds, ProfileModel(), every_m=None)  # the model's own sensor: the same descriptors
    np.testing.assert_array_equal(pm.v, ref.v)
    # the fit record is of the map's sensor: the street's HDL-64E-like scans in a VLP-16 (+-15 deg)
    assert pm.info["median_outside_fov"] > ref.info["median_outside_fov"]
    back = PlaceMap.load(pm.save(tmp_path / "map"))
    assert (back.sensor, back.input_sensor) == (get_sensor("vlp16"), get_sensor("hdl64"))
    manifest = json.loads((tmp_path / "map" / "manifest.json").read_text())
    assert (manifest["sensor"]["name"], manifest["model_input"]["name"]) == ("vlp16", "hdl64")


def test_a_model_whose_own_projection_is_unknown_is_refused_with_one_line(street):
    from oreos.models.base import ModelConfig

    _, ds = street
    model = ProfileModel(ModelConfig(arch="oreos-eq", sensor="my-lidar", rows=32, cols=900, place_dim=128,
                                     orient_dim=1))
    with pytest.raises(SensorError, match="reads 32x900 range images of its sensor 'my-lidar', which is no preset"):
        PlaceMap.build(ds, model, sensor="vlp16")


def test_build_frames_selecting_nothing_is_an_error(street):
    _, ds = street
    with pytest.raises(ConfigError, match="selects none of the 6 frames"):
        PlaceMap.build(ds, ProfileModel(), frames="500-600")


def test_build_record_hand_computed_and_the_local_builds_own(street):
    """The one build record (oreos.map.build.build_record) of the local and the Ray build."""
    from oreos.map.build import build_record

    class Seq:
        root = Path("/data/seq07")
        name = "seq07"

    fits = [(0.50, 0.00, 0.90), (0.70, 0.10, 0.80), (0.60, 0.20, 1.00)]
    rec = build_record(Seq(), frames=np.array([3, 5]), every_m=2.0, cloud_max_range_m=60.0, fits=fits, places=3,
                       elapsed_s=1.5)
    assert rec["dataset"] == "/data/seq07" and rec["dataset_name"] == "seq07"
    assert rec["frames"] == [3, 5] and all(type(f) is int for f in rec["frames"])  # JSON-able, not numpy ints
    assert rec["every_m"] == 2.0 and rec["cloud_max_range_m"] == 60.0
    assert (rec["median_image_fill"], rec["median_outside_fov"], rec["median_row_share"]) == (0.6, 0.1, 0.9)
    assert rec["build_s"] == 1.5 and rec["scans_per_s"] == 2.0
    assert build_record(Seq(), frames="0-9", every_m=None, cloud_max_range_m=60.0, fits=fits, places=3,
                        elapsed_s=0.0)["scans_per_s"] is None
    assert build_record(Seq(), frames="0-9", every_m=None, cloud_max_range_m=60.0, fits=fits, places=3,
                        elapsed_s=0.0)["frames"] == "0-9"
    _, ds = street
    pm = PlaceMap.build(ds, ProfileModel(), every_m=None, frames="1,3")
    assert sorted(pm.info) == sorted(rec) == sorted([
        "dataset", "dataset_name", "world_frame", "frames", "every_m", "cloud_max_range_m", "median_image_fill",
        "median_outside_fov", "median_row_share", "build_s", "scans_per_s", "oreos_version", "created_utc"])
    assert pm.info["frames"] == "1,3" and pm.sessions[0]["added_utc"] == pm.info["created_utc"]


# ------------------------------------------------------------------ save / load
def test_round_trip_keeps_everything(tmp_path):
    pm = tiny_map()
    out = pm.save(tmp_path / "map")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["format"] == "oreos-place-map" and manifest["format_version"] == FORMAT_VERSION
    assert manifest["num_places"] == 5 and manifest["sensor"]["name"] == "hdl64"
    assert manifest["model"]["weights_sha256"] == "state:abc"
    assert all(len(a["sha256"]) == 64 for a in manifest["arrays"].values())
    back = PlaceMap.load(out)
    for name in ("poses", "frame_ids", "v", "w", "cloud_offsets", "cloud_cm"):
        a, b = getattr(pm, name), getattr(back, name)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert back.sensor == pm.sensor and back.model == pm.model and back.cloud_voxel_m == pm.cloud_voxel_m
    np.testing.assert_allclose(back.cloud(2), pm.cloud_cm[pm.cloud_offsets[2]:pm.cloud_offsets[3]] * CLOUD_SCALE_M,
                               rtol=1e-6)


def test_save_replaces_an_existing_map(tmp_path):
    tiny_map(5, seed=0).save(tmp_path / "map")
    tiny_map(7, seed=1).save(tmp_path / "map")
    assert len(PlaceMap.load(tmp_path / "map")) == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]  # no temp or old folders left


def test_exception_mid_write_leaves_old_map(tmp_path, monkeypatch):
    old = tiny_map(5)
    old.save(tmp_path / "map")
    from oreos.map.store import NpyWriter

    calls = {"n": 0}
    real_write = NpyWriter.write

    def failing_write(self, rows):  # the third array written fails
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full (simulated)")
        return real_write(self, rows)

    monkeypatch.setattr(NpyWriter, "write", failing_write)
    with pytest.raises(OSError, match="disk full"):
        tiny_map(9, seed=2).save(tmp_path / "map")
    monkeypatch.undo()
    back = PlaceMap.load(tmp_path / "map")
    assert len(back) == 5
    np.testing.assert_array_equal(back.v, old.v)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]


def test_process_killed_mid_write_leaves_old_map(tmp_path):
    """A real crash (os._exit while writing the third array): the old map stays whole and loadable."""
    tiny_map(5).save(tmp_path / "map")
    here = Path(__file__).resolve().parent
    script = textwrap.dedent(f"""
        import os
        from oreos.map.store import NpyWriter
        from test_mapping import tiny_map
        real = NpyWriter.write
        n = [0]
        def dying_write(self, rows):
            n[0] += 1
            if n[0] == 3:
                os._exit(9)
            return real(self, rows)
        NpyWriter.write = dying_write
        tiny_map(9, seed=3).save({str(tmp_path / "map")!r})
    """)
    env = {**os.environ, "PYTHONPATH": str(here)}  # so the child can import this test module
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 9, proc.stderr
    back = PlaceMap.load(tmp_path / "map")
    assert len(back) == 5


def test_checksum_failure_names_the_file(tmp_path):
    out = tiny_map().save(tmp_path / "map")
    data = bytearray((out / "v.npy").read_bytes())
    data[-1] ^= 0xFF
    (out / "v.npy").write_bytes(bytes(data))
    PlaceMap.load(out)  # the cheap check at load sees sizes, not contents
    with pytest.raises(MapError, match=r"v\.npy: checksum mismatch"):
        PlaceMap.load(out, verify=True)


def test_unreadable_maps_give_clear_errors(tmp_path):
    with pytest.raises(MapError, match="no such map folder"):
        PlaceMap.load(tmp_path / "nothing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(MapError, match="a map is a folder"):
        PlaceMap.load(tmp_path / "file")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MapError, match="no manifest.json inside"):
        PlaceMap.load(tmp_path / "empty")
    out = tiny_map().save(tmp_path / "map")
    (out / "manifest.json").write_text("{not json")
    with pytest.raises(MapError, match="not valid JSON"):
        PlaceMap.load(out)
    out = tiny_map().save(tmp_path / "map2")
    (out / "cloud_cm.npy").unlink()
    with pytest.raises(MapError, match="cloud_cm.npy: missing"):
        PlaceMap.load(out)


def test_other_format_version_is_refused(tmp_path):
    out = tiny_map().save(tmp_path / "map")
    m = json.loads((out / "manifest.json").read_text())
    m["format_version"] = FORMAT_VERSION + 1
    (out / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(MapError, match=f"map format version {FORMAT_VERSION + 1}.*rebuild the map"):
        PlaceMap.load(out)


def test_model_mismatch_is_refused(tmp_path, street):
    _, ds = street
    model = ProfileModel()
    out = PlaceMap.build(ds, model, every_m=30.0).save(tmp_path / "map")
    PlaceMap.load(out, model)  # the same model: fine
    other = ProfileModel(bins=8)  # other "weights" (different buffers) of the same arch
    with pytest.raises(MapError, match="built with other weights"):
        PlaceMap.load(out, other)
    assert model_identity(model) != model_identity(other)


def test_a_map_built_before_the_model_input_was_recorded_still_loads_and_localizes(street, tmp_path):
    """Old maps recorded the model's sensor as the map's and no model input: it is the map's sensor."""
    from oreos.localization.localizer import Localizer
    from oreos.map.manifest import with_digest

    _, ds = street
    model = ProfileModel()
    pm = PlaceMap.build(ds, model, every_m=None)
    pm.save(tmp_path / "map")
    path = tmp_path / "map" / "manifest.json"
    manifest = json.loads(path.read_text())
    assert manifest["model_input"]["name"] == manifest["sensor"]["name"] == "hdl64"
    del manifest["model_input"]
    path.write_text(json.dumps(with_digest({k: v for k, v in manifest.items() if k != "manifest_sha256"})))
    old = PlaceMap.load(tmp_path / "map")
    assert old.model_input is None and old.input_sensor == old.sensor == get_sensor("hdl64")
    res = Localizer(old, model).localize(ds.read_points(2))
    assert res.success and res.candidate == 2
