"""Vertical gap filling of range images (oreos.models.gaps) and its place in oreos-eq."""

from __future__ import annotations

import numpy as np
import torch

from oreos.evaluation.damage import remove_rings
from oreos.models.base import ModelConfig
from oreos.models.gaps import fill_vertical_gaps
from oreos.models.registry import build_model
from oreos.sensors.projection import normalize_range, project
from oreos.sensors import get_sensor


def column(values: list[float]) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float32).reshape(1, 1, -1, 1)


def test_hand_computed_columns() -> None:
    # one-row gap between agreeing returns: the mean; a two-row gap: linear interpolation
    assert torch.allclose(fill_vertical_gaps(column([0.5, 0.0, 0.52]), 2)[0, 0, :, 0],
                          torch.tensor([0.5, 0.51, 0.52]))
    out = fill_vertical_gaps(column([0.30, 0.0, 0.0, 0.33]), 2)[0, 0, :, 0]
    assert torch.allclose(out, torch.tensor([0.30, 0.31, 0.32, 0.33]))


def test_edges_long_gaps_and_borders_stay_empty() -> None:
    # a depth edge (0.2 vs 0.9), a three-row gap with max_gap 2, an empty top / bottom row
    assert torch.equal(fill_vertical_gaps(column([0.2, 0.0, 0.9]), 2), column([0.2, 0.0, 0.9]))
    long_gap = column([0.5, 0.0, 0.0, 0.0, 0.5])
    assert torch.equal(fill_vertical_gaps(long_gap, 2), long_gap)
    assert torch.equal(fill_vertical_gaps(long_gap, 0), long_gap)
    three = column([0.5, 0.0, 0.0, 0.0, 0.5])
    assert fill_vertical_gaps(three, 3)[0, 0, :, 0].tolist() == [0.5, 0.5, 0.5, 0.5, 0.5]
    border = column([0.0, 0.5, 0.0, 0.5, 0.0])
    assert fill_vertical_gaps(border, 2)[0, 0, :, 0].tolist() == [0.0, 0.5, 0.5, 0.5, 0.0]


def test_full_images_and_inputs_are_untouched() -> None:
    x = torch.rand(2, 1, 16, 40) * 0.01 + 0.5
    assert torch.equal(fill_vertical_gaps(x, 2), x)
    y = x.clone()
    y[:, :, 3] = 0.0
    before = y.clone()
    filled = fill_vertical_gaps(y, 2)
    assert torch.equal(y, before)  # the input is not modified
    assert bool((filled[:, :, 3] > 0).all())


def test_commutes_with_column_rolls() -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.rand(1, 1, 32, 60, generator=g)
    x[torch.rand(x.shape, generator=g) < 0.3] = 0.0
    for k in (1, 17, 59):
        assert torch.equal(fill_vertical_gaps(torch.roll(x, k, -1), 2), torch.roll(fill_vertical_gaps(x, 2), k, -1))


def test_half_the_rings_of_a_scan_come_back() -> None:
    """A synthetic HDL-64E scan of a cylinder wall at 20 m: without half its rings, filling restores most pixels."""
    sensor = get_sensor("hdl64")
    elev = np.radians(sensor.beam_elevations())
    az = np.radians(np.arange(0.0, 360.0, 0.4))
    e, a = np.meshgrid(elev, az, indexing="ij")
    r = 20.0 / np.cos(e)
    pts = np.stack([r * np.cos(e) * np.cos(a), r * np.cos(e) * np.sin(a), r * np.sin(e)], -1).reshape(-1, 3)
    pts = pts.astype(np.float32)
    full = torch.from_numpy(normalize_range(project(pts, sensor), 80.0))[None, None]
    damaged = torch.from_numpy(normalize_range(project(remove_rings(pts, np.random.default_rng(0)), sensor),
                                               80.0))[None, None]
    lost = (full > 0) & (damaged <= 0)
    assert lost.float().mean() > 0.3
    filled = fill_vertical_gaps(damaged, 2)
    back = lost & (filled > 0)
    assert back.sum() >= 0.9 * lost.sum()
    # filled values lie between the returns around them: within 3 % of the true range here
    rel = ((filled - full).abs() / full.clamp_min(1e-6))[back]
    assert float(rel.max()) < 0.03


def test_oreos_eq_fills_before_its_trunk() -> None:
    cfg = ModelConfig(arch="oreos-eq", rows=16, cols=64, place_dim=8, orient_dim=4,
                      extra={"trunk_channels": [4, 8], "trunk_col_dilations": [1, 1], "fill_gaps": 2})
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    x = torch.rand(1, 1, 16, 64) * 0.1 + 0.4
    holes = x.clone()
    holes[:, :, 1::2] = 0.0
    holes[:, :, -1] = x[:, :, -1]
    off = build_model(ModelConfig(**{**cfg.to_dict(), "extra": {**cfg.extra, "fill_gaps": 0}}))
    off.load_state_dict(model.state_dict())
    with torch.inference_mode():
        v_filled, _ = model(holes)
        v_ref, _ = off.eval()(fill_vertical_gaps(holes, 2))
        v_off, _ = off(holes)
    assert torch.allclose(v_filled, v_ref, atol=1e-6)
    assert not torch.allclose(v_filled, v_off, atol=1e-3)  # the option is not ignored
