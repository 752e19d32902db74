"""Every baseline behind the one Method interface; each recovers a known rotation of a synthetic scan."""

from __future__ import annotations

import builtins

import numpy as np
import pytest
import torch

from eval_world import box_world, scan_at
from oreos.baselines.base import StageTimer, top_k_euclidean
from oreos.baselines.deep import DeepMethod
from oreos.baselines.factory import make_method, parse_methods, parse_weights
from oreos.baselines.scancontext import ScanContextConfig, ScanContextMethod, scan_context, shift_distances
from oreos.errors import ConfigError, WeightsError
from oreos.geometry import rotate_points_yaw, se2_to_matrix
from oreos.models.base import ModelConfig
from oreos.models.locnet import LocNet, ring_histograms
from oreos.models.registry import build_model
from oreos.sensors.projection import normalize_range, project


@pytest.fixture(scope="module")
def scan() -> np.ndarray:
    return scan_at(box_world(3), se2_to_matrix(1.0, -2.0, 0.0))


def _rotated(points: np.ndarray, delta_deg: float) -> np.ndarray:
    """A query whose yaw in the map scan's frame is ``delta_deg`` (``p_map = Rz(delta) p_query``)."""
    return rotate_points_yaw(points, -delta_deg)


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("delta", [0.0, 42.0, 90.0, -135.0, 177.0])
def test_scancontext_recovers_known_rotation(scan, delta):
    m = ScanContextMethod()
    m.build_map([m.describe(scan)], lambda i: scan)
    q = m.describe(_rotated(scan, delta))
    ret = m.retrieve(q, 1)
    assert ret.indices.tolist() == [0]
    assert _angle_diff(m.estimate_yaw(q, 0), delta) < 3.0  # one sector is 6 deg
    assert m.estimate_pose(q, 0).shape == (4, 4)


def test_scancontext_grid_and_shift_by_hand():
    cfg = ScanContextConfig(rings=2, sectors=4, max_radius_m=10.0, height_offset_m=0.0)
    pts = np.array([[1.0, 0.1, 3.0], [1.0, 0.2, 1.0], [-6.0, 0.1, 2.0], [0.1, -7.0, 5.0], [20.0, 0.0, 9.0]])
    sc = scan_context(pts, cfg)
    # ring 0 (< 5 m), sector 0 (0..90 deg): max(3, 1); ring 1 sector 1 (90..180): 2; ring 1 sector 3: 5; 20 m dropped
    np.testing.assert_allclose(sc, [[3.0, 0, 0, 0], [0, 2.0, 0, 5.0]])
    d = shift_distances(sc, np.roll(sc, 1, axis=1))[0]
    assert np.argmin(d) == 1 and d[1] == pytest.approx(0.0)


def test_scancontext_ring_key_retrieval_ranks_the_true_place_first():
    world = box_world(5)
    places = [scan_at(world, se2_to_matrix(x, 0.0, 0.0)) for x in (-30.0, 0.0, 30.0)]
    m = ScanContextMethod()
    m.build_map([m.describe(p) for p in places], lambda i: places[i])
    q = m.describe(_rotated(scan_at(world, se2_to_matrix(0.4, 0.3, 0.0)), 60.0))
    ret = m.retrieve(q, 3)
    assert ret.indices[0] == 1
    assert np.all(np.diff(ret.distances) >= 0)


def test_locnet_histograms_are_invariant_to_yaw(scan):
    cfg = ModelConfig(arch="locnet", extra={"bins": 80})
    model = build_model(cfg).eval()
    assert isinstance(model, LocNet) and model.has_yaw is False
    img = normalize_range(project(scan, "hdl64"), 80.0)
    x = torch.from_numpy(img)[None, None]
    x_roll = torch.roll(x, 137, dims=-1)
    h = ring_histograms(x, 80)
    assert h.shape == (1, 1, 64, 80)
    torch.testing.assert_close(h, ring_histograms(x_roll, 80))
    rows = (x[0, 0] > 0).sum(dim=1) > 0
    torch.testing.assert_close(h[0, 0].sum(dim=1)[rows], torch.ones(int(rows.sum())))
    with torch.inference_mode():
        v, w = model(torch.cat([x, x_roll]))
    assert v.shape == (2, 64) and w.shape == (2, 0)
    torch.testing.assert_close(v[0], v[1])
    torch.testing.assert_close(v.norm(dim=1), torch.ones(2))
    # a point cloud rotated by whole columns (0.4 deg each) gives the same descriptor through the method
    method = DeepMethod("locnet", model)
    d0, d1 = method.describe(scan), method.describe(rotate_points_yaw(scan, 36.0))
    np.testing.assert_allclose(d0.v, d1.v, atol=0.05)
    method.build_map([d0], lambda i: scan)
    assert method.estimate_yaw(d1, 0) is None and method.estimate_pose(d1, 0) is None
    assert method.retrieve(d1, 1).indices.tolist() == [0]
    assert {"preprocessing", "cnn", "nn_search"} <= set(method.timer.medians_ms())


