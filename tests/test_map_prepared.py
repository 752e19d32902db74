"""What a map holds so that a query need not compute it (issue 25): w's spectra, a cheaper target, a cheaper check.

- the spectra of ``w`` a map of layout 3 stores (``w_rfft``), written at build, kept by ``oreos map`` operations,
  added to an older map by ``oreos map index``, and the re-ranking from them (the same order as from ``w``);
- a VGICP target prepared with one kd-tree aligns as one prepared the former way, with two;
- the ambiguity check's extra try spent only on a candidate that looks like the accepted one: a place mapped
  twice is still refused.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import small_gicp
import torch
from localize_helpers import ProfileModel, StreetDataset, street_world
from test_localize_ambiguity import StreetWithTwin

from oreos.errors import ConfigError, MapError
from oreos.geometry import rot_z, rotate_points_yaw, yaw_deg_of
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.localization.rerank_stored import rerank_spectra
from oreos.localization.retrieval import rerank
from oreos.map.manifest import MANIFEST, MAP_LAYOUT, with_digest
from oreos.map.ops import add_session, merge_maps, reindex, remove_session
from oreos.map.place_map import PlaceMap
from oreos.map.spectra import has_azimuth, spectra_shape, w_spectra
from oreos.models import inference
from oreos.models.base import ModelConfig
from oreos.models.circular import normalize_orientation
from oreos.models.registry import build_model
from oreos.registration import RegistrationConfig, downsample, prepare_source, prepare_target, register
from oreos.registration.icp import PreparedTarget
from oreos.registration.points import _finite_xyz


@pytest.fixture(scope="module")
def tiny_eq():
    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", place_dim=32, orient_dim=8,
                      extra={"trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 32, "orient_hidden": 8})
    return build_model(cfg).eval()


@pytest.fixture(scope="module")
def street_map(tiny_eq):
    return PlaceMap.build(StreetDataset(street_world(), n=5, step_m=12.0), tiny_eq, every_m=None)


def _spectra_match_w(pm: PlaceMap) -> None:
    w = np.asarray(pm.w)
    assert pm.w_rfft is not None and tuple(pm.w_rfft.shape) == spectra_shape(w.shape)
    np.testing.assert_array_equal(np.asarray(pm.w_rfft), w_spectra(w))


# ------------------------------------------------------------------ the spectra
def test_the_spectra_of_a_pure_cosine_are_one_bin_of_half_its_length():
    cols = 900
    n = np.arange(cols)
    w = np.zeros((2, 3, cols), np.float16)
    w[0, 1] = np.cos(2 * np.pi * 3 * n / cols)  # 3 periods over azimuth
    w[1, 2] = 0.5
    spec = w_spectra(w)
    assert spec.dtype == np.complex64 and spec.shape == (2, 3, cols // 2 + 1) == spectra_shape(w.shape)
    assert spec[0, 1, 3] == pytest.approx(cols / 2, rel=1e-3)  # float16 cosine
    spec[0, 1, 3] = 0
    assert np.abs(spec[0]).max() < 0.5
    assert spec[1, 2, 0] == pytest.approx(0.5 * cols) and np.abs(spec[1, 2, 1:]).max() < 1e-3
    assert has_azimuth((5, 8, 900)) and not has_azimuth((5, 64)) and not has_azimuth((5, 0))


def test_build_save_and_load_keep_the_spectra(street_map, tmp_path):
    _spectra_match_w(street_map)
    out = street_map.save(tmp_path / "map")
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["layout"] == MAP_LAYOUT == 4
    assert manifest["arrays"]["w_rfft"]["dtype"] == "complex64"
    loaded = PlaceMap.load(out, verify=True)
    _spectra_match_w(loaded)
    # per place on disk: C x (cols / 2 + 1) complex64
    assert (out / "w_rfft.npy").stat().st_size - 128 == len(loaded) * 8 * 451 * 8
    assert loaded.spectra_of(np.array([3, 1])).shape == (2, 8, 451)


def test_models_with_a_flat_w_store_no_spectra(tmp_path):
    model = ProfileModel()
    model.forward = lambda images, _f=model.forward: (_f(images)[0], _f(images)[1][:, 0])  # w: (B, cols), no axis
    pm = PlaceMap.build(StreetDataset(street_world(), n=3), model, every_m=None)
    assert pm.w_rfft is None
    loaded = PlaceMap.load(pm.save(tmp_path / "map"))
    assert loaded.w_rfft is None and "w_rfft" not in json.loads((tmp_path / "map" / MANIFEST).read_text())["arrays"]


def _as_layout_2(map_dir: Path) -> None:
    """Turn a saved map into one written before its spectra: no w_rfft, layout 2."""
    manifest = json.loads((map_dir / MANIFEST).read_text())
    del manifest["arrays"]["w_rfft"]
    manifest["layout"] = 2
    (map_dir / "w_rfft.npy").unlink()
    (map_dir / MANIFEST).write_text(json.dumps(with_digest(manifest), indent=2, sort_keys=True) + "\n")


def test_an_older_map_loads_reranks_the_same_and_map_index_adds_the_spectra(street_map, tiny_eq, tmp_path, caplog):
    new = street_map.save(tmp_path / "new")
    old = street_map.save(tmp_path / "old")
    _as_layout_2(old)
    pm_old = PlaceMap.load(old, verify=True)
    assert pm_old.w_rfft is None and pm_old.spectra_of(np.array([0])) is None
    with caplog.at_level(logging.INFO, logger="oreos.localization.localizer"):
        loc_old = Localizer(pm_old, tiny_eq, LocalizerConfig(k=3))
    assert f"oreos map index {old}" in caplog.text
    loc_new = Localizer(PlaceMap.load(new), tiny_eq, LocalizerConfig(k=3))
    scan = rotate_points_yaw(StreetDataset(street_world(), n=5, step_m=12.0).read_points(2), 75.0)
    a, b = loc_old.localize(scan), loc_new.localize(scan)
    assert [c.index for c in a.candidates] == [c.index for c in b.candidates]
    assert [c.descriptor_distance for c in a.candidates] == pytest.approx([c.descriptor_distance for c in b.candidates],
                                                                          abs=1e-6)
    assert a.success == b.success and a.icp_tries == b.icp_tries and a.fitness == b.fitness
    reindex(old)
    _spectra_match_w(PlaceMap.load(old, verify=True))
    assert json.loads((old / MANIFEST).read_text())["layout"] == MAP_LAYOUT


def test_map_ops_keep_the_spectra_with_their_scans(street_map, tiny_eq, tmp_path):
    a = street_map.save(tmp_path / "a")
    other = PlaceMap.build(StreetDataset(street_world(seed=1), n=3, step_m=12.0), tiny_eq, every_m=None)
    b = other.save(tmp_path / "b")
    _as_layout_2(b)  # a part without stored spectra: computed
    merged = PlaceMap.load(merge_maps(a, b, tmp_path / "ab"), verify=True)
    _spectra_match_w(merged)
    np.testing.assert_array_equal(np.asarray(merged.w_rfft)[5:], w_spectra(np.asarray(other.w)))
    add_session(a, other)
    grown = PlaceMap.load(a, verify=True)
    _spectra_match_w(grown)
    remove_session(a, 0)
    thinned = PlaceMap.load(a, verify=True)
    _spectra_match_w(thinned)
    np.testing.assert_array_equal(np.asarray(thinned.w_rfft), w_spectra(np.asarray(other.w)))


def test_spectra_of_the_wrong_shape_are_refused(street_map, tmp_path):
    out = street_map.save(tmp_path / "map")
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["arrays"]["w_rfft"]["shape"][-1] = 450
    (out / MANIFEST).write_text(json.dumps(with_digest(manifest)))
    with pytest.raises(MapError, match="w_rfft"):
        PlaceMap.load(out)


def test_reranking_from_stored_spectra_gives_the_same_order(tiny_eq):
    g = torch.Generator().manual_seed(3)
    base = torch.randn(1, 8, 900, generator=g)
    # 60 places, all noisy copies of one scene: their similarities lie close together (the hard case for order)
    w_map = normalize_orientation(base + 1.5 * torch.randn(60, 8, 900, generator=g)).numpy().astype(np.float16)
    for seed, roll in ((4, 0), (5, 123), (6, 777)):
        gq = torch.Generator().manual_seed(seed)
        wq = normalize_orientation(torch.roll(base, roll, -1) + 1.5 * torch.randn(1, 8, 900, generator=gq))[0].numpy()
        cand = np.random.default_rng(seed).permutation(60)[:50]
        ref = rerank(tiny_eq, wq, cand, w_map)
        got = rerank_spectra(tiny_eq, wq, cand, w_spectra(w_map)[cand])
        assert got.indices.tolist() == ref.indices.tolist()
        assert np.diff(ref.similarity).min() < 1e-3  # neighbours in the order closer than float16 spectra would keep
        np.testing.assert_allclose(got.similarity, ref.similarity, atol=1e-6)
        np.testing.assert_array_equal(got.delta_deg, ref.delta_deg)
        assert isinstance(got.correlation, np.ndarray)  # numpy, as from w: no torch in the query path
        np.testing.assert_allclose(got.correlation, ref.correlation, atol=1e-6)
        d_ref, c_ref = inference.yaw_from_correlation(tiny_eq, ref.correlation[:5])
        d_got, c_got = inference.yaw_from_correlation(tiny_eq, got.correlation[:5])
        np.testing.assert_allclose(d_got, d_ref, atol=1e-3)
        np.testing.assert_allclose(c_got, c_ref, atol=1e-4)


# ------------------------------------------------------------------ the target
def _prepared_with_two_trees(points: np.ndarray, cfg: RegistrationConfig) -> PreparedTarget:
    """A VGICP target prepared as oreos did before: a kd-tree over the cloud for the covariances, a second
    one over the bare points for the fitness."""
    xyz = _finite_xyz(points, np.inf)
    cloud = small_gicp.PointCloud(xyz)
    small_gicp.estimate_covariances(cloud, small_gicp.KdTree(cloud), num_neighbors=cfg.num_neighbors)
    voxelmap = small_gicp.GaussianVoxelMap(cfg.vgicp_voxel_m)
    voxelmap.insert(cloud)
    return PreparedTarget(points=xyz.astype(np.float32), method="vgicp", tree=small_gicp.KdTree(xyz),
                          voxelmap=voxelmap)


def _pairs(shared_data_dir: Path) -> list[tuple[np.ndarray, np.ndarray, float]]:
    world = street_world()
    ds = StreetDataset(world, n=3, step_m=1.5)
    pairs = [(ds.read_points(0), rotate_points_yaw(ds.read_points(1), 30.0), -30.0),
             (ds.read_points(1), rotate_points_yaw(ds.read_points(2), 60.0), -60.0)]
    seq = shared_data_dir / "kitti" / "sequences" / "08" / "velodyne"
    if (seq / "001500.bin").is_file():  # the real loop closure: 1500 at yaw -148.6 deg in 720's frame
        read = lambda f: np.fromfile(seq / f, np.float32).reshape(-1, 4)  # noqa: E731
        pairs.append((read("000720.bin"), read("001500.bin"), -148.0))
    return pairs


def test_a_target_prepared_with_one_tree_aligns_as_with_two():
    from conftest import shared_data_dir

    cfg = RegistrationConfig()
    pairs = _pairs(shared_data_dir())
    for target_scan, query, yaw in pairs:
        cloud = downsample(target_scan, cfg.map_voxel_m)  # what a map stores
        new, old = prepare_target(cloud, cfg, downsampled=True), _prepared_with_two_trees(cloud, cfg)
        np.testing.assert_array_equal(new.voxelmap.voxel_covs(), old.voxelmap.voxel_covs())
        np.testing.assert_array_equal(new.voxelmap.voxel_points(), old.voxelmap.voxel_points())
        source = prepare_source(query, cfg)
        a, b = register(new, source, rot_z(yaw), cfg), register(old, source, rot_z(yaw), cfg)
        assert np.linalg.norm(a.T_target_source[:3, 3] - b.T_target_source[:3, 3]) < 1e-4
        assert abs(yaw_deg_of(a.T_target_source) - yaw_deg_of(b.T_target_source)) < 1e-3
        assert a.fitness == b.fitness and a.iterations == b.iterations
        assert a.fitness > 0.5  # a real alignment, not two failures agreeing
    assert len(pairs) >= 2


# ------------------------------------------------------------------ the ambiguity check's extra try
def _twin_query() -> np.ndarray:
    return rotate_points_yaw(StreetWithTwin(street_world(), False).read_points(2), 40.0)


@pytest.fixture(scope="module")
def twin_maps():
    world, model = street_world(), ProfileModel()
    return {twin: PlaceMap.build(StreetWithTwin(world, twin), model, every_m=None) for twin in (False, True)}, model


def test_a_place_mapped_twice_is_still_refused(twin_maps):
    pms, model = twin_maps
    res = Localizer(pms[True], model, LocalizerConfig(k=3)).localize(_twin_query())
    assert not res.success and res.reason.startswith("ambiguous: place 2 fits 1.00, but place 6"), res.reason
    assert res.icp_tries == 2  # the twin's descriptor distance is the accepted place's: it is tried
    twin = next(c for c in res.candidates if c.index == 6)
    assert twin.descriptor_distance == pytest.approx(res.candidates[0].descriptor_distance, abs=1e-6)


def test_a_far_candidate_the_descriptors_tell_apart_is_not_tried(twin_maps):
    pms, model = twin_maps
    res = Localizer(pms[False], model, LocalizerConfig(k=3)).localize(_twin_query())
    assert res.success and res.icp_tries == 1, res.reason
    gaps = [c.descriptor_distance - res.candidates[0].descriptor_distance for c in res.candidates[1:]]
    assert min(gaps) > LocalizerConfig().rival_max_gap  # 0.15 and 0.16 here
    every = Localizer(pms[False], model, LocalizerConfig(k=3, rival_max_gap=math.inf)).localize(_twin_query())
    assert every.success and every.icp_tries == 2  # as before: the far candidate tried, and no rival found
    assert (every.x_m, every.y_m, every.yaw_deg) == (res.x_m, res.y_m, res.yaw_deg)
    with pytest.raises(ConfigError, match="rival_max_gap"):
        LocalizerConfig(rival_max_gap=-0.1)
