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
    assert "2 places in 1 session," in r.output and "hdl64" in r.output and "oreos-eq" in r.output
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


# ------------------------------------------------------------------ merging maps of one world frame (issue 26)
@pytest.fixture(scope="module")
def elsewhere(setup):
    """The same street in another KITTI tree: another dataset, so another world frame as far as oreos knows."""
    import shutil

    other = setup["root"] / "elsewhere" / "sequences" / "00"
    shutil.copytree(setup["seq"], other)
    shutil.copytree(setup["seq"].parent.parent / "poses", other.parent.parent / "poses")
    out = setup["root"] / "map_elsewhere"
    r = runner.invoke(app, ["build-map", str(other), "--frames", "2-3", "--every-m", "0", "--weights",
                            str(setup["weights"]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return {"seq": other, "map": out}


def test_a_map_records_its_world_frame(setup, elsewhere):
    frame = json.loads((setup["map"] / "manifest.json").read_text())["build"]["world_frame"]
    assert frame == {"dataset": str(setup["seq"].resolve()), "poses": None}
    other = json.loads((elsewhere["map"] / "manifest.json").read_text())["build"]["world_frame"]
    assert other == {"dataset": str(elsewhere["seq"].resolve()), "poses": None}
    r = invoke("info", setup["map"])
    assert f"world   the poses of {setup['seq'].resolve()}" in r.output, r.output


def test_merge_refuses_maps_of_unrelated_world_frames(setup, elsewhere, tmp_path):
    out = tmp_path / "ab"
    r = invoke("merge", setup["map"], elsewhere["map"], "--out", out)
    errors = [line for line in r.output.splitlines() if line.startswith("error:")]
    assert r.exit_code == 1 and len(errors) == 1 and "Traceback" not in r.output, r.output
    assert errors[0].startswith(f"error: {elsewhere['map']}: its world frame may not be {setup['map']}'s")
    assert "--same-frame" in errors[0] and "--transform" in errors[0] and str(elsewhere["seq"].resolve()) in errors[0]
    assert not out.exists()
    r = invoke("merge", setup["map"], elsewhere["map"], "--out", out, "--same-frame", "--transform", "1,2,3")
    assert r.exit_code == 1 and "not both" in r.output and not out.exists()


def test_merge_with_same_frame_keeps_the_poses(setup, elsewhere, tmp_path):
    out = tmp_path / "ab"
    r = invoke("merge", setup["map"], elsewhere["map"], "--out", out, "--same-frame")
    assert r.exit_code == 0 and "4 places in 2 sessions" in r.output, r.output
    np.testing.assert_allclose(np.asarray(PlaceMap.load(out, verify=True).poses), setup["ds"].poses, atol=1e-9)


@pytest.mark.parametrize("as_file", [False, True])
def test_merge_with_a_transform_moves_the_second_maps_poses(setup, elsewhere, tmp_path, as_file):
    out = tmp_path / "ab"
    spec = "10,5,90"
    if as_file:  # the same transform as a 4x4 matrix
        spec = str(tmp_path / "T.txt")
        (tmp_path / "T.txt").write_text("0 -1 0 10\n1 0 0 5\n0 0 1 0\n0 0 0 1\n")
    r = invoke("merge", setup["map"], elsewhere["map"], "--out", out, "--transform", spec)
    assert r.exit_code == 0, r.output
    poses = np.asarray(PlaceMap.load(out, verify=True).poses)
    np.testing.assert_allclose(poses[:2], setup["ds"].poses[:2], atol=1e-9)  # A's places as they were
    b = setup["ds"].poses[2:]  # frames 2, 3 at (10 + 15 i, 0), heading +x, z 1.73
    for T, (x, y, z) in zip(poses[2:], b[:, :3, 3]):  # turned by 90 deg, then moved by (10, 5): (10 - y, 5 + x)
        np.testing.assert_allclose(T[:3, 3], [10.0 - y, 5.0 + x, z], atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-9)
    assert json.loads((out / "manifest.json").read_text())["build"]["world_frame"]["dataset"] == str(
        setup["seq"].resolve())  # the merged map is in A's frame


@pytest.mark.parametrize("spec, says", [("1,2", "neither x,y,yaw_deg nor a file"), ("1,b,3", "three numbers"),
                                        ("nan,0,0", "finite"), ("FILE:1 2 3", "holds 3 numbers"),
                                        ("FILE:2 0 0 0 0 1 0 0 0 0 1 0", "not a rotation"),
                                        ("FILE:1 0 0 0 0 1 0 0 0 0 1 0 1 0 0 1", "last row")])
def test_a_bad_transform_is_one_line(setup, elsewhere, tmp_path, spec, says):
    if spec.startswith("FILE:"):
        (tmp_path / "T.txt").write_text(spec[5:])
        spec = str(tmp_path / "T.txt")
    r = invoke("merge", setup["map"], elsewhere["map"], "--out", tmp_path / "ab", "--transform", spec)
    errors = [line for line in r.output.splitlines() if line.startswith("error:")]
    assert r.exit_code == 1 and len(errors) == 1 and says in errors[0], r.output
    assert not (tmp_path / "ab").exists()


def test_counts_say_one_place_not_one_places():
    from oreos.cli.common import count

    assert count(1, "place") == "1 place" and count(0, "place") == "0 places"
    assert count(1200, "place") == "1,200 places" and count(2, "session") == "2 sessions"
