"""`oreos map info / verify / add / remove / merge / index / show` on a KITTI-layout street and a tiny oreos-eq."""

from __future__ import annotations

import json

import numpy as np
import pytest
from localize_helpers import street_kitti_and_tiny_eq
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.map.place_map import PlaceMap

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("mapcli")
    ds, seq, weights = street_kitti_and_tiny_eq(root)
    out = root / "map"
    r = runner.invoke(app, ["build-map", str(seq), "--frames", "0-1", "--every-m", "0", "--weights", str(weights),
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    return {"root": root, "seq": seq, "weights": weights, "map": out, "ds": ds}


def invoke(*args: str):
    return runner.invoke(app, ["map", *map(str, args)])


def test_info_and_verify(setup):
    r = invoke("info", setup["map"])
    assert r.exit_code == 0, r.output
    assert "2 places in 1 session(s)" in r.output and "hdl64" in r.output and "oreos-eq" in r.output
    assert "index   exact" in r.output and "kB a place" in r.output
    r = invoke("verify", setup["map"])
    assert r.exit_code == 0 and "ok, 2 places" in r.output, r.output


def test_verify_names_a_corrupt_file(setup, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(setup["map"], bad)
    data = bytearray((bad / "w.npy").read_bytes())
    data[-3] ^= 0x5A
    (bad / "w.npy").write_bytes(bytes(data))
    assert invoke("info", bad).exit_code == 0  # the cheap check does not read w
    r = invoke("verify", bad)
    assert r.exit_code == 1 and "error:" in r.output and "w.npy: checksum mismatch" in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_add_remove_and_show_a_session(setup, tmp_path):
    import shutil

    m = tmp_path / "map"
    shutil.copytree(setup["map"], m)
    r = invoke("add", m, setup["seq"], "--frames", "2-3", "--every-m", "0", "--name", "later",
               "--weights", setup["weights"])
    assert r.exit_code == 0, r.output
    assert "added 2 places as session 1" in r.output and "4 places in 2 sessions" in r.output
    pm = PlaceMap.load(m, verify=True)
    np.testing.assert_array_equal(np.asarray(pm.frame_ids), [0, 1, 2, 3])
    np.testing.assert_allclose(np.asarray(pm.poses), setup["ds"].poses, atol=1e-9)
    r = invoke("info", m)
    assert "session   1          2 places  later" in r.output, r.output
    r = runner.invoke(app, ["localize", str(m), str(setup["seq"] / "velodyne" / "000003.bin"), "--json"])
    row = json.loads(r.output.strip().splitlines()[0])
    assert row["success"] and row["candidate_frame_id"] == 3, row
    png = tmp_path / "traj.png"
    r = invoke("show", m, "--out", png)
    assert r.exit_code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", r.output
    assert invoke("show", m, "--out", png).exit_code == 1  # no silent overwrite
    r = invoke("remove", m, "--session", 0)
    assert r.exit_code == 0 and "2 places left in 1 session" in r.output, r.output
    np.testing.assert_array_equal(np.asarray(PlaceMap.load(m).frame_ids), [2, 3])
    r = invoke("remove", m, "--session", 7)
    assert r.exit_code == 1 and "has no session 7" in r.output


def test_merge_and_index(setup, tmp_path):
    other = tmp_path / "other"
    r = runner.invoke(app, ["build-map", str(setup["seq"]), "--frames", "3", "--every-m", "0",
                            "--weights", str(setup["weights"]), "--out", str(other)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "merged"
    r = invoke("merge", setup["map"], other, "--out", out)
    assert r.exit_code == 0 and "3 places in 2 sessions" in r.output, r.output
    r = invoke("index", out, "--kind", "hnsw")
    assert r.exit_code == 0 and "hnsw" in r.output, r.output
    assert json.loads((out / "manifest.json").read_text())["index"]["kind"] == "hnsw"
    assert invoke("verify", out).exit_code == 0
    r = invoke("merge", setup["map"], other, "--out", setup["root"])  # a folder with files oreos did not make
    assert r.exit_code == 1 and "error:" in r.output
