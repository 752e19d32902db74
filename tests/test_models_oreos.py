"""The faithful oreos network and its yaw net: shapes, losses on hand cases, fusion, registry."""

from __future__ import annotations

import math

import pytest
import torch

from oreos.errors import ConfigError
from oreos.models.base import ModelConfig
from oreos.models.oreos import OreosNet
from oreos.models.registry import build_model, has_yaw
from oreos.models.yaw import orientation_loss, yaw_from_output

TINY = {"channels": [2, 4, 4], "pools": [[1, 2], [2, 2], [2, 2]], "fc_hidden": 16, "yaw_hidden": 8}


def tiny(**kw) -> OreosNet:
    torch.manual_seed(0)
    return OreosNet(ModelConfig(arch="oreos", rows=8, cols=32, extra=dict(TINY), **kw))


def test_full_size_shapes_and_normalisation():
    torch.manual_seed(0)
    m = build_model(ModelConfig(arch="oreos")).eval()
    assert isinstance(m, OreosNet) and has_yaw(m)
    v, w = m(torch.rand(2, 1, 64, 900))
    assert v.shape == (2, 64) and w.shape == (2, 64)
    assert torch.allclose(v.norm(dim=1), torch.ones(2), atol=1e-5)
    delta, conf = m.estimate_yaw(w, w.flip(0))
    assert delta.shape == (2,) and conf.shape == (2,)
    assert ((delta >= -180) & (delta < 180)).all() and ((conf >= 0) & (conf <= 1)).all()
    # Stored config is complete (defaults filled in), so weights rebuild the same layers.
    assert m.config.extra["channels"] == [8, 32, 64]


def test_wrong_input_shape_is_named():
    m = tiny()
    with pytest.raises(ConfigError, match=r"\(B, 1, 8, 32\).*\(2, 1, 8, 30\)"):
        m(torch.rand(2, 1, 8, 30))


def test_bad_pooling_and_unknown_option():
    with pytest.raises(ConfigError, match="cannot be max-pooled"):
        OreosNet(ModelConfig(arch="oreos", rows=8, cols=30, extra=dict(TINY)))
    with pytest.raises(ConfigError, match="unknown oreos model option"):
        OreosNet(ModelConfig(arch="oreos", extra={"chanels": [1]}))


def test_unknown_arch():
    with pytest.raises(ConfigError, match="unknown architecture 'nope'"):
        build_model(ModelConfig(arch="nope"))


def test_orientation_loss_hand_cases():
    # Perfect prediction -> 0; prediction (0, 0) -> 0.5 * (cos^2 + sin^2) = 0.5.
    d = torch.tensor([30.0, -120.0])
    y = torch.stack([torch.cos(torch.deg2rad(d)), torch.sin(torch.deg2rad(d))], dim=1)
    assert orientation_loss(y, d).item() == pytest.approx(0.0, abs=1e-7)
    assert orientation_loss(torch.zeros(2, 2), d).item() == pytest.approx(0.5)
    # y = (1, 0) against delta = 90 deg: 0.5 * ((1 - 0)^2 + (0 - 1)^2) = 1; against 180: 0.5 * 4 = 2.
    assert orientation_loss(torch.tensor([[1.0, 0.0]]), torch.tensor([90.0])).item() == pytest.approx(1.0)
    assert orientation_loss(torch.tensor([[1.0, 0.0]]), torch.tensor([180.0])).item() == pytest.approx(2.0)


def test_yaw_from_output_angle_and_confidence():
    delta, conf = yaw_from_output(torch.tensor([[0.0, 0.5], [-1.0, -1e-6], [3.0, 4.0]]))
    assert delta[0].item() == pytest.approx(90.0)
    assert delta[1].item() == pytest.approx(-180.0, abs=1e-3)  # wrapped into [-180, 180)
    assert delta[2].item() == pytest.approx(math.degrees(math.atan2(4, 3)))
    assert conf.tolist() == pytest.approx([0.5, 1.0, 1.0])


def test_yaw_loss_uses_yaw_net():
    m = tiny()
    w = torch.randn(3, 64)
    d = torch.tensor([0.0, 45.0, 170.0])
    assert m.yaw_loss(w, w, d).item() == pytest.approx(orientation_loss(m.yaw_output(w, w), d).item())


def test_fused_model_gives_same_output():
    m = tiny()
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
    m.eval()
    x = torch.rand(3, 1, 8, 32)
    v0, w0 = m(x)
    f = m.fused_copy()
    v1, w1 = f(x)
    assert f.fused and not m.fused
    assert torch.allclose(v0, v1, atol=1e-5) and torch.allclose(w0, w1, atol=1e-5)


def test_gradients_reach_every_parameter():
    m = tiny().train()
    v, w = m(torch.rand(4, 1, 8, 32))
    (v.sum() + m.yaw_loss(w[:2], w[2:], torch.tensor([10.0, 20.0]))).backward()
    for name, p in m.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
