"""Fuzzing (hypothesis): random and mutated scan files, map manifests and weights headers; scan headers
at extreme values and text files of every format that are not UTF-8.

Whatever the bytes, no exception but an :class:`OreosError` (one line, naming
the file) escapes a reader or loader, and the CLI (``oreos project``,
``oreos localize``) never shows a traceback: it exits with one ``error:``
line or reports the scan. Fixed budget: derandomized, a few dozen examples a
test, no example database.
"""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from conftest import synthetic_scan
from oreos.cli.main import app
from oreos.errors import OreosError
from oreos.io.readers import read_scan
from oreos.io.writers import write_kitti_bin, write_pcd, write_ply
from oreos.map.manifest import with_digest
from oreos.map.place_map import PlaceMap
from oreos.models.weights import load_weights

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(FUZZ, max_examples=50)
runner = CliRunner()

TOKENS = [b"-1", b"0", b"1", b"2", b"abc", b"", b"99999999999999999999", b"nan", b"x", b"x x", b"list", b"uchar",
          b"float", b"F", b"U", b"8", b"ascii", b"binary", b"binary_compressed", b"vertex", b"face", b"end_header",
          b"DATA", b"COUNT", b"'shape': (1, 4)", b"(-5, 4)", b"'<f8'", b"'|O'", b"True", b"\xff\xfe"]
MARKERS = {".pcd": b"DATA", ".ply": b"end_header", ".npy": b"{"}


# ------------------------------------------------------------------ valid files to start from
def valid_files(folder: Path) -> dict[str, Path]:
    pts = synthetic_scan(120, seed=3)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "velodyne_sync").mkdir(exist_ok=True)
    files = {
        "kitti": folder / "k.bin", "nclt": folder / "velodyne_sync" / "n.bin", "pcd-bin": folder / "b.pcd",
        "pcd-ascii": folder / "a.pcd", "ply-bin": folder / "b.ply", "ply-ascii": folder / "a.ply",
        "npy": folder / "f.npy", "npy-f8": folder / "d.npy",
    }
    write_kitti_bin(files["kitti"], pts)
    files["nclt"].write_bytes(np.random.default_rng(0).integers(0, 2**16, (120, 4), dtype=np.uint16).tobytes())
    write_pcd(files["pcd-bin"], pts)
    write_pcd(files["pcd-ascii"], pts, binary=False)
    write_ply(files["ply-bin"], pts)
    write_ply(files["ply-ascii"], pts, binary=False)
    np.save(files["npy"], pts)
    np.save(files["npy-f8"], pts[:, :3].astype(np.float64))
    return files


