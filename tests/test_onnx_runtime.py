"""The torch-free inference runtime: ONNX exports of the shipped models, their numpy maths, and no torch on the
localize and serve paths (issue 25)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import ROOT, synthetic_scan
from oreos.errors import ConfigError, WeightsError
from oreos.models import numpy_ops
from oreos.models.config import ModelConfig
from oreos.models.loading import load_inference_model
from oreos.models.onnx_runtime import OnnxModel, OnnxUnavailable, is_onnx, load_onnx
from oreos.models.registry import build_model
from oreos.models.weights import default_weights_path, load_default, read_sidecar, save_weights
from oreos.sensors.projection import normalize_range, project

pytest.importorskip("onnxruntime")

ARCHS = ("oreos-eq", "oreos")
V_TOL, W_TOL, YAW_TOL_DEG = 1e-4, 1e-4, 0.05


def _images(seeds: range, roll: int = 0) -> np.ndarray:
    """Range images of synthetic scans (real gaps: empty pixels, missing returns), columns rolled by ``roll``."""
    return np.stack([np.roll(normalize_range(project(synthetic_scan(40000, seed=s), "hdl64"), 80.0), roll, axis=1)
                     for s in seeds]).astype(np.float32)


def _torch_out(model: torch.nn.Module, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with torch.inference_mode():
        v, w = model(torch.from_numpy(images)[:, None])
    return v.numpy(), w.numpy()


@pytest.fixture(scope="module", params=ARCHS)
def pair(request) -> tuple[OnnxModel, torch.nn.Module]:
    arch = request.param
    return load_onnx(default_weights_path(arch)), load_default(arch)


# --------------------------------------------------------------------------- numpy twins of the torch maths
def test_numpy_gap_filling_is_the_torch_one():
    from oreos.models.gaps import fill_vertical_gaps
    from oreos.models.onnx_export import check_inputs

    images = np.concatenate([check_inputs(64, 900), _images(range(2))])
    for gap in (1, 2, 3):
        want = fill_vertical_gaps(torch.from_numpy(images)[:, None], gap)[:, 0].numpy()
        got = numpy_ops.fill_vertical_gaps(images, gap)
        assert (got != images).any()  # it filled something
        np.testing.assert_array_equal(got, want)
    # by hand: a one-row gap between 0.40 and 0.44 (within 15 %) gets 0.42, one between 0.4 and 0.8 (a depth
    # edge) stays empty, and so does a three-row gap with max_gap 2
    col = np.zeros((7, 3), np.float32)
    col[:, 0] = [0.3, 0.40, 0.0, 0.44, 0.6, 0.6, 0.6]
    col[:, 1] = [0.3, 0.4, 0.0, 0.8, 0.6, 0.6, 0.6]
    col[:, 2] = [0.3, 0.4, 0.0, 0.0, 0.0, 0.4, 0.6]
    out = numpy_ops.fill_vertical_gaps(col, 2)
    assert out[2, 0] == pytest.approx(0.42) and out[2, 1] == 0.0 and (out[2:5, 2] == 0).all()


def test_numpy_correlation_peak_and_yaw_are_the_torch_ones():
    from oreos.models.circular import circular_correlation, normalize_orientation, parabolic_peak
    from oreos.models.oreos_eq import OreosEq

    g = np.random.default_rng(0)
    w_map = numpy_ops.normalize_orientation(g.standard_normal((4, 8, 900)).astype(np.float32))
    w_q = np.roll(w_map, 37, axis=-1) + 0.05 * g.standard_normal((4, 8, 900)).astype(np.float32)
    np.testing.assert_allclose(numpy_ops.normalize_orientation(w_q),
                               normalize_orientation(torch.from_numpy(w_q)).numpy(), atol=1e-7)
    corr = numpy_ops.circular_correlation(numpy_ops.normalize_orientation(w_q), w_map)
    np.testing.assert_allclose(corr, circular_correlation(normalize_orientation(torch.from_numpy(w_q)),
                                                          torch.from_numpy(w_map)).numpy(), atol=1e-6)
    assert (corr.argmax(axis=1) == 37).all()  # a roll by 37 columns peaks at shift 37
    # by hand: corr[s] = sum_n map[n] q[n + s]; for q = roll(map, 1) of map = (1, 2, 0, 0) it is 5 at s = 1
    hand = numpy_ops.circular_correlation(np.array([[[0, 1, 2, 0]]], np.float32), np.array([[[1, 2, 0, 0]]], np.float32))
    np.testing.assert_allclose(hand[0], [2, 5, 2, 0], atol=1e-6)
    idx, off = numpy_ops.parabolic_peak(corr)
    idx_t, off_t = parabolic_peak(torch.from_numpy(corr))
    np.testing.assert_array_equal(idx, idx_t.numpy())
    np.testing.assert_allclose(off, off_t.numpy(), atol=1e-6)
    model = OreosEq(ModelConfig(arch="oreos-eq", orient_dim=8)).eval()
    d_t, c_t = model.yaw_from_correlation(torch.from_numpy(corr))
    d, c = numpy_ops.yaw_from_correlation(corr, model.deg_per_w_col, model.temperature().item())
    np.testing.assert_allclose(d, d_t.numpy(), atol=1e-4)
    np.testing.assert_allclose(c, c_t.numpy(), atol=1e-6)
    assert d == pytest.approx(np.full(4, 37 * 0.4), abs=0.2)


def test_numpy_yaw_of_the_yaw_network_output():
    from oreos.models.yaw import yaw_from_output

    y = np.array([[1.0, 0.0], [0.0, 2.0], [-0.5, -0.5], [-1.0, -1e-9]], np.float32)
    d, c = numpy_ops.yaw_from_output(y)
    d_t, c_t = yaw_from_output(torch.from_numpy(y))
    np.testing.assert_allclose(d, d_t.numpy(), atol=1e-5)
    np.testing.assert_allclose(c, c_t.numpy(), atol=1e-6)
    assert d[:3] == pytest.approx([0.0, 90.0, -135.0]) and c == pytest.approx([1.0, 1.0, np.sqrt(0.5), 1.0])


# --------------------------------------------------------------------------- the shipped models: same outputs
def test_shipped_exports_name_their_weights():
    for arch in ARCHS:
        info = read_sidecar(default_weights_path(arch))
        assert info["onnx"]["exported_from_sha256"] == info["weights_sha256"]
        for graph in info["onnx"]["graphs"].values():
            assert (default_weights_path(arch).parent / graph["file"]).is_file()


def test_onnx_runtime_gives_the_torch_models_outputs(pair):
    onnx_model, model = pair
    assert is_onnx(onnx_model) and onnx_model.config == model.config
    assert onnx_model.weights_info["weights_sha256"] == model.weights_info["weights_sha256"]
    images = _images(range(4))
    v, w = onnx_model.describe(images)
    v_t, w_t = _torch_out(model, images)
    assert v.dtype == np.float32 and v.shape == v_t.shape and w.shape == w_t.shape
    assert np.abs(v - v_t).max() < V_TOL and np.abs(w - w_t).max() < W_TOL
    # the tolerance tells weights apart: the same network with other weights is far outside it
    torch.manual_seed(1)
    other = build_model(model.config).eval()
    assert np.abs(v - _torch_out(other, images)[0]).max() > 100 * V_TOL


def test_onnx_yaw_is_the_torch_models_yaw(pair):
    onnx_model, model = pair
    w_map = onnx_model.describe(_images(range(3)))[1]
    w_q = onnx_model.describe(_images(range(3), roll=100))[1]  # the same places turned by -40 deg
    d, c = onnx_model.estimate_yaw(w_q, w_map)
    with torch.inference_mode():
        d_t, c_t = (t.numpy() for t in model.estimate_yaw(torch.from_numpy(w_q), torch.from_numpy(w_map)))
    assert np.abs(numpy_ops.wrap_deg(d - d_t)).max() < YAW_TOL_DEG
    assert np.abs(c - c_t).max() < 1e-3
    if model.config.arch == "oreos-eq":  # exact by construction: the roll's yaw
        assert d == pytest.approx(np.full(3, 40.0), abs=0.5)


def test_export_is_deterministic_and_refused_when_its_digests_do_not_match(tmp_path, caplog):
    from oreos.models.onnx_export import export_onnx

    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", place_dim=16, orient_dim=4, extra={
        "trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 16, "orient_hidden": 8, "fill_gaps": 2})
    st, js = save_weights(build_model(cfg), tmp_path / "a" / "tiny")
    (tmp_path / "b").mkdir()
    for f in (st, js):  # the same weights file exported twice (safetensors' own header order varies save to save)
        shutil.copy(f, tmp_path / "b" / f.name)
    export_onnx(st)
    export_onnx(tmp_path / "b" / st.name)
    assert (tmp_path / "a" / "tiny.onnx").read_bytes() == (tmp_path / "b" / "tiny.onnx").read_bytes()
    assert read_sidecar(st)["onnx"] == read_sidecar(tmp_path / "b" / st.name)["onnx"]
    good = load_onnx(st)
    images = _images(range(2))
    from oreos.models.weights import load_weights

    v_t, _ = _torch_out(load_weights(st), images)
    assert np.abs(good.describe(images)[0] - v_t).max() < V_TOL

    def refused(match: str) -> None:
        with pytest.raises(OnnxUnavailable, match=match):
            load_onnx(st)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="oreos"):
            fallback = load_inference_model(st)
        assert not is_onnx(fallback) and isinstance(fallback, torch.nn.Module)  # torch, with a log line saying why
        assert "using torch" in caplog.text and any(r.levelno == logging.WARNING for r in caplog.records)
        with pytest.raises(WeightsError, match="no ONNX runtime"):
            load_inference_model(st, runtime="onnx")

    json_path = st.with_suffix(".json")
    original = json_path.read_text()
    # the weights retrained and saved again (a new digest), the ONNX file left from the old ones
    info = json.loads(original)
    info["onnx"]["exported_from_sha256"] = "0" * 64
    json_path.write_text(json.dumps(info))
    refused("made from other weights")
    json_path.write_text(original)
    # the ONNX file damaged, or replaced by another export whose record was copied along
    onnx_path = st.with_suffix(".onnx")
    blob = bytearray(onnx_path.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    onnx_path.write_bytes(bytes(blob))
    refused("corrupt or was replaced")
    torch.manual_seed(5)
    other, _ = save_weights(build_model(cfg), tmp_path / "c" / "other")
    export_onnx(other)
    shutil.copy(other.with_suffix(".onnx"), onnx_path)
    info["onnx"] = read_sidecar(other)["onnx"]
    info["onnx"]["exported_from_sha256"] = info["weights_sha256"]
    info["onnx"]["graphs"]["describe"]["file"] = "tiny.onnx"
    json_path.write_text(json.dumps(info))
    refused("not of tiny.json's")


def test_runtime_choice(tmp_path, monkeypatch):
    assert is_onnx(load_inference_model())  # the shipped default
    assert not is_onnx(load_inference_model(runtime="torch"))
    monkeypatch.setenv("OREOS_RUNTIME", "torch")
    assert not is_onnx(load_inference_model(arch="oreos"))
    monkeypatch.setenv("OREOS_RUNTIME", "fast")
    with pytest.raises(ConfigError, match="OREOS_RUNTIME"):
        load_inference_model()
    monkeypatch.delenv("OREOS_RUNTIME")
    st, _ = save_weights(build_model(ModelConfig(arch="oreos-eq", orient_dim=4, place_dim=16)), tmp_path / "own")
    own = load_inference_model(st)  # a user's own weights: torch, no export to use
    assert not is_onnx(own) and own.weights_info["_source"] == str(st.resolve())
    with pytest.raises(WeightsError, match="names no ONNX export"):
        load_inference_model(st, runtime="onnx")


def test_sessions_run_on_the_threads_asked_for(monkeypatch):
    from oreos.models import onnx_runtime

    monkeypatch.setattr(onnx_runtime, "_THREADS", [None])
    torch_threads = torch.get_num_threads()  # set_inference_threads sets torch's too (it is loaded here)
    opts = load_onnx(default_weights_path("oreos-eq")).sessions["describe"].get_session_options()
    assert (opts.intra_op_num_threads, opts.inter_op_num_threads) == (1, 1)  # the default: one of each
    onnx_runtime.set_inference_threads(2)
    opts = load_onnx(default_weights_path("oreos-eq")).sessions["describe"].get_session_options()
    assert (opts.intra_op_num_threads, opts.inter_op_num_threads) == (2, 1)
    with pytest.raises(ConfigError):
        onnx_runtime.set_inference_threads(0)
    monkeypatch.setattr(onnx_runtime, "_THREADS", [None])
    assert torch.get_num_threads() == 2
    torch.set_num_threads(torch_threads)


# --------------------------------------------------------------------------- maps: same retrieval, no torch
@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> dict[str, Path]:
    """A 5-place street map for each shipped architecture (built with torch) and a query turned by 90 deg."""
    from localize_helpers import StreetDataset, street_world

    from oreos.geometry import rotate_points_yaw
    from oreos.map.place_map import PlaceMap

    root = tmp_path_factory.mktemp("onnx_maps")
    ds = StreetDataset(street_world(), n=5, step_m=12.0)
    out = {}
    for arch in ARCHS:
        model = load_inference_model(arch=arch, runtime="torch")
        PlaceMap.build(ds, model, every_m=None).save(root / arch)
        out[arch] = root / arch
    torch.manual_seed(0)  # a user's own weights: an untrained tiny oreos-eq, no ONNX export
    own, _ = save_weights(build_model(ModelConfig(arch="oreos-eq", place_dim=16, orient_dim=4, extra={
        "trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 16, "orient_hidden": 8})), root / "own")
    PlaceMap.build(ds, load_inference_model(own), every_m=None).save(root / "own_map")
    rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32).tofile(root / "query.bin")
    out.update(query=root / "query.bin", own=own, own_map=root / "own_map")
    return out


@pytest.mark.parametrize("arch", ARCHS)
def test_onnx_and_torch_localize_alike(maps, arch):
    from oreos.localization.localizer import Localizer

    scan = np.fromfile(maps["query"], np.float32).reshape(-1, 4)
    fast = Localizer.load(maps[arch])
    slow = Localizer.load(maps[arch], runtime="torch")
    assert is_onnx(fast.model) and not is_onnx(slow.model)
    a, b = fast.localize(scan), slow.localize(scan)
    assert [c.index for c in a.candidates] == [c.index for c in b.candidates]  # the same retrieval
    for ca, cb in zip(a.candidates, b.candidates):  # the same yaw of every candidate, and the same ICP on it
        assert abs(numpy_ops.wrap_deg(np.float64(ca.yaw_delta_deg - cb.yaw_delta_deg))) < YAW_TOL_DEG
        assert ca.yaw_confidence == pytest.approx(cb.yaw_confidence, abs=1e-3)
        assert ca.fitness == pytest.approx(cb.fitness, abs=0.01, nan_ok=True)
    assert (a.status, a.candidate, a.icp_tries) == (b.status, b.candidate, b.icp_tries)
    if arch == "oreos-eq":  # the default model finds the place (the faithful oreos, weaker, not on this street)
        assert a.success and a.candidate == 2
        assert abs(a.x_m - b.x_m) < 0.01 and abs(numpy_ops.wrap_deg(np.float64(a.yaw_deg - b.yaw_deg))) < 0.05


_NO_TORCH = """
import sys, numpy as np
import oreos
loc = oreos.Localizer.load(sys.argv[1])
res = loc.localize(np.fromfile(sys.argv[2], np.float32).reshape(-1, 4))
assert res.icp_tries > 0 and (res.success or sys.argv[3] != "oreos-eq"), res.reason
assert type(loc.model).__name__.startswith("Onnx"), type(loc.model)
assert "torch" not in sys.modules, "torch was imported"
print("ok")
"""


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    env.pop("OREOS_RUNTIME", None)
    return env


@pytest.mark.parametrize("arch", ARCHS)
def test_the_python_api_localizes_without_importing_torch(maps, arch):
    r = subprocess.run([sys.executable, "-c", _NO_TORCH, str(maps[arch]), str(maps["query"]), arch], env=_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def _imported(importtime_stderr: str) -> set[str]:
    return {line.rsplit("|", 1)[1].strip() for line in importtime_stderr.splitlines() if line.startswith("import time:")}


def test_oreos_localize_imports_no_torch(maps):
    cli = "import sys; from oreos.cli.main import app; sys.argv[0] = 'oreos'; app()"
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", cli, "localize", str(maps["oreos-eq"]),
                        str(maps["query"]), "--json"], env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    line = json.loads(r.stdout.splitlines()[0])
    assert line["success"] and line["candidate"] == 2
    modules = _imported(r.stderr)
    assert "oreos.localization.localizer" in modules and "onnxruntime" in modules  # the check sees the lazy imports
    assert not {m for m in modules if m == "torch" or m.startswith("torch.")}
    # nor the training config: train's option bounds come from oreos.training.limits, which imports nothing
    assert "oreos.training.limits" in modules and "oreos.training.config" not in modules
    # a user's own weights still localize, through torch, imported then (this untrained model may not verify)
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", cli, "localize", str(maps["own_map"]),
                        str(maps["query"]), "--json", "--weights", str(maps["own"])],
                       env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 3) and json.loads(r.stdout.splitlines()[0])["status"] in ("ok", "not_verified"), \
        r.stderr[-2000:]
    assert "torch" in _imported(r.stderr)


_SERVE = """
import sys
from pathlib import Path
import oreos.cli.serve, oreos.service.server  # what `oreos serve` imports (uvicorn, the app)
from oreos.service.config import ServiceConfig
from oreos.service.engine import LocalizationService
from oreos.service.payload import ScanPayload
svc = LocalizationService(ServiceConfig(map_dir=Path(sys.argv[1]), workers=1, queue=0, processes=sys.argv[3] == "1"))
svc.load_now()
assert svc.state == "ready", svc.error
line, _, _ = svc.submit(ScanPayload("q.bin", Path(sys.argv[2]).read_bytes())).result(60)
assert line["success"], line
assert "torch" not in sys.modules, "torch was imported"
for pid in [c.pid for c in svc.contexts if hasattr(c, "pid")]:  # the worker processes: the libraries they mapped
    libs = Path(f"/proc/{pid}/maps").read_text()
    assert "onnxruntime" in libs and "libtorch" not in libs, f"worker {pid}: torch loaded"
    print("worker", pid)
svc.close()
print("ok")
"""


@pytest.mark.parametrize("processes", [False, True])
def test_the_service_localizes_without_importing_torch(maps, processes):
    pytest.importorskip("fastapi")
    pytest.importorskip("uvicorn")
    r = subprocess.run([sys.executable, "-c", _SERVE, str(maps["oreos-eq"]), str(maps["query"]), str(int(processes))],
                       env=_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]
    assert ("worker" in r.stdout) == processes, r.stdout  # with processes, the check saw the children
