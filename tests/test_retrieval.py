"""Aligned re-ranking of candidates by the equivariant orientation descriptor, and its training loss."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from conftest import synthetic_scan
from oreos.models.base import ModelConfig
from oreos.models.oreos_eq import OreosEq, normalize_orientation
from oreos.models.registry import build_model
from oreos.sensors.projection import normalize_range, project
from oreos.localization.retrieval import aligned_similarity, can_rerank, rerank
from oreos.training.losses import aligned_triplet_loss


@pytest.fixture(scope="module")
def eq() -> OreosEq:
    torch.manual_seed(0)
    return OreosEq(ModelConfig(arch="oreos-eq", place_dim=16, orient_dim=4,
                               extra={"trunk_channels": [4, 8], "trunk_col_dilations": [1, 2],
                                      "orient_hidden": 8, "place_hidden": 16})).eval()


def w_of(model: OreosEq, seed: int, roll: int = 0) -> np.ndarray:
    img = normalize_range(project(synthetic_scan(40000, seed=seed), "hdl64"), 80.0)
    x = torch.from_numpy(np.roll(img, roll, axis=1).copy())[None, None]
    with torch.inference_mode():
        return model(x)[1][0].numpy()


def test_rerank_puts_the_rolled_copy_first_and_reads_its_yaw(eq):
    w_map = np.stack([w_of(eq, s) for s in range(5)]).astype(np.float16)
    query = w_of(eq, 3, roll=100)  # place 3 seen at another heading
    out = rerank(eq, query, np.array([0, 1, 2, 3, 4]), w_map)
    assert out.indices[0] == 3
    assert out.similarity[0] == pytest.approx(1.0, abs=2e-3)  # float16 storage
    assert np.all(np.diff(out.similarity) <= 0)  # best first
    # a roll by +100 columns turns the scan by -40 deg: the query's pose is +40 deg in the place's frame,
    # as the model's own yaw estimate says (oreos.sensors.projection's convention)
    assert out.delta_deg[0] == pytest.approx(40.0, abs=0.41)
    est, _conf = eq.estimate_yaw(torch.from_numpy(query), torch.from_numpy(w_map[3].astype(np.float32)))
    assert out.delta_deg[0] == pytest.approx(float(est[0]), abs=0.41)
    assert out.distances[0] == pytest.approx(1.0 - out.similarity[0])


def test_rerank_only_orders_the_candidates_it_is_given(eq):
    w_map = np.stack([w_of(eq, s) for s in range(4)]).astype(np.float16)
    out = rerank(eq, w_of(eq, 0), np.array([2, 1]), w_map)
    assert sorted(out.indices.tolist()) == [1, 2]
    sim, _ = aligned_similarity(eq, w_of(eq, 0), w_map[[1, 2]].astype(np.float32))
    # the map's float16 w is used as stored (the model's normalised output): within float16 rounding
    assert sorted(sim.tolist(), reverse=True) == pytest.approx(out.similarity.tolist(), rel=2e-3)
    again = rerank(eq, w_of(eq, 0), np.array([2, 1]), w_map, places_normalized=False)
    assert again.similarity.tolist() == pytest.approx(sorted(sim.tolist(), reverse=True), rel=1e-6)


def test_can_rerank_only_equivariant_models(eq):
    assert can_rerank(eq)
    assert not can_rerank(build_model(ModelConfig(arch="oreos")))


def test_aligned_loss_hand_cases_and_margin(eq):
    base = normalize_orientation(torch.randn(1, 4, 900, generator=torch.Generator().manual_seed(0)))
    rolled = torch.roll(base, 37, dims=-1)  # the same place at another heading: peak similarity 1
    other = normalize_orientation(torch.randn(1, 4, 900, generator=torch.Generator().manual_seed(1)))
    s_n = float(eq.correlation(base, other).amax())
    assert s_n < 0.3
    # satisfied: 1 - s_n > margin -> no loss
    assert aligned_triplet_loss(eq, base, rolled, other, 0.2).item() == 0.0
    # negative as similar as the positive: the loss is exactly the margin (fails if the margin is ignored)
    assert aligned_triplet_loss(eq, base, rolled, rolled, 0.2).item() == pytest.approx(0.2, abs=1e-5)
    # a wrong order costs s_n - s_p + m
    want = max(0.0, 1.0 - s_n + 0.2)
    assert aligned_triplet_loss(eq, base, other, rolled, 0.2).item() == pytest.approx(want, abs=1e-5)


def test_aligned_loss_has_gradients(eq):
    eq = copy.deepcopy(eq).train()  # train mode moves the batch-norm statistics: keep the shared model as it is
    x = torch.from_numpy(np.stack([normalize_range(project(synthetic_scan(20000, seed=s), "hdl64"), 80.0)
                                   for s in range(6)]))[:, None]
    _v, w = eq(x)
    loss = aligned_triplet_loss(eq, w[:2], w[2:4], w[4:], 1.5)
    loss.backward()
    grads = [p.grad for p in eq.orient_out.parameters()]
    assert loss.item() > 0 and all(g is not None and g.abs().sum() > 0 for g in grads)


def test_oreos_eq_place_descriptor_is_normalised(eq):
    x = torch.from_numpy(normalize_range(project(synthetic_scan(20000, seed=9), "hdl64"), 80.0))[None, None]
    with torch.inference_mode():
        v, _w = eq(x)
    assert torch.allclose(v.norm(dim=1), torch.ones(1), atol=1e-5)


def test_localizer_verifies_the_reranked_candidates(eq):
    from localize_helpers import StreetDataset, scan_at, street_world

    from oreos.localization.localizer import Localizer, LocalizerConfig
    from oreos.map.place_map import PlaceMap, describe_images, scan_to_input
    from oreos.sensors import get_sensor

    world = street_world()
    pm = PlaceMap.build(StreetDataset(world, n=8), eq, every_m=None)
    scan = scan_at(world, 47.0, 0.5, 30.0)
    _, w = describe_images(eq, scan_to_input(scan, get_sensor("hdl64"), 80.0)[None])
    # this untrained model's places lie within float32 noise of each other in v (the index's
    # |q|^2 - 2 q.v + |v|^2 of unit descriptors is about 1e-7 off; their squared distances are 2-4e-7), so
    # which of them the v search puts first differs between CPUs: the plain order is only checked to be
    # the search's own, and the re-ranking runs over every place, whatever their order by v
    plain = Localizer(pm, eq, LocalizerConfig(k=3, rerank=1)).localize(scan)
    dist = [c.descriptor_distance for c in plain.candidates]
    assert len({c.index for c in plain.candidates}) == 3 and dist == sorted(dist)
    want = rerank(eq, w[0], np.arange(len(pm)), pm.w).indices[:3]
    ranked = Localizer(pm, eq, LocalizerConfig(k=3, rerank=len(pm))).localize(scan)
    assert [c.index for c in ranked.candidates] == want.tolist()
    # the yaw read from the re-ranking's correlation curves is the model's own estimate of each pair
    w_m = torch.from_numpy(pm.w[want].astype(np.float32))
    est, conf = eq.estimate_yaw(torch.from_numpy(w).expand(3, *w.shape[1:]), w_m)
    assert [c.yaw_delta_deg for c in ranked.candidates] == pytest.approx(est.double().tolist(), abs=1e-4)
    assert [c.yaw_confidence for c in ranked.candidates] == pytest.approx(conf.double().tolist(), abs=1e-5)
