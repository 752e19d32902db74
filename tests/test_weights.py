"""Weights format: safetensors + JSON round trip, and clear errors for bad files."""

from __future__ import annotations

import json

import pytest
import torch

from oreos.errors import WeightsError
from oreos.models.base import ModelConfig
from oreos.models.oreos import OreosNet
from oreos.models.weights import load_default, load_weights, save_weights, weight_paths

TINY = {"channels": [2, 4, 4], "pools": [[1, 2], [2, 2], [2, 2]], "fc_hidden": 16, "yaw_hidden": 8}


@pytest.fixture()
def saved(tmp_path):
    torch.manual_seed(1)
    m = OreosNet(ModelConfig(arch="oreos", rows=8, cols=32, extra=dict(TINY)))
    with torch.no_grad():
        for mod in m.modules():
            if isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.uniform_(-0.2, 0.2)
    m.eval()
    st, js = save_weights(m, tmp_path / "w", {"training": {"worlds": ["loop seed 100"]}, "note": "x"})
    return m, st, js


def test_round_trip_same_outputs(saved):
    m, st, js = saved
    assert st.name == "w.safetensors" and js.name == "w.json"
    info = json.loads(js.read_text())
    assert info["arch"] == "oreos" and info["image_size"] == [8, 32]
    assert info["sensor"]["name"] == "hdl64" and info["normalisation"]["max_range_m"] == 80.0
    assert info["training_data"] == {"worlds": ["loop seed 100"]} and info["format_version"] == 1
    x = torch.rand(2, 1, 8, 32)
    for for_inference in (False, True):
        m2 = load_weights(st, arch="oreos", for_inference=for_inference)
        assert not m2.training
        for a, b in zip(m(x), m2(x)):
            assert torch.allclose(a, b, atol=1e-5)
    # exact tensors when not fused
    m3 = load_weights(js, for_inference=False)
    for k, v in m.state_dict().items():
        assert torch.equal(v, m3.state_dict()[k]), k


def test_truncated_file(saved):
    _, st, _ = saved
    data = st.read_bytes()
    st.write_bytes(data[: len(data) // 2])
    with pytest.raises(WeightsError, match="corrupt or truncated"):
        load_weights(st)


def test_corrupt_bytes(saved):
    _, st, _ = saved
    data = bytearray(st.read_bytes())
    data[-10] ^= 0xFF
    st.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="corrupt or truncated"):
        load_weights(st)


def test_garbage_file_without_checksum(saved, tmp_path):
    _, st, js = saved
    info = json.loads(js.read_text())
    st.write_bytes(b"\xff" * 40)
    info["weights_sha256"] = __import__("hashlib").sha256(st.read_bytes()).hexdigest()
    js.write_text(json.dumps(info))
    with pytest.raises(WeightsError, match="truncated or not a safetensors file"):
        load_weights(st)


def test_other_architecture(saved):
    _, st, js = saved
    with pytest.raises(WeightsError, match="holds a 'oreos' model, not 'oreos-eq'"):
        load_weights(st, arch="oreos-eq")
    # a sidecar claiming another architecture than the tensor file's header
    info = json.loads(js.read_text())
    info["arch"] = "locnet"
    js.write_text(json.dumps(info))
    with pytest.raises(WeightsError, match="holds a 'oreos' model but w.json says 'locnet'"):
        load_weights(st)


def test_tensors_that_do_not_fit(saved):
    _, st, js = saved
    info = json.loads(js.read_text())
    info["model_config"]["extra"]["fc_hidden"] = 8
    js.write_text(json.dumps(info))
    with pytest.raises(WeightsError, match="has shape"):
        load_weights(st)


def test_missing_files(tmp_path, saved):
    with pytest.raises(WeightsError, match="not found"):
        load_weights(tmp_path / "nothing.safetensors")
    _, st, js = saved
    js.unlink()
    with pytest.raises(WeightsError, match=r"w\.json not found"):
        load_weights(st)


def test_sidecar_not_json_or_not_ours(saved):
    _, st, js = saved
    js.write_text("{not json")
    with pytest.raises(WeightsError, match="not valid JSON"):
        load_weights(st)
    js.write_text(json.dumps({"format": "something"}))
    with pytest.raises(WeightsError, match="not an oreos weights description"):
        load_weights(st)
    js.write_text(json.dumps({"format": "oreos-weights", "format_version": 99}))
    with pytest.raises(WeightsError, match="format version 99"):
        load_weights(st)


def test_fused_model_cannot_be_saved(saved, tmp_path):
    m, _, _ = saved
    with pytest.raises(WeightsError, match="fused"):
        save_weights(m.fused_copy(), tmp_path / "f")


def test_weight_paths():
    assert weight_paths("a/b") == weight_paths("a/b.json") == weight_paths("a/b.safetensors")


def test_load_default_unknown_arch():
    with pytest.raises(WeightsError, match="no shipped weights for architecture 'nope'"):
        load_default("nope")


def test_shipped_default_weights():
    from oreos.models.weights import default_weights_path

    path = default_weights_path("oreos")
    if not path.is_file():
        pytest.skip(f"no shipped oreos weights at {path}")
    assert path.stat().st_size <= 20 * 1024 * 1024
    m = load_default("oreos")
    info = m.weights_info
    assert info["arch"] == "oreos" and info["image_size"] == [64, 900] and info["sensor"]["name"] == "hdl64"
    assert info["training_data"]["train_worlds"], "the shipped weights must say what they were trained on"
    v, w = m(torch.rand(2, 1, 64, 900))
    assert v.shape == (2, 64) and torch.allclose(v.norm(dim=1), torch.ones(2), atol=1e-5)
    delta, conf = m.estimate_yaw(w, w.flip(0))
    assert ((delta >= -180) & (delta < 180)).all()
