"""The covariances a map stores for ICP (layout 4, issue 25): a normal a cloud point, handed back to small_gicp.

- hand-computed covariances of stored normals, and normals of covariances;
- stored covariances equal small_gicp's estimated ones within 1e-4, a cloud made with them holds exactly them,
  and a VGICP target made with them aligns as the estimated one;
- the stored data is what the localizer uses: wrong normals in a map give a target with their covariances;
- build, save, load and map operations keep them with their clouds; a map made before them (layout 3) still
  loads and localizes as before, and ``oreos map index`` adds them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, street_world

from oreos.geometry import rot_z
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.map.manifest import MANIFEST, MAP_LAYOUT, with_digest
from oreos.map.normals import NORMALS_ARRAY, NORMALS_NEIGHBORS, cloud_normals, decode_cloud
from oreos.map.ops import merge_maps, reindex
from oreos.map.place_map import PlaceMap
from oreos.registration import RegistrationConfig, downsample, prepare_source, prepare_target, register
from oreos.registration.covariances import (
    NORMAL_SCALE,
    cloud_with_covariances,
    covariances_from_normals,
    estimated_covariances,
    normals_of_covariances,
    stored_normals,
)


@pytest.fixture(scope="module")
def street_map():
    return PlaceMap.build(StreetDataset(street_world(), n=4, step_m=12.0), ProfileModel(), every_m=None)


@pytest.fixture(scope="module")
def place_cloud() -> np.ndarray:
    """A stored cloud as a query's ICP reads it (float64 of the centimetre cloud)."""
    pts = downsample(StreetDataset(street_world(), n=2).read_points(0), 0.75)
    return decode_cloud(np.round(pts / 0.01).astype(np.int16)).astype(np.float64)


# ------------------------------------------------------------------ the numbers
def test_covariances_of_hand_made_normals():
    covs = covariances_from_normals(np.array([[0, 0, NORMAL_SCALE], [0, 0, 0], [0, -NORMAL_SCALE, 0]], np.int16))
    np.testing.assert_allclose(covs[0], np.diag([1.0, 1.0, 1e-3, 0.0]), atol=1e-15)  # a floor: flat in z
    np.testing.assert_array_equal(covs[1], np.eye(4))  # too few neighbours: small_gicp's identity
    np.testing.assert_allclose(covs[2], np.diag([1.0, 1e-3, 1.0, 0.0]), atol=1e-15)  # the sign does not matter
    # a wall facing (0.6, 0.8, 0): I - 0.999 n n^T, and its normal 0.6 * 32767 = 19660.2, 0.8 * 32767 = 26213.6
    n = np.array([0.6, 0.8, 0.0])
    cov = np.zeros((1, 4, 4))
    cov[0, :3, :3] = np.eye(3) - 0.999 * np.outer(n, n)
    assert normals_of_covariances(cov).tolist() in ([[19660, 26214, 0]], [[-19660, -26214, 0]])
    assert normals_of_covariances(np.eye(4)[None]).tolist() == [[0, 0, 0]]
    np.testing.assert_allclose(covariances_from_normals(normals_of_covariances(cov))[0], cov[0], atol=1e-4)


def test_stored_covariances_equal_small_gicps_estimates(place_cloud):
    est = estimated_covariances(place_cloud, NORMALS_NEIGHBORS)
    rec = covariances_from_normals(stored_normals(place_cloud, NORMALS_NEIGHBORS))
    assert len(place_cloud) > 500 and np.abs(rec - est).max() < 1e-4
    assert np.abs(est[:, :3, :3] - np.eye(3)).max() > 0.9  # not identities: planes, which the normals describe
    few = place_cloud[:5]
    np.testing.assert_array_equal(covariances_from_normals(stored_normals(few, NORMALS_NEIGHBORS)), np.tile(np.eye(4), (5, 1, 1)))


def test_a_cloud_holds_exactly_the_covariances_given(place_cloud):
    covs = covariances_from_normals(stored_normals(place_cloud, NORMALS_NEIGHBORS))
    cloud = cloud_with_covariances(place_cloud, covs)
    assert cloud is not None, "small_gicp's cloud layout was not recognised: map places would estimate covariances"
    np.testing.assert_array_equal(np.asarray(cloud.covs()), covs)
    np.testing.assert_array_equal(cloud.points()[:, :3], place_cloud)
    assert cloud_with_covariances(place_cloud, covs[:-1]) is None  # one a point, or none


def test_a_target_made_with_stored_covariances_aligns_as_the_estimated_one(place_cloud):
    cfg = RegistrationConfig()
    normals = stored_normals(place_cloud, cfg.num_neighbors)
    est = prepare_target(place_cloud, cfg, downsampled=True)
    stored = prepare_target(place_cloud, cfg, downsampled=True, normals=normals)
    np.testing.assert_array_equal(np.asarray(stored.voxelmap.voxel_points()), np.asarray(est.voxelmap.voxel_points()))
    np.testing.assert_allclose(np.asarray(stored.voxelmap.voxel_covs()), np.asarray(est.voxelmap.voxel_covs()), atol=1e-4)
    source = prepare_source(StreetDataset(street_world(), n=2).read_points(0), cfg)
    a, b = (register(t, source, rot_z(3.0), cfg) for t in (est, stored))
    np.testing.assert_allclose(b.T_target_source, a.T_target_source, atol=1e-4)
    assert a.fitness > 0.8 and b.fitness == pytest.approx(a.fitness, abs=2e-3)
    # wrong normals (every point a floor) make another voxel map: the stored data is what is used
    floors = np.tile(np.array([[0, 0, NORMAL_SCALE]], np.int16), (len(place_cloud), 1))
    wrong = prepare_target(place_cloud, cfg, downsampled=True, normals=floors)
    np.testing.assert_allclose(np.asarray(wrong.voxelmap.voxel_covs())[:, 10], 1e-3, atol=1e-12)  # cov[2, 2]
    # other num_neighbors or a cloud of other length: estimated
    assert prepare_target(place_cloud[:-1], cfg, downsampled=True, normals=floors).voxelmap is not None