@pytest.fixture(scope="module")
def scans(tmp_path_factory) -> dict[str, Path]:
    return valid_files(tmp_path_factory.mktemp("valid"))


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@st.composite
def mutations(draw: Any, data: bytes, suffix: str) -> bytes:
    """``data`` with 1-4 edits: flipped, inserted, deleted bytes, a cut, or a changed header line."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "truncate", "header", "header"]))
        if not out:
            break
        at = draw(st.integers(0, len(out) - 1))
        if op == "flip":
            out[at] ^= draw(st.integers(1, 255))
        elif op == "insert":
            out[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del out[at: at + draw(st.integers(1, 16))]
        elif op == "truncate":
            del out[at:]
        else:
            out = bytearray(mutate_header(draw, bytes(out), suffix))
    return bytes(out)


def mutate_header(draw: Any, data: bytes, suffix: str) -> bytes:
    """Replace a token of, delete or repeat one line of a text header (PCD, PLY, the .npy dict)."""
    marker = MARKERS.get(suffix)
    if marker is None or marker not in data:
        return data
    end = data.find(b"\n", data.index(marker))
    end = len(data) if end < 0 else end + 1
    lines = data[:end].split(b"\n")
    k = draw(st.integers(0, len(lines) - 1))
    how = draw(st.sampled_from(["token", "token", "delete", "repeat"]))
    if how == "delete":
        del lines[k]
    elif how == "repeat":
        lines.insert(k, lines[k])
    else:
        words = lines[k].split(b" ")
        words[draw(st.integers(0, len(words) - 1))] = draw(st.sampled_from(TOKENS))
        lines[k] = b" ".join(words)
    return b"\n".join(lines) + data[end:]


def check_read(path: Path, min_points: int) -> None:
    """``read_scan`` gives finite (N, 4) float32 points or one OreosError line naming the file."""
    try:
        pts = read_scan(path, min_points=min_points)
    except OreosError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, msg
        assert str(path) in msg, msg
        return
    assert pts.ndim == 2 and pts.shape[1] == 4 and pts.dtype == np.float32
    assert len(pts) >= min_points and np.isfinite(pts).all()


# ------------------------------------------------------------------ scan files
KINDS = ["kitti", "nclt", "pcd-bin", "pcd-ascii", "ply-bin", "ply-ascii", "npy", "npy-f8"]


@FUZZ
@given(data=st.data(), kind=st.sampled_from(KINDS), min_points=st.sampled_from([1, 100]))
def test_mutated_scan_files(scans, work, data, kind, min_points):
    src = scans[kind]
    path = work / ("velodyne_sync" if kind == "nclt" else "") / f"m{src.suffix}"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(data.draw(mutations(src.read_bytes(), src.suffix)))
    check_read(path, min_points)


@FUZZ
@given(body=st.binary(max_size=1500), suffix=st.sampled_from([".bin", ".pcd", ".ply", ".npy"]),
       magic=st.sampled_from([b"", b"ply\n", b"ply\nformat ascii 1.0\n", b"VERSION 0.7\nFIELDS x y z\n",
                              b"\x93NUMPY\x01\x00", b"\x93NUMPY\x02\x00", b"PK\x03\x04"]))
def test_random_scan_files(work, body, suffix, magic):
    path = work / f"r{suffix}"
    path.write_bytes(magic + body)
    check_read(path, 1)


# ------------------------------------------------------------------ JSON documents
def json_values(max_int: int) -> st.SearchStrategy[Any]:
    leaves = (st.none() | st.booleans() | st.integers(-max_int, max_int) | st.floats(allow_nan=True)
              | st.text(max_size=12) | st.sampled_from(["../../v.npy", "/etc/passwd", "64", "0.75", "oreos-eq"]))
    return st.recursive(leaves, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=6), c, max_size=3),
                        max_leaves=8)


def mutate_json(draw: Any, doc: Any, max_int: int) -> Any:
    """``doc`` with one node (chosen by walking down at random) replaced, deleted or given a new key."""
    if not isinstance(doc, (dict, list)) or not doc or draw(st.integers(0, 3)) == 0:
        return draw(json_values(max_int))
    keys = sorted(doc) if isinstance(doc, dict) else list(range(len(doc)))
    key = draw(st.sampled_from(keys))
    out = dict(doc) if isinstance(doc, dict) else list(doc)
    how = draw(st.sampled_from(["down", "down", "down", "delete", "add"]))
    if how == "delete":
        del out[key]
    elif how == "add" and isinstance(out, dict):
        out[draw(st.text(max_size=8))] = draw(json_values(max_int))
    else:
        out[key] = mutate_json(draw, doc[key], max_int)
    return out


# ------------------------------------------------------------------ maps
@pytest.fixture(scope="module")
def map_setup(tmp_path_factory):
    """A 2-place map of a street built with a tiny oreos-eq saved to disk, and a query scan."""
    import torch

    from localize_helpers import StreetDataset, street_world
    from oreos.localization.localizer import load_model
    from oreos.models.base import ModelConfig
    from oreos.models.registry import build_model
    from oreos.models.weights import save_weights

    root = tmp_path_factory.mktemp("fuzzmap")
    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", place_dim=16, orient_dim=4,
                      extra={"trunk_channels": [4, 4, 4, 4, 4], "place_hidden": 16, "orient_hidden": 4})
    weights, _ = save_weights(build_model(cfg), root / "tiny_eq")
    ds = StreetDataset(street_world(), n=2, step_m=15.0)
    path = PlaceMap.build(ds, load_model(weights), every_m=None).save(root / "map")
    query = root / "q.bin"
    ds.read_points(1).astype(np.float32).tofile(query)
    return {"root": root, "map": path, "query": query, "weights": weights}


def fresh_copy(src: Path, dst: Path) -> Path:
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    return dst


def assert_clean_cli(result: Any, *, reports_scans: bool = False) -> None:
    """No traceback, at most one ``error:`` line; a failure is that one line, or (``reports_scans``:
    ``oreos localize``, which reports each scan and goes on) the run's summary line."""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) <= 1, result.output
    if result.exit_code != 0:
        summary = reports_scans and " localized, " in result.output.splitlines()[-1]
        assert len(errors) == 1 or summary, result.output


@FEW
@given(data=st.data(), resign=st.booleans())
def test_mutated_manifests(map_setup, work, data, resign):
    out = fresh_copy(map_setup["map"], work / "map")
    manifest = json.loads((out / "manifest.json").read_text())
    doc = mutate_json(data.draw, manifest, 10**6)
    if resign and isinstance(doc, dict):
        doc = with_digest(doc)
    (out / "manifest.json").write_text(json.dumps(doc))
    try:
        PlaceMap.load(out)
    except OreosError as exc:
        assert "\n" not in str(exc) and str(out) in str(exc), str(exc)
    assert_clean_cli(runner.invoke(app, ["localize", str(out), str(map_setup["query"]), "--json"]), reports_scans=True)


