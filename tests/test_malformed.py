"""Every malformed input named in issue 14 gives one OreosError naming the file and what is wrong."""

from __future__ import annotations

import builtins
import dataclasses
import hashlib
import io
import json
import logging
import os
import struct

import numpy as np
import pytest
import torch

from conftest import synthetic_scan
from oreos.errors import ConfigError, MapError, ScanReadError, WeightsError
from oreos.io.readers import read_scan
from oreos.map.place_map import DescriptorIndex, PlaceMap
from oreos.models.base import ModelConfig
from oreos.models.oreos import OreosNet
from oreos.models.registry import build_model
from oreos.models.weights import load_weights, save_weights
from oreos.training.checkpoint import load_checkpoint, save_checkpoint
from oreos.training.config import load_config
from oreos.storage.validation import is_sha256
from oreos.io.writers import write_kitti_bin, write_pcd, write_ply

PTS = synthetic_scan(200)
BODY = PTS.astype("<f4").tobytes()
PLY_PROPS = "property float x\nproperty float y\nproperty float z\nproperty float intensity\n"
PCD_HEAD = "VERSION 0.7\nFIELDS {fields}\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT {count}\nWIDTH 200\nHEIGHT 1\nPOINTS {points}\nDATA binary\n"


def ply(header: str, body: bytes = BODY) -> bytes:
    return ("ply\n" + header + "end_header\n").encode() + body


def pcd(fields: str = "x y z intensity", count: str = "1 1 1 1", points: str = "200", body: bytes = BODY) -> bytes:
    return PCD_HEAD.format(fields=fields, count=count, points=points).encode() + body