# ------------------------------------------------------------------ the map
def test_save_and_load_keep_the_normals_with_their_clouds(street_map, tmp_path):
    out = street_map.save(tmp_path / "map")
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["layout"] == MAP_LAYOUT == 4 and manifest["cloud"]["normals_neighbors"] == NORMALS_NEIGHBORS
    assert manifest["arrays"][NORMALS_ARRAY]["dtype"] == "int16"
    loaded = PlaceMap.load(out, verify=True)
    assert tuple(loaded.cloud_normals.shape) == tuple(loaded.cloud_cm.shape)
    for i in range(len(loaded)):
        a, b = (int(x) for x in loaded.cloud_offsets[i:i + 2])
        np.testing.assert_array_equal(loaded.normals(i, NORMALS_NEIGHBORS), cloud_normals(loaded.cloud_cm[a:b]))
    assert loaded.normals(0, NORMALS_NEIGHBORS + 2) is None  # made with other neighbours: not these
    assert (out / f"{NORMALS_ARRAY}.npy").stat().st_size - 128 == 6 * len(loaded.cloud_cm)  # 6 bytes a point
    again = PlaceMap.load(loaded.save(tmp_path / "again"), verify=True)  # a loaded map saved: copied
    np.testing.assert_array_equal(np.asarray(again.cloud_normals), np.asarray(loaded.cloud_normals))


def _as_layout_3(map_dir: Path) -> None:
    """Turn a saved map into one written before the normals: no cloud_normals, layout 3."""
    manifest = json.loads((map_dir / MANIFEST).read_text())
    del manifest["arrays"][NORMALS_ARRAY]
    del manifest["cloud"]["normals_neighbors"]
    manifest["layout"] = 3
    (map_dir / f"{NORMALS_ARRAY}.npy").unlink()
    (map_dir / MANIFEST).write_text(json.dumps(with_digest(manifest), indent=2, sort_keys=True) + "\n")


def test_an_older_map_loads_localizes_as_before_and_map_index_adds_the_normals(street_map, tmp_path):
    new, old = street_map.save(tmp_path / "new"), street_map.save(tmp_path / "old")
    _as_layout_3(old)
    pm_old, pm_new = PlaceMap.load(old, verify=True), PlaceMap.load(new)
    assert pm_old.cloud_normals is None and pm_old.normals(0, NORMALS_NEIGHBORS) is None
    cfg = LocalizerConfig(k=2)
    loc_old, loc_new = Localizer(pm_old, ProfileModel(), cfg), Localizer(pm_new, ProfileModel(), cfg)
    scan = StreetDataset(street_world(), n=4, step_m=12.0).read_points(2)
    a, b = loc_old.localize(scan), loc_new.localize(scan)
    assert a.success and b.success and a.candidate == b.candidate and a.icp_tries == b.icp_tries
    assert b.fitness == pytest.approx(a.fitness, abs=2e-3)
    np.testing.assert_allclose(b.T_world_scan, a.T_world_scan, atol=1e-3)
    # the old map's target is the estimated one, the new map's the stored one
    est = np.asarray(loc_old._target(a.candidate).voxelmap.voxel_covs())
    stored = np.asarray(loc_new._target(a.candidate).voxelmap.voxel_covs())
    assert 0 < np.abs(stored - est).max() < 1e-4
    reindex(old)
    assert json.loads((old / MANIFEST).read_text())["layout"] == MAP_LAYOUT
    np.testing.assert_array_equal(np.asarray(PlaceMap.load(old, verify=True).cloud_normals),
                                  np.asarray(pm_new.cloud_normals))


def test_the_localizer_uses_the_maps_normals(street_map, tmp_path):
    out = street_map.save(tmp_path / "map")
    pm = PlaceMap.load(out)
    floors = np.zeros(pm.cloud_normals.shape, np.int16)
    floors[:, 2] = NORMAL_SCALE
    pm.cloud_normals = floors  # a map whose normals say every point lies on a floor
    covs = np.asarray(Localizer(pm, ProfileModel(), LocalizerConfig())._target(1).voxelmap.voxel_covs())
    np.testing.assert_allclose(covs[:, 10], 1e-3, atol=1e-12)
    np.testing.assert_allclose(covs[:, 0], 1.0, atol=1e-12)


def test_a_merge_keeps_the_normals_and_computes_those_of_an_older_part(street_map, tmp_path):
    a = street_map.save(tmp_path / "a")
    other = PlaceMap.build(StreetDataset(street_world(seed=1), n=3, step_m=12.0), ProfileModel(), every_m=None)
    b = other.save(tmp_path / "b")
    _as_layout_3(b)
    merged = PlaceMap.load(merge_maps(a, b, tmp_path / "ab"), verify=True)
    assert merged.normals_neighbors == NORMALS_NEIGHBORS
    for i in range(len(merged)):
        lo, hi = (int(x) for x in merged.cloud_offsets[i:i + 2])
        np.testing.assert_array_equal(merged.normals(i, NORMALS_NEIGHBORS), cloud_normals(merged.cloud_cm[lo:hi]))