@FEW
@given(data=st.data())
def test_mutated_manifest_bytes(map_setup, work, data):
    out = fresh_copy(map_setup["map"], work / "map_bytes")
    raw = (out / "manifest.json").read_bytes()
    (out / "manifest.json").write_bytes(data.draw(mutations(raw, ".json")))
    assert_clean_cli(runner.invoke(app, ["localize", str(out), str(map_setup["query"]), "--json"]), reports_scans=True)


# ------------------------------------------------------------------ weights
def split_safetensors(data: bytes) -> tuple[dict[str, Any], bytes]:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8: 8 + n]), data[8 + n:]


@FUZZ
@given(data=st.data(), part=st.sampled_from(["header", "sidecar", "bytes"]))
def test_mutated_weights(map_setup, work, data, part):
    import hashlib

    folder = work / "weights"
    folder.mkdir(exist_ok=True)
    st_path, js_path = folder / "w.safetensors", folder / "w.json"
    raw = map_setup["weights"].read_bytes()
    info = json.loads(map_setup["weights"].with_suffix(".json").read_text())
    if part == "header":
        header, body = split_safetensors(raw)
        text = json.dumps(mutate_json(data.draw, header, 70)).encode()
        raw = struct.pack("<Q", len(text)) + text + body
    elif part == "bytes":
        raw = data.draw(mutations(raw, ".safetensors"))
    info["weights_sha256"] = hashlib.sha256(raw).hexdigest()
    if part == "sidecar":
        info = mutate_json(data.draw, info, 70)
    st_path.write_bytes(raw)
    js_path.write_text(json.dumps(info))
    try:
        model = load_weights(st_path)
    except OreosError as exc:
        msg = str(exc)
        assert "\n" not in msg and ("w.safetensors" in msg or "w.json" in msg), msg
        return
    assert model.config.arch in ("oreos", "oreos-eq", "locnet")


# ------------------------------------------------------------------ CLI on scans
@FEW
@given(data=st.data(), kind=st.sampled_from(KINDS))
def test_cli_project_and_localize_on_mutated_scans(scans, map_setup, work, data, kind):
    src = scans[kind]
    path = work / ("velodyne_sync" if kind == "nclt" else "") / f"c{src.suffix}"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(data.draw(mutations(src.read_bytes(), src.suffix)))
    result = runner.invoke(app, ["project", str(path), "--out", str(work / "img.npy")])
    assert_clean_cli(result)
    assert result.exit_code in (0, 1)
    assert_clean_cli(runner.invoke(app, ["localize", str(map_setup["map"]), str(path), "--json"]), reports_scans=True)


# ------------------------------------------------------------------ header fields at extreme values (issue 29)
EXTREMES = [10**26, 2**63, 2**31, -2, 0, 2**64, 2**63 - 1, 2**32, 2**31 - 1, -1, 1, 3]
"""Hypothesis tries the first ones most: the values that found bugs first."""
FIELDS = {".pcd": (b"POINTS", b"COUNT", b"WIDTH", b"HEIGHT", b"SIZE"), ".ply": (b"element",)}


@st.composite
def extreme_headers(draw: Any, data: bytes, suffix: str) -> bytes:
    """``data`` with numbers of its header (PCD WIDTH/HEIGHT/POINTS/COUNT/SIZE, a PLY element count, the .npy
    shape and dtype) set to extreme values: negative, 0, 2**31, 2**63, 10**26 and their neighbours; PCD's
    WIDTH and POINTS at times together, a header consistent in itself that only the file's size belies."""
    big = st.sampled_from(EXTREMES)
    if suffix == ".npy":
        shape = tuple(draw(st.lists(big, min_size=2, max_size=3)))
        descr = draw(st.sampled_from(["<f4", "<f8", "<i2", "|u1", "|V0", "<U0", "|S0"]))
        header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape!r}, }}".encode()
        header = header.ljust(118 if len(header) < 118 else len(header) + 64 - (len(header) + 11) % 64) + b"\n"
        body = data[data.index(b"\n", 10) + 1:]
        return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + body
    end = data.index(b"end_header\n" if suffix == ".ply" else b"\nDATA") + 1
    lines = data[:end].split(b"\n")
    for _ in range(draw(st.integers(1, 3))):
        at = [k for f in FIELDS[suffix] for k, line in enumerate(lines) if line.startswith(f)]
        k = draw(st.sampled_from(at))
        words = lines[k].split(b" ")
        value = str(draw(big)).encode()
        if words[0] in (b"WIDTH", b"POINTS") and draw(st.booleans()):
            lines = [b"HEIGHT 1" if ln.startswith(b"HEIGHT") else ln.split(b" ")[0] + b" " + value
                     if ln.startswith((b"WIDTH", b"POINTS")) else ln for ln in lines]
            continue
        words[draw(st.integers(len(words) - 1 if suffix == ".ply" else 1, len(words) - 1))] = value
        lines[k] = b" ".join(words)
    return b"\n".join(lines) + data[end:]