FMT = "format binary_little_endian 1.0\n"
CASES = {
    "no-format.ply": (ply("element vertex 200\n" + PLY_PROPS), "PLY header has no format line"),
    "count-abc.ply": (ply(FMT + "element vertex abc\n" + PLY_PROPS), "count 'abc' is not a whole number"),
    "no-count.ply": (ply(FMT + "element vertex\n" + PLY_PROPS), "an element needs a name and a count"),
    "no-name.ply": (ply(FMT + "element vertex 200\nproperty float\n" + PLY_PROPS[17:]), "a property needs a type and a name"),
    "ends-at-header.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                           b"property float z\nend_header", "fewer than the 3 vertices"),
    "negative.ply": (ply(FMT + "element vertex -5\n" + PLY_PROPS), "count is negative"),
    "dup.ply": (ply(FMT + "element vertex 200\n" + PLY_PROPS.replace(" y\n", " x\n")), "names the field 'x' twice"),
    "count2.pcd": (pcd(count="2 1 1 1", body=BODY * 2), "field 'x' has COUNT 2"),
    "points-neg.pcd": (pcd(points="-1"), "POINTS is negative"),
    "points-vs-width.pcd": (pcd(points="100"), "POINTS 100 is not WIDTH x HEIGHT"),
    "dup.pcd": (pcd(fields="x y z x"), "names the field 'x' twice"),
    "huge.npy": (b"\x93NUMPY\x01\x00v\x00" + b"{'descr': '<f4', 'fortran_order': False, 'shape': (100000000000, 4), }"
                 .ljust(117) + b"\n" + BODY, r"declares a 100000000000 x 4 float32 array \(1\.46 TiB\)"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_scan_files_name_the_file_and_the_fault(tmp_path, name):
    data, message = CASES[name]
    (tmp_path / name).write_bytes(data)
    with pytest.raises(ScanReadError, match=message) as info:
        read_scan(tmp_path / name)
    assert str(info.value).startswith(str(tmp_path / name)) and "\n" not in str(info.value)


def test_npz_named_npy(tmp_path):
    np.savez(tmp_path / "a.npz", a=PTS)
    (tmp_path / "a.npy").write_bytes((tmp_path / "a.npz").read_bytes())
    with pytest.raises(ScanReadError, match=r"a\.npy: is a zip archive \(an \.npz\?\)"):
        read_scan(tmp_path / "a.npy")


def test_npy_of_complex_or_wrong_shape(tmp_path):
    np.save(tmp_path / "c.npy", PTS.astype(np.complex64))
    with pytest.raises(ScanReadError, match="numeric"):
        read_scan(tmp_path / "c.npy")
    np.save(tmp_path / "s.npy", PTS[:, :2])
    with pytest.raises(ScanReadError, match=r"got shape \(200, 2\)"):
        read_scan(tmp_path / "s.npy")


def test_fortran_order_npy_reads_the_same(tmp_path):
    np.save(tmp_path / "f.npy", np.asfortranarray(PTS))
    np.testing.assert_array_equal(read_scan(tmp_path / "f.npy"), PTS)


def test_folder_given_as_a_scan(tmp_path):
    with pytest.raises(ScanReadError, match="is a folder, not a scan file"):
        read_scan(tmp_path)
    (tmp_path / "x.bin").mkdir()
    with pytest.raises(ScanReadError, match=r"x\.bin: is a folder"):
        read_scan(tmp_path / "x.bin")


@pytest.mark.parametrize("suffix", [".bin", ".pcd", ".ply", ".npy"])
def test_unreadable_file(tmp_path, monkeypatch, suffix):
    # the tests run as root, whom chmod 000 does not stop: deny the open itself
    path = tmp_path / f"a{suffix}"
    {".bin": write_kitti_bin, ".pcd": write_pcd, ".ply": write_ply, ".npy": np.save}[suffix](path, PTS)
    real_open = builtins.open

    def deny(file, *args, **kwargs):
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", deny)
    monkeypatch.setattr(io, "open", deny)
    with pytest.raises(ScanReadError, match=r"a\.\w+: cannot read the file \(Permission denied\)"):
        read_scan(path)


def test_points_at_float32_max_are_called_out_of_range_not_nan(tmp_path, caplog):
    pts = np.full((200, 4), np.finfo(np.float32).max, np.float32)
    np.save(tmp_path / "max.npy", pts)
    with pytest.raises(ScanReadError) as info:
        read_scan(tmp_path / "max.npy")
    msg = str(info.value)
    assert "beyond 10000 m of the sensor" in msg and "NaN" not in msg
    mixed = PTS.copy()
    mixed[:10, :3] = 1e6
    write_kitti_bin(tmp_path / "mixed.bin", mixed)
    with caplog.at_level(logging.WARNING, logger="oreos"):
        out = read_scan(tmp_path / "mixed.bin")
    assert len(out) == 190 and "dropped 10 of 200 points with coordinates beyond" in caplog.text


# ------------------------------------------------------------------ maps
def saved_map(tmp_path, n: int = 5):
    from test_mapping import tiny_map

    return tiny_map(n).save(tmp_path / "map")


def rewrite_manifest(out, change, *, digest: bool = True) -> None:
    """Apply ``change`` to the manifest of map ``out``; re-sign it unless ``digest`` is False."""
    from oreos.map.manifest import with_digest

    m = json.loads((out / "manifest.json").read_text())
    change(m)
    (out / "manifest.json").write_text(json.dumps(with_digest(m) if digest else m))


def setitem(keys, value):
    def change(m):
        d = m
        for k in keys[:-1]:
            d = d[k]
        if value is DELETE:
            del d[keys[-1]]
        else:
            d[keys[-1]] = value
    return change


DELETE = object()
MANIFEST_CASES = {
    "arrays-string": (("arrays",), "v.npy", "arrays: Input should be a valid dictionary"),
    "arrays-list": (("arrays",), ["v.npy"], "arrays: Input should be a valid dictionary"),
    "build-list": (("build",), [1, 2], "build: Input should be a valid dictionary"),
    "voxel-text": (("cloud", "voxel_m"), "0.75", "cloud.voxel_m: Input should be a valid number"),
    "voxel-missing": (("cloud", "voxel_m"), DELETE, "cloud.voxel_m: Field required"),
    "voxel-nan": (("cloud", "voxel_m"), float("nan"), "cloud.voxel_m: Input should be a finite number"),
    "model-string": (("model",), "oreos-eq", "model: Input should be a valid dictionary"),
    "weights-null": (("model", "weights_sha256"), None, "model.weights_sha256: Input should be a valid string"),
    "fill-text": (("build", "median_image_fill"), "0.3", "build.median_image_fill"),
    "rows-text": (("sensor", "rows"), "64", "sensor.rows: Input should be a valid integer"),
    "poses-shape": (("arrays", "poses", "shape"), [5, 3, 3], r"array 'poses' has shape \(5, 3, 3\), a map of 5 places"),
    "v-dtype": (("arrays", "v", "dtype"), "float64", "array 'v' has dtype 'float64'"),
    "no-places": (("num_places",), 0, "num_places: Input should be greater than or equal to 1"),
    "sha-short": (("arrays", "w", "sha256"), "abc", "arrays.w.sha256: must be a SHA-256 of 64 lowercase hex digits"),
    "path-up": (("arrays", "v", "file"), "../../other/v.npy", "arrays.v.file: must be a bare file name inside its folder"),
    "path-absolute": (("arrays", "v", "file"), "/tmp/v.npy", "arrays.v.file: must be a bare file name inside its folder"),
    "path-hidden": (("arrays", "v", "file"), "..", "arrays.v.file: must be a bare file name inside its folder"),
}


@pytest.mark.parametrize("name", sorted(MANIFEST_CASES))
def test_manifest_fields_of_the_wrong_type_are_refused(tmp_path, name):
    keys, value, message = MANIFEST_CASES[name]
    out = saved_map(tmp_path)
    rewrite_manifest(out, setitem(keys, value))
    with pytest.raises(MapError, match=message) as info:
        PlaceMap.load(out)
    assert str(info.value).startswith(str(out / "manifest.json")) and "\n" not in str(info.value)


def test_manifest_has_its_own_checksum(tmp_path):
    out = saved_map(tmp_path)
    assert is_sha256(json.loads((out / "manifest.json").read_text())["manifest_sha256"])
    PlaceMap.load(out)
    rewrite_manifest(out, setitem(("cloud", "voxel_m"), 0.5), digest=False)  # a silent edit
    with pytest.raises(MapError, match=r"manifest\.json: checksum mismatch"):
        PlaceMap.load(out)
    rewrite_manifest(out, setitem(("manifest_sha256",), DELETE), digest=False)
    with pytest.raises(MapError, match="has no manifest_sha256"):
        PlaceMap.load(out)


@pytest.mark.parametrize("text, message", [
    ('"format_version": true', "map format version True"),
    ('"format_version": ' + "9" * 5000, "not valid JSON"),
    ('"format_version": 1, "deep": ' + "[" * 50_000 + "]" * 50_000, "nested too deep"),
])
def test_manifest_version_as_bool_huge_int_or_deep_nesting(tmp_path, text, message):
    out = saved_map(tmp_path)
    raw = (out / "manifest.json").read_text()
    assert '"format_version": 1' in raw
    (out / "manifest.json").write_text(raw.replace('"format_version": 1', text))
    with pytest.raises(MapError, match=message):
        PlaceMap.load(out)


def test_array_path_outside_the_map_is_never_read(tmp_path):
    out = saved_map(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    (other / "v.npy").write_bytes((out / "v.npy").read_bytes())
    rel = os.path.relpath(other / "v.npy", out)
    for file in (rel, str(other / "v.npy")):
        rewrite_manifest(out, setitem(("arrays", "v", "file"), file))
        with pytest.raises(MapError, match="arrays.v.file"):
            PlaceMap.load(out)


@pytest.mark.parametrize("name", ["poses", "v", "w"])
def test_nan_or_inf_in_poses_or_descriptors_refused_at_load_and_build(tmp_path, name):
    from test_mapping import tiny_map

    out = saved_map(tmp_path)
    arr = np.load(out / f"{name}.npy")
    arr[2].flat[0] = np.nan if name != "w" else np.inf
    np.save(out / f"{name}.npy", arr)

    def resign(m):
        m["arrays"][name]["sha256"] = hashlib.sha256((out / f"{name}.npy").read_bytes()).hexdigest()

    rewrite_manifest(out, resign)
    with pytest.raises(MapError, match=f"map: {name} of 1 of 5 places hold NaN or inf"):
        PlaceMap.load(out, verify=True)  # a full check: the cheap one at load reads no array
    good = tiny_map()
    with pytest.raises(MapError, match=f"{name} of 1 of 5 places hold NaN or inf"):
        dataclasses.replace(good, **{name: arr})


def test_array_file_with_a_huge_header_is_refused_before_allocating(tmp_path):
    out = saved_map(tmp_path)
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (100000000000, 4, 4), }"
    (out / "poses.npy").write_bytes(b"\x93NUMPY\x01\x00v\x00" + header.ljust(117) + b"\n" + bytes(64))
    with pytest.raises(MapError, match=r"poses\.npy: its header declares .* TiB"):
        PlaceMap.load(out, verify=False)


def test_map_of_zero_places_is_refused():
    from test_mapping import tiny_map

    m = tiny_map(1)
    with pytest.raises(MapError, match="at least one place"):
        dataclasses.replace(m, poses=m.poses[:0], frame_ids=m.frame_ids[:0], v=m.v[:0], w=m.w[:0],
                            cloud_offsets=m.cloud_offsets[:1], cloud_cm=m.cloud_cm[:0])


def test_cloud_offsets_must_index_the_clouds():
    from test_mapping import tiny_map

    m = tiny_map(3)
    with pytest.raises(MapError, match="cloud_offsets do not run from 0"):
        dataclasses.replace(m, cloud_offsets=m.cloud_offsets[::-1].copy())


def test_ivf_index_on_few_places_falls_back_to_exact(caplog):
    v = np.random.default_rng(0).standard_normal((10, 8)).astype(np.float32)
    with caplog.at_level(logging.INFO, logger="oreos"):
        index = DescriptorIndex(v, "ivf")
    assert index.kind == "exact" and "too few for an IVF index" in caplog.text
    idx, _ = index.search(v[3], 2)
    assert idx[0] == 3
    assert DescriptorIndex(np.tile(v, (2, 1)), "ivf").kind == "ivf"  # 20 places: trained


# ------------------------------------------------------------------ weights and configs
TINY = {"channels": [2, 4, 4], "pools": [[1, 2], [2, 2], [2, 2]], "fc_hidden": 16, "yaw_hidden": 8}


def tiny_model():
    return OreosNet(ModelConfig(arch="oreos", rows=8, cols=32, extra=dict(TINY)))


@pytest.fixture()
def weights(tmp_path):
    st, js = save_weights(tiny_model(), tmp_path / "w")
    return st, js


def edit_sidecar(js, change) -> None:
    info = json.loads(js.read_text())
    change(info)
    js.write_text(json.dumps(info))


def test_safetensors_header_nested_deep(weights):
    st, js = weights
    header = b'{"x":' + b"[" * 50_000 + b"]" * 50_000 + b"}"
    data = struct.pack("<Q", len(header)) + header
    st.write_bytes(data)
    edit_sidecar(js, setitem(("weights_sha256",), hashlib.sha256(data).hexdigest()))
    with pytest.raises(WeightsError, match="safetensors header: JSON nested too deep"):
        load_weights(st)


def test_weights_sha256_null_does_not_switch_the_check_off(weights):
    st, js = weights
    data = bytearray(st.read_bytes())
    data[-3] ^= 0xFF  # a flipped bit in a tensor
    st.write_bytes(bytes(data))
    edit_sidecar(js, setitem(("weights_sha256",), None))
    with pytest.raises(WeightsError, match="weights_sha256 must be the SHA-256"):
        load_weights(st)


@pytest.mark.parametrize("keys, value, message", [
    (("format_version",), True, "format version True"),
    (("model_config", "rows"), "8", "model_config: rows must be a whole number"),
    (("model_config",), "oreos", "model_config: must be a mapping"),
    (("model_config", "extra", "channels"), "abc", "model option 'channels' is 'abc': expected a list of whole numbers"),
    (("model_config", "extra", "channels"), "244", "model option 'channels' is '244'"),
])
def test_sidecar_fields_of_the_wrong_type(weights, keys, value, message):
    st, js = weights
    edit_sidecar(js, setitem(keys, value))
    with pytest.raises(WeightsError, match=message):
        load_weights(st)


@pytest.mark.parametrize("arch, extra, message", [
    ("oreos-eq", {"trunk_channels": "64"}, "'trunk_channels' is '64': expected a list of whole numbers"),
    ("oreos", {"channels": [8.5, 32, 64]}, "item 0: expected a whole number"),
    ("oreos", {"circular": 1}, "expected true or false"),
    ("oreos", {"fc_hidden": 1_000_000, "channels": [8, 32, 4096]}, r"declares a model of \d+\.\d GiB"),
    ("oreos-eq", {"trunk_channels": [100_000] * 5}, r"declares a model of \d+\.\d GiB"),
    ("locnet", {"bins": 2}, "cannot build a 'locnet' model from its config"),
])
def test_model_options_refused_before_anything_is_allocated(arch, extra, message):
    with pytest.raises(ConfigError, match=message):
        build_model(ModelConfig(arch=arch, extra=extra))


def test_binary_or_deep_yaml_config(tmp_path):
    (tmp_path / "b.yaml").write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match=r"b\.yaml is not a text file"):
        load_config(tmp_path / "b.yaml")
    (tmp_path / "k.yaml").write_text("1: 2\n")
    with pytest.raises(ConfigError, match="option names must be text"):
        load_config(tmp_path / "k.yaml")
    (tmp_path / "o.yaml").write_text("arch_options: {channels: '64'}\n")
    with pytest.raises(ConfigError, match="'channels' is '64'"):
        build_model(load_config(tmp_path / "o.yaml").model_cfg())


@pytest.fixture()
def checkpoint(tmp_path):
    model = tiny_model()
    opt = torch.optim.Adam(model.parameters())
    model(torch.zeros(2, 1, 8, 32))[0].sum().backward()
    opt.step()
    state = {"config": {}, "epoch": 0, "step": 1, "global_step": 1, "history": [], "sums": {"loss": 0.5}, "best": None}
    save_checkpoint(tmp_path, model, opt, state)
    load_checkpoint(tmp_path, tiny_model(), torch.optim.Adam(tiny_model().parameters()))  # fine as written
    return tmp_path


@pytest.mark.parametrize("keys, value, message", [
    (("param_groups",), DELETE, "param_groups: Field required"),
    (("epoch",), DELETE, "epoch: Field required"),
    (("tensors_sha256",), None, "tensors_sha256"),
    (("tensors_file",), "../w.safetensors", "tensors_file: must be a bare file name"),
    (("sums",), [1], "sums: Input should be a valid dictionary"),
])
def test_checkpoint_json_without_its_keys(checkpoint, keys, value, message):
    js = checkpoint / "checkpoint.json"
    edit_sidecar(js, setitem(keys, value))
    model = tiny_model()
    with pytest.raises(WeightsError, match=message):
        load_checkpoint(checkpoint, model, torch.optim.Adam(model.parameters()))