def test_locnet_trains_with_contrastive_gradient():
    model = build_model(ModelConfig(arch="locnet", rows=16, cols=64, extra={"bins": 16, "width": 4, "hidden": 8}))
    x = torch.rand(4, 1, 16, 64)
    v, w = model(x)
    loss = (v[0] - v[1]).pow(2).sum() + model.yaw_loss(w, w, torch.zeros(4))
    loss.backward()
    assert all(p.grad is not None for p in model.parameters())


def test_oreos_eq_behind_the_interface_recovers_a_known_rotation(scan):
    model = build_model(ModelConfig(arch="oreos-eq")).eval()
    method = DeepMethod("oreos-eq", model)
    assert method.has_yaw
    method.build_map([method.describe(scan)], lambda i: scan)
    for delta in (20.0, -100.0, 160.0):  # whole columns of 0.4 deg
        q = method.describe(_rotated(scan, delta))
        assert _angle_diff(method.estimate_yaw(q, 0), delta) < 1.0


def test_fpfh_ransac_recovers_a_known_rotation(scan):
    pytest.importorskip("open3d", reason="open3d-cpu (the 'baselines' extra) is not installed")
    from oreos.baselines.fpfh import FpfhConfig, FpfhRansacMethod

    m = FpfhRansacMethod(ScanContextMethod(), FpfhConfig(max_iterations=20_000))
    m.build_map([m.describe_map(scan)], lambda i: scan)
    q = m.describe(_rotated(scan, 75.0))
    assert m.retrieve(q, 1).indices.tolist() == [0]
    assert _angle_diff(m.estimate_yaw(q, 0), 75.0) < 3.0
    T = m.estimate_pose(q, 0)
    assert np.hypot(T[0, 3], T[1, 3]) < 0.5
    assert {"feature_extraction", "ransac"} <= set(m.timer.medians_ms())
    # the row of the table adds the place method's own stage medians (not a median of mixed samples)
    t = m.timings_ms()
    sc_fe = m.place_method.timer.medians_ms()["feature_extraction"]
    assert t["feature_extraction"] == pytest.approx(sc_fe + m.timer.medians_ms()["feature_extraction"])
    assert "nn_search" in t


def test_fpfh_without_open3d_is_a_clear_error(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "open3d" or name.startswith("open3d."):
            raise ImportError("No module named 'open3d'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ConfigError, match=r"needs Open3D.*pip install '\.\[baselines\]'"):
        make_method("fpfh", fpfh_place="scancontext")


def test_method_names_and_weights_are_checked(monkeypatch):
    monkeypatch.setattr("oreos.baselines.factory.is_shipped", lambda name: name not in ("locnet", "locnet++"))
    assert parse_methods("oreos, scancontext") == ["oreos", "scancontext"]
    with pytest.raises(ConfigError, match="unknown method.*pointnet"):
        parse_methods("oreos,pointnet")
    with pytest.raises(ConfigError, match="twice"):
        parse_methods("oreos,oreos")
    with pytest.raises(ConfigError, match="METHOD=PATH"):
        parse_weights(["locnet"])
    with pytest.raises(WeightsError, match="--weights locnet\\+\\+=PATH"):
        make_method("locnet++")  # a checkout without the baselines' weights
    with pytest.raises(WeightsError, match="not found"):
        make_method("locnet", weights=parse_weights(["locnet=/nonexistent/x.safetensors"]))


def test_top_k_and_timer():
    db = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    r = top_k_euclidean(np.array([0.9, 0.0]), db, 2)
    assert r.indices.tolist() == [1, 0]
    np.testing.assert_allclose(r.distances, [0.1, 0.9])
    t = StageTimer()
    t.add("icp", 3.0)
    t.add("icp", 5.0)
    t.add("icp", 4.0)
    assert t.medians_ms() == {"icp": 4.0}
    with pytest.raises(ConfigError, match="unknown timing stage"):
        with t("bogus"):
            pass


def test_deep_methods_share_one_projection_but_each_is_charged(scan):
    a = DeepMethod("locnet", build_model(ModelConfig(arch="locnet")))
    b = DeepMethod("locnet++", build_model(ModelConfig(arch="locnet")))
    a.describe(scan)
    b.describe(scan)
    ta, tb = a.timer.samples_ms["preprocessing"], b.timer.samples_ms["preprocessing"]
    assert len(ta) == len(tb) == 1 and ta[0] == tb[0] > 0
    other = scan.copy()  # another array object is projected again
    d1 = b.describe(other)
    d0 = a.describe(scan)
    np.testing.assert_array_equal(d0.v, a.describe(scan).v)
    assert d1.v.shape == d0.v.shape