HEADER_KINDS = ["pcd-bin", "pcd-ascii", "ply-bin", "ply-ascii", "npy", "npy-f8"]


@FUZZ
@given(data=st.data(), kind=st.sampled_from(HEADER_KINDS), min_points=st.sampled_from([1, 100]))
def test_scan_headers_at_extreme_values(scans, work, data, kind, min_points):
    src = scans[kind]
    path = work / f"x{src.suffix}"
    path.write_bytes(data.draw(extreme_headers(src.read_bytes(), src.suffix)))
    check_read(path, min_points)


@FEW
@given(data=st.data(), kind=st.sampled_from(HEADER_KINDS))
def test_cli_project_and_sensor_detect_on_extreme_headers(scans, work, data, kind):
    src = scans[kind]
    path = work / f"xc{src.suffix}"
    path.write_bytes(data.draw(extreme_headers(src.read_bytes(), src.suffix)))
    result = runner.invoke(app, ["project", str(path), "--out", str(work / "img.npy")])
    assert_clean_cli(result)
    assert result.exit_code in (0, 1)
    result = runner.invoke(app, ["sensor", "detect", str(path)])
    assert_clean_cli(result)
    assert result.exit_code in (0, 1)


# ------------------------------------------------------------------ not UTF-8, every text format (issue 29)
EYE_LINE = "1 0 0 0 0 1 0 0 0 0 1 0\n"
TEXTS: dict[str, tuple[str, str, str]] = {
    # name: (file name, a valid text, the reader)
    "kitti-poses": ("00.txt", EYE_LINE * 3, "oreos.datasets.kitti:read_kitti_poses"),
    "kitti-calib": ("calib.txt", "P0: " + EYE_LINE + "Tr: " + EYE_LINE, "oreos.datasets.kitti:read_calib_tr"),
    "kitti-times": ("times.txt", "0.0\n0.1\n0.2\n", "oreos.datasets.kitti:read_times"),
    "folder-poses": ("poses.txt", "# poses\n" + EYE_LINE * 3, "oreos.datasets.folder:read_poses_file"),
    "tum": ("poses.tum", "# t x y z qx qy qz qw\n" + "0.5 1 2 3 0 0 0 1\n" * 3,
            "oreos.datasets.folder:read_poses_file"),
    "nclt-groundtruth": ("groundtruth_s.csv", "1,0,0,0,0,0,0\n2,1,0,0,0,0,0.1\n",
                         "oreos.datasets.nclt:read_nclt_groundtruth"),
    "sensor-yaml": ("s.yaml", "name: s\nrows: 16\ncols: 512\nfov_up_deg: 15\nfov_down_deg: -15\nmax_range_m: 90\n",
                    "oreos.sensors.file:load_sensor_file"),
    "train-yaml": ("t.yaml", "epochs: 2\nbatch_size: 4\n", "oreos.training.trainer:load_config"),
}
LINE_NUMBERED = {"kitti-poses", "kitti-calib", "kitti-times", "folder-poses", "tum", "nclt-groundtruth"}
BAD_UTF8 = [b"\xe9", b"\xff", b"\xfe\xff", b"\xc3", b"\xc3(", b"\x80", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80",
            b"\xc0\xaf"]


def reader_of(kind: str) -> Any:
    import importlib

    module, func = TEXTS[kind][2].split(":")
    return getattr(importlib.import_module(module), func)


@pytest.mark.parametrize("kind", sorted(TEXTS))
def test_text_formats_read_their_valid_text(work, kind):
    name, text, _ = TEXTS[kind]
    (work / name).write_text(text)
    reader_of(kind)(work / name)


@FUZZ
@given(data=st.data(), kind=st.sampled_from(sorted(TEXTS)))
def test_text_files_that_are_not_utf8(work, data, kind):
    """Bytes that are no UTF-8 anywhere in the file: one OreosError line naming it (and the line, where
    the format has lines of numbers), never a UnicodeDecodeError."""
    name, text, _ = TEXTS[kind]
    raw = text.encode()
    at = data.draw(st.integers(0, len(raw)))
    line = raw[:at].count(b"\n") + 1
    path = work / name
    path.write_bytes(raw[:at] + data.draw(st.sampled_from(BAD_UTF8)) + raw[at:])
    with pytest.raises(OreosError) as info:
        reader_of(kind)(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg, msg
    if kind in LINE_NUMBERED:
        assert f"not UTF-8 text at line {line} " in msg, msg
