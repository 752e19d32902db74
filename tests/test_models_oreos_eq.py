"""oreos-eq: exact yaw equivariance of w, exact invariance of v, the yaw sign convention, the loss."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from conftest import synthetic_scan
from oreos.errors import ConfigError
from oreos.geometry import rotate_points_yaw
from oreos.models.base import ModelConfig
from oreos.models.oreos_eq import (
    OreosEq,
    circular_correlation,
    circular_soft_label,
    normalize_orientation,
    parabolic_peak,
)
from oreos.sensors.projection import normalize_range, project, shift_to_yaw, yaw_to_shift
from oreos.sensors import get_sensor

DEG_PER_COL = 360.0 / 900


def wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def ang_err(a: float, b: float) -> float:
    return abs(wrap(a - b))


@pytest.fixture(scope="module")
def model() -> OreosEq:
    torch.manual_seed(0)
    m = OreosEq(ModelConfig(arch="oreos-eq", place_dim=128, orient_dim=8))
    # Non-trivial batch-norm statistics, so that the folded inference path is really tested.
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
                mod.running_mean.uniform_(-0.2, 0.2)
                mod.running_var.uniform_(0.5, 2.0)
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.1, 0.1)
    return m.eval()


@pytest.fixture(scope="module")
def image() -> torch.Tensor:
    pts = synthetic_scan(60000, seed=3)
    img = normalize_range(project(pts, "hdl64"), 80.0)
    return torch.from_numpy(img)[None, None]


def describe(m: OreosEq, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        return m(x)


@pytest.mark.parametrize("k", [1, 7, 450, 899, -3])
def test_roll_input_rolls_w_exactly_and_keeps_v(model: OreosEq, image: torch.Tensor, k: int) -> None:
    v0, w0 = describe(model, image)
    v1, w1 = describe(model, torch.roll(image, k, dims=-1))
    assert model.column_stride == 1 and w0.shape == (1, 8, 900)
    torch.testing.assert_close(v1, v0, atol=1e-6, rtol=0)
    torch.testing.assert_close(w1, torch.roll(w0, k, dims=-1), atol=1e-6, rtol=0)
    # ... and not trivially: w really varies along azimuth, v is not constant.
    assert (w0 - torch.roll(w0, 1, dims=-1)).abs().max() > 1e-3


@pytest.mark.parametrize("k", [1, 7, 450, 899, 123])
def test_estimated_yaw_moves_by_exactly_the_roll(model: OreosEq, image: torch.Tensor, k: int) -> None:
    _, w0 = describe(model, image)
    _, w1 = describe(model, torch.roll(image, k, dims=-1))
    delta, conf = model.estimate_yaw(w1, w0)
    # query_image == roll(map_image, delta / deg_per_col)
    assert ang_err(float(delta[0]), k * DEG_PER_COL) < 1e-3
    assert -180.0 <= float(delta[0]) < 180.0
    assert 0.0 <= float(conf[0]) <= 1.0
    # Two rolled copies: the difference of the rolls.
    _, w2 = describe(model, torch.roll(image, 11, dims=-1))
    d12, _ = model.estimate_yaw(w1, w2)
    assert ang_err(float(d12[0]), (k - 11) * DEG_PER_COL) < 1e-3


def test_train_mode_and_grad_path_equal_fast_inference_path(model: OreosEq, image: torch.Tensor) -> None:
    x = torch.cat([image, torch.roll(image, 100, dims=-1)])
    with torch.no_grad():
        v_fast, w_fast = model(x)
    v_slow, w_slow = model(x)  # eval mode, grad enabled: batch norm applied unfused
    assert v_slow.requires_grad
    torch.testing.assert_close(v_fast, v_slow.detach(), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(w_fast, w_slow.detach(), atol=1e-5, rtol=1e-4)
    # Training mode (batch statistics) is equivariant too: checked in float64, where
    # rounding cannot hide a broken equivariance (on a copy: it updates running stats).
    trainee = copy.deepcopy(model).double().train()
    v_a, w_a = trainee(x.double())
    v_b, w_b = trainee(torch.roll(x, 7, dims=-1).double())
    torch.testing.assert_close(v_b, v_a, atol=1e-10, rtol=0)
    torch.testing.assert_close(w_b, torch.roll(w_a, 7, dims=-1), atol=1e-10, rtol=0)


def test_inference_cache_follows_new_weights(image: torch.Tensor) -> None:
    torch.manual_seed(1)
    a = OreosEq(ModelConfig(arch="oreos-eq")).eval()
    b = OreosEq(ModelConfig(arch="oreos-eq")).eval()
    va, _ = describe(a, image)
    vb, _ = describe(b, image)
    assert (va - vb).abs().max() > 1e-3
    a.load_state_dict(b.state_dict())
    va2, _ = describe(a, image)
    torch.testing.assert_close(va2, vb, atol=1e-6, rtol=0)


def test_correlation_peak_and_sign_by_hand() -> None:
    g = torch.Generator().manual_seed(0)
    w_map = torch.randn(1, 4, 60, generator=g)
    w_query = torch.roll(w_map, 5, dims=-1)  # query == roll(map, 5)
    corr = circular_correlation(w_query, w_map)
    assert int(corr.argmax()) == 5
    # corr[s] = sum_n map[n] * query[n + s], checked directly at s = 5 and s = 2
    for s in (5, 2):
        expected = (w_map * torch.roll(w_query, -s, dims=-1)).sum()
        assert float(corr[0, s]) == pytest.approx(float(expected), rel=1e-4)


def test_parabolic_peak_recovers_a_fractional_peak() -> None:
    s = torch.arange(50, dtype=torch.float32)
    for true in (17.3, 17.0, 16.6, 49.2):
        d = torch.remainder(s - true + 25.0, 50.0) - 25.0
        corr = (1.0 - 0.01 * d**2)[None]
        idx, off = parabolic_peak(corr)
        assert (float(idx[0]) + float(off[0])) % 50 == pytest.approx(true % 50, abs=1e-4)


def test_sign_convention_with_rotated_point_cloud(model: OreosEq) -> None:
    sensor = get_sensor("hdl64")
    pts_map = synthetic_scan(60000, seed=5)
    img_map = torch.from_numpy(normalize_range(project(pts_map, sensor), 80.0))[None, None]
    _, w_map = describe(model, img_map)
    for delta in (37.3, -148.5, 90.0, 179.0, -2.2):
        # p_map = Rz(delta) p_query  =>  the query scan is the map scan rotated by -delta.
        pts_q = rotate_points_yaw(pts_map, -delta)
        img_q = torch.from_numpy(normalize_range(project(pts_q, sensor), 80.0))[None, None]
        _, w_q = describe(model, img_q)
        est, _ = model.estimate_yaw(w_q, w_map)
        assert ang_err(float(est[0]), delta) < 0.5, (delta, float(est[0]))
        # The same through the projection helpers: the query is the map rotated by -delta.
        shift = yaw_to_shift(-delta, 900)
        assert ang_err(-shift_to_yaw(shift, 900), delta) < 1e-9


def test_sign_convention_on_real_kitti_scan(model: OreosEq, shared_data) -> None:
    from oreos.io.readers import read_scan

    pts = read_scan(shared_data / "kitti/sequences/08/velodyne/000720.bin")
    img_map = torch.from_numpy(normalize_range(project(pts, "hdl64"), 80.0))[None, None]
    pts_q = rotate_points_yaw(pts, 148.5)  # query rotated by +148.5 deg => delta = -148.5
    img_q = torch.from_numpy(normalize_range(project(pts_q, "hdl64"), 80.0))[None, None]
    (_, w_map), (_, w_q) = describe(model, img_map), describe(model, img_q)
    est, _ = model.estimate_yaw(w_q, w_map)
    assert ang_err(float(est[0]), -148.5) < 0.5


def test_estimate_yaw_broadcasts_and_accepts_float16(model: OreosEq, image: torch.Tensor) -> None:
    rolls = [0, 25, -300]
    x = torch.cat([torch.roll(image, k, dims=-1) for k in rolls])
    _, w_maps = describe(model, x)
    _, w_q = describe(model, torch.roll(image, 40, dims=-1))
    delta, conf = model.estimate_yaw(w_q[0], w_maps)  # (C, N) query against a batch of 3
    assert delta.shape == (3,) and conf.shape == (3,)
    for d, k in zip(delta.tolist(), rolls):
        assert ang_err(d, (40 - k) * DEG_PER_COL) < 1e-3
    packed = OreosEq.pack_orientation(w_maps)
    assert packed.dtype == np.float16 and packed.nbytes == 3 * model.descriptor_bytes()["w"]
    delta16, _ = model.estimate_yaw(w_q, torch.from_numpy(packed))
    assert (torch.remainder(delta16 - delta + 180, 360) - 180).abs().max() < 0.05
    assert model.descriptor_bytes() == {"v": 128 * 4, "w": 8 * 900 * 2}


def test_soft_label_is_centred_on_the_fractional_shift_and_wraps() -> None:
    lab = circular_soft_label(torch.tensor([10.25, 99.5]), 100, 1.0)
    assert lab.sum(dim=1).tolist() == pytest.approx([1.0, 1.0])
    s = torch.arange(100, dtype=torch.float32)
    assert float((lab[0] * s).sum()) == pytest.approx(10.25, abs=1e-4)
    assert float(lab[1, 99]) == pytest.approx(float(lab[1, 0]), rel=1e-5)  # 99.5 sits between 99 and 0


def test_yaw_loss_by_hand_and_minimal_at_the_true_yaw(model: OreosEq, image: torch.Tensor) -> None:
    _, w0 = describe(model, image)
    _, w1 = describe(model, torch.roll(image, 30, dims=-1))
    corr = circular_correlation(normalize_orientation(w1), normalize_orientation(w0))
    t = model.temperature()
    target = torch.tensor([30.0 * DEG_PER_COL])
    label = circular_soft_label(target / DEG_PER_COL, 900, model.label_sigma_cols)
    by_hand = -(label * torch.log_softmax(corr / t.detach(), dim=-1)).sum()
    loss = model.yaw_loss(w1, w0, target).detach()
    assert float(loss) == pytest.approx(float(by_hand), rel=1e-5)
    wrong = model.yaw_loss(w1, w0, torch.tensor([-30.0 * DEG_PER_COL])).detach()
    assert float(loss) < float(wrong)
    # A target given as the equivalent angle minus 360 deg is the same target.
    assert float(model.yaw_loss(w1, w0, target - 360.0).detach()) == pytest.approx(float(loss), rel=1e-5)


def test_joint_training_of_a_tiny_model_lowers_the_yaw_loss() -> None:
    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", rows=16, cols=64, place_dim=16, orient_dim=4,
                      extra={"trunk_channels": [4, 8], "trunk_col_dilations": [1, 2],
                             "orient_hidden": 8, "place_hidden": 16})
    m = OreosEq(cfg).train()
    g = torch.Generator().manual_seed(0)
    base = torch.rand(4, 1, 16, 64, generator=g)
    shifts = torch.randint(0, 64, (4,), generator=g)
    query = torch.stack([torch.roll(base[i], int(shifts[i]), dims=-1) for i in range(4)])
    delta = shifts.float() * 360.0 / 64
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    losses = []
    for _ in range(30):
        v, w = m(torch.cat([base, query]))
        loss = m.yaw_loss(w[4:], w[:4], delta)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    assert all(p.grad is not None for p in m.trunk.parameters())


def test_registry_and_weights_round_trip(tmp_path, model: OreosEq, image: torch.Tensor) -> None:
    from oreos.models.registry import build_model
    from oreos.models.weights import load_weights, save_weights

    assert isinstance(build_model(ModelConfig(arch="oreos-eq")), OreosEq)
    save_weights(model, tmp_path / "eq")
    loaded = load_weights(tmp_path / "eq.safetensors", arch="oreos-eq")
    v0, w0 = describe(model, image)
    v1, w1 = describe(loaded, image)
    torch.testing.assert_close(v1, v0, atol=0, rtol=0)
    torch.testing.assert_close(w1, w0, atol=0, rtol=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"arch": "oreos"}, "arch='oreos-eq'"),
        ({"arch": "oreos-eq", "place_dim": 300}, "place_dim must be in 1..256"),
        ({"arch": "oreos-eq", "orient_dim": 0}, "orient_dim"),
        ({"arch": "oreos-eq", "extra": {"nonsense": 1}}, "unknown oreos-eq option"),
        ({"arch": "oreos-eq", "extra": {"orient_kernel": 4}}, "orient_kernel must be odd"),
        ({"arch": "oreos-eq", "extra": {"trunk_channels": [8], "trunk_col_dilations": [1, 2]}}, "equal length"),
    ],
)
def test_bad_configs_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        OreosEq(ModelConfig(**kwargs))


def test_bad_inputs_are_named(model: OreosEq) -> None:
    with pytest.raises(ConfigError, match="built for 64x900"):
        model(torch.zeros(1, 1, 32, 900))
    with pytest.raises(ConfigError, match=r"\(B, 1, rows, cols\)"):
        model(torch.zeros(1, 64, 900))
    with pytest.raises(ConfigError, match="orientation descriptor must be"):
        model.estimate_yaw(torch.zeros(1, 8, 450), torch.zeros(1, 8, 450))
    with pytest.raises(ConfigError, match="do not match"):
        circular_correlation(torch.zeros(1, 8, 900), torch.zeros(1, 8, 450))
    w = torch.randn(2, 8, 900)
    with pytest.raises(ConfigError, match="2 pairs"):
        model.yaw_loss(w, w, torch.zeros(3))


def test_confidence_is_high_for_a_match_and_low_for_noise(model: OreosEq, image: torch.Tensor) -> None:
    _, w0 = describe(model, image)
    _, w1 = describe(model, torch.roll(image, 77, dims=-1))
    _, conf_match = model.estimate_yaw(w1, w0)
    noise = torch.randn(1, 8, 900, generator=torch.Generator().manual_seed(0))
    _, conf_noise = model.estimate_yaw(noise, w0)
    assert float(conf_match[0]) > float(conf_noise[0])
    assert math.isfinite(float(conf_noise[0]))


def _shipped_eq():
    from oreos.models.weights import default_weights_path, load_default

    if not default_weights_path("oreos-eq").is_file():
        pytest.skip("no shipped oreos-eq weights in src/oreos/weights/")
    return load_default("oreos-eq")


def test_shipped_weights_load_and_stay_equivariant(image: torch.Tensor) -> None:
    m = _shipped_eq()
    assert isinstance(m, OreosEq) and m.weights_info["arch"] == "oreos-eq"
    assert m.weights_info["training_data"], "the sidecar must say what the model was trained on"
    v0, w0 = describe(m, image)
    v1, w1 = describe(m, torch.roll(image, 450, dims=-1))
    torch.testing.assert_close(v1, v0, atol=1e-5, rtol=0)
    delta, _ = m.estimate_yaw(w1, w0)
    assert ang_err(float(delta[0]), 180.0) < 1e-3


def test_shipped_weights_on_the_real_kitti_08_reverse_loop(shared_data) -> None:
    """Frames 720 and 1500 of KITTI 08, driven in opposite directions 2.9 m apart: -148.5 deg."""
    from oreos.io.readers import read_scan

    m = _shipped_eq()
    seq = shared_data / "kitti/sequences/08/velodyne"
    imgs = [normalize_range(project(read_scan(seq / f"{f}.bin"), "hdl64"), 80.0) for f in ("000720", "001500")]
    _, w = describe(m, torch.from_numpy(np.stack(imgs))[:, None])
    est, _ = m.estimate_yaw(w[1:], w[:1])  # query 1500 against map 720
    assert ang_err(float(est[0]), -148.5) < 5.0
