"""`oreos build-map` and `oreos localize`: a KITTI-layout street on disk, a tiny oreos-eq, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from localize_helpers import StreetDataset, street_kitti_and_tiny_eq, street_world
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.geometry import rotate_points_yaw, wrap_deg, yaw_deg_of

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A 4-place street in KITTI layout and an untrained (but exactly yaw-equivariant) tiny oreos-eq."""
    root = tmp_path_factory.mktemp("cli")
    ds, seq, weights = street_kitti_and_tiny_eq(root)
    # queries: map scan 2 turned by 90 deg (exactly 225 columns), a broken file, a missing one
    good = root / "good.bin"
    rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32).tofile(good)
    broken = root / "broken.bin"
    broken.write_bytes(b"\x01\x02\x03")
    elsewhere = root / "elsewhere.bin"  # a street the map does not hold: read, but not verified
    StreetDataset(street_world(seed=5), n=3, step_m=15.0).read_points(1).astype(np.float32).tofile(elsewhere)
    return {"root": root, "seq": seq, "weights": weights, "ds": ds, "good": good, "broken": broken,
            "elsewhere": elsewhere}


@pytest.fixture(scope="module")
def map_dir(setup):
    out = setup["root"] / "map"
    r = runner.invoke(app, ["build-map", str(setup["seq"]), "--every-m", "0", "--weights", str(setup["weights"]),
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "4 places" in r.output and str(out) in r.output
    return out


def test_build_map_writes_a_loadable_map(map_dir):
    manifest = json.loads((map_dir / "manifest.json").read_text())
    assert manifest["num_places"] == 4 and manifest["model"]["arch"] == "oreos-eq"
    assert manifest["model"]["weights_source"].endswith("tiny_eq.safetensors")


def test_build_map_frames_option(setup):
    out = setup["root"] / "map_frames"
    r = runner.invoke(app, ["build-map", str(setup["seq"]), "--frames", "1-2", "--every-m", "0",
                            "--weights", str(setup["weights"]), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert json.loads((out / "manifest.json").read_text())["num_places"] == 2


def test_localize_json_lines_and_bad_files_go_on(setup, map_dir):
    missing = setup["root"] / "missing.bin"
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), str(setup["broken"]), str(missing),
                            str(setup["good"]), "--json", "--k", "4"])
    # untrained weights: v barely separates the places, so verifying all 4 by ICP is what finds place 2
    assert r.exit_code == 1, r.output  # some files could not be read; all were processed
    lines = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert [d["scan"] for d in lines] == [str(setup["good"]), str(setup["broken"]), str(missing), str(setup["good"])]
    for d in lines:
        for key in ("scan", "x", "y", "yaw_deg", "candidate", "yaw_estimate_deg", "fitness", "success", "timings_ms"):
            assert key in d
    good = lines[0]
    T = setup["ds"].poses[2]
    assert good["success"] is True and good["candidate"] == 2, good
    assert abs(good["x"] - T[0, 3]) < 0.1 and abs(good["y"] - T[1, 3]) < 0.1
    assert abs(wrap_deg(good["yaw_deg"] - (yaw_deg_of(T) - 90.0))) < 0.5  # world frame: the scan was turned by +90
    assert set(good["timings_ms"]) == {"project", "describe", "search", "yaw", "icp", "total"}
    assert lines[1]["success"] is False and "broken.bin" in lines[1]["reason"] and lines[1]["x"] is None
    assert lines[2]["success"] is False and "no such scan file" in lines[2]["reason"]
    assert lines[3] == {**lines[0], "timings_ms": lines[3]["timings_ms"]}


def test_localize_table(setup, map_dir):
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), "--k", "4"])
    assert r.exit_code == 0, r.output
    assert "good.bin" in r.output
    assert r.output.splitlines()[-1].startswith("1 scan: 1 localized, 0 not localized, 0 unreadable; median latency ")


def _table_rows(output: str) -> dict[str, list[str]]:
    """The table's body rows by scan name: their cells, stripped."""
    rows = {}
    for line in output.splitlines():
        cells = [c.strip() for c in line.split("│")[1:-1]]
        if len(cells) == 8:
            rows.setdefault(cells[0], cells)
    return rows


def test_localize_table_goes_on_after_a_bad_file(setup, map_dir):
    """good, bad, good: the table shows all three, the bad one as '-' with its status; one unreadable line; exit 1."""
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), str(setup["broken"]), str(setup["good"]),
                            "--k", "4"])
    assert r.exit_code == 1, r.output
    body = [ln for ln in r.stdout.splitlines() if ln.startswith("│")]
    assert [ln.split("│")[1].strip() for ln in body] == ["good.bin", "broken.bin", "good.bin"]
    rows = _table_rows(r.stdout)
    assert rows["broken.bin"][1:6] == ["-"] * 5 and rows["broken.bin"][6] == "unreadable"
    assert rows["good.bin"][6] == "ok" and rows["good.bin"][4] == "2"
    errors = [ln for ln in r.output.splitlines() if ln.startswith("unreadable:")]
    assert len(errors) == 1 and "broken.bin: size 3 bytes" in errors[0]
    assert "3 scans: 2 localized, 0 not localized, 1 unreadable; median latency" in r.output


def test_localize_not_verified_shows_no_pose(setup, map_dir):
    """A scan of another street: read but not verified -> '-' in the table, null in the JSON, exit 3."""
    args = ["localize", str(map_dir), str(setup["good"]), str(setup["elsewhere"]), "--k", "4"]
    r = runner.invoke(app, [*args, "--json"])
    assert r.exit_code == 3, r.output
    good, other = (json.loads(line) for line in r.stdout.splitlines())
    assert good["success"] is True and good["best_guess"] is None
    assert other["success"] is False and other["status"] == "not_verified", other
    assert [other[k] for k in ("x", "y", "yaw_deg", "yaw_estimate_deg")] == [None] * 4 and other["candidate"] == -1
    guess = other["best_guess"]
    assert set(guess) >= {"x", "y", "yaw_deg", "candidate", "fitness"} and guess["x"] is not None
    assert guess["fitness"] == other["fitness"] < 0.4
    t = runner.invoke(app, args)
    assert t.exit_code == 3, t.output
    row = _table_rows(t.stdout)["elsewhere.bin"]
    assert row[1:5] == ["-"] * 4 and row[6] == "not verified" and row[5] == f"{guess['fitness']:.2f}"
    assert f"{guess['x']:.2f}" not in t.stdout and f"{guess['y']:.2f}" not in t.stdout
    assert "not localized:" in t.output and "no candidate verified" in t.output
    assert "2 scans: 1 localized, 1 not localized, 0 unreadable" in t.output


def test_localize_json_lines_fit_the_one_schema_with_pose_time_and_startup(setup, map_dir):
    """Every line (ok, unreadable, not verified) is a line of docs/result.schema.json; the start-up (model, map,
    warm-up) is its own field and in the summary, not the first scan's ms (issue 26)."""
    from test_result_schema import check_line

    frame2 = setup["seq"] / "velodyne" / "000002.bin"  # in its KITTI layout: a time from times.txt
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), str(frame2), str(setup["broken"]),
                            str(setup["root"] / "missing.bin"), str(setup["elsewhere"]), "--json", "--k", "4"])
    assert r.exit_code == 1, r.output
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert [d["status"] for d in lines] == ["ok", "ok", "unreadable", "unreadable", "not_verified"]
    for d in lines:
        check_line(d)
    good, frame = lines[0], lines[1]
    T = np.asarray(good["T_world_scan"])
    assert T.shape == (4, 4) and np.allclose(T[:2, 3], [good["x"], good["y"]], atol=1e-4)
    assert abs(wrap_deg(yaw_deg_of(T) - good["yaw_deg"])) < 1e-3
    assert good["time_s"] is None and frame["time_s"] == setup["ds"].times_s[2] == 2.0
    assert all(d["T_world_scan"] is None for d in lines[2:])
    startups = {d["startup_ms"] for d in lines}
    assert len(startups) == 1 and startups.pop() > 0
    summary = r.stderr.strip().splitlines()[-1]
    assert f"start-up {lines[0]['startup_ms']:.0f} ms (model, map, warm-up; not in the latency)" in summary, summary


def test_a_single_scan_is_timed_after_the_warm_up_and_the_start_up_is_said_apart(setup, map_dir, monkeypatch):
    """One scan's ms is its localization, not the run's cold start: the warm-up runs before it, and the
    summary gives the start-up (model, map, warm-up) on its own (issue 26)."""
    from oreos.localization.localizer import Localizer

    calls: list[str] = []
    real_warm_up, real_localize = Localizer.warm_up, Localizer.localize
    monkeypatch.setattr(Localizer, "warm_up", lambda self: calls.append("warm_up") or real_warm_up(self))
    monkeypatch.setattr(Localizer, "localize",
                        lambda self, points, k=None: calls.append("localize") or real_localize(self, points, k))
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"])])
    assert r.exit_code == 0, r.output
    assert calls == ["warm_up", "localize"]
    ms = _table_rows(r.stdout)["good.bin"][7]
    summary = r.stderr.strip().splitlines()[-1]
    assert summary.startswith(f"1 scan: 1 localized, 0 not localized, 0 unreadable; median latency {ms} ms; start-up ")
    assert summary.endswith(" ms (model, map, warm-up; not in the latency)"), summary


def test_warm_up_prepares_no_place_and_changes_no_result(setup, map_dir):
    from oreos.io.readers import read_scan
    from oreos.localization.localizer import Localizer, LocalizerConfig

    points = read_scan(setup["good"])
    cold = Localizer.load(map_dir, config=LocalizerConfig(k=4)).localize(points)
    loc = Localizer.load(map_dir, config=LocalizerConfig(k=4))
    assert loc.warm_up() > 0 and len(loc._targets) == 0 and loc.cache_bytes == 0  # no map place touched
    warm = loc.localize(points)
    assert cold.success and warm.success
    assert (warm.candidate, warm.x_m, warm.y_m, warm.yaw_deg) == (cold.candidate, cold.x_m, cold.y_m, cold.yaw_deg)


def test_localize_reports_every_kind_of_bad_file_in_place(setup, map_dir, tmp_path, monkeypatch):
    """Missing, malformed, a folder, a file the reader cannot open (OSError): all reported, the run goes on."""
    import oreos.io.readers as readers

    real = readers.read_scan

    def read_scan(path, **kwargs):
        if str(path).endswith("locked.bin"):
            raise PermissionError(13, "Permission denied", str(path))
        return real(path, **kwargs)

    monkeypatch.setattr(readers, "read_scan", read_scan)
    (tmp_path / "folder.bin").mkdir()
    bad = [tmp_path / "missing.bin", setup["broken"], tmp_path / "folder.bin", tmp_path / "locked.bin"]
    r = runner.invoke(app, ["localize", str(map_dir), *map(str, bad), str(setup["good"]), "--json", "--k", "4"])
    assert r.exit_code == 1, r.output
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert [d["scan"] for d in lines] == [*map(str, bad), str(setup["good"])]
    for d in lines[:-1]:
        assert d["success"] is False and d["status"] == "unreadable" and d["x"] is None, d
        assert d["reason"].startswith("cannot read scan: ") and d["scan"] in d["reason"], d
    assert lines[3]["reason"].endswith("locked.bin: Permission denied")
    assert lines[-1]["success"] is True
    assert "5 scans: 1 localized, 0 not localized, 4 unreadable" in r.output


def test_localize_help_documents_the_exit_status():
    r = runner.invoke(app, ["localize", "--help"])
    assert r.exit_code == 0
    text = " ".join(r.output.split())
    assert "0 every scan localized" in text and "3 every file read but some scan not localized" in text
    assert "1 some file could not be read" in text


def test_localize_unreadable_map_is_one_line_error(setup, tmp_path):
    r = runner.invoke(app, ["localize", str(tmp_path / "nomap"), str(setup["good"])])
    assert r.exit_code == 1
    assert "error:" in r.output and "no such map folder" in r.output
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "manifest.json").write_text("[]")
    r = runner.invoke(app, ["localize", str(tmp_path / "m"), str(setup["good"])])
    assert r.exit_code == 1 and "not an oreos place map" in r.output


def test_localize_with_other_weights_is_refused(setup, map_dir, tmp_path):
    import torch

    from oreos.models.base import ModelConfig
    from oreos.models.registry import build_model
    from oreos.models.weights import save_weights

    torch.manual_seed(1)
    cfg = ModelConfig(arch="oreos-eq", place_dim=32, orient_dim=8,
                      extra={"trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 32, "orient_hidden": 8})
    other, _ = save_weights(build_model(cfg), tmp_path / "other")
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), "--weights", str(other)])
    assert r.exit_code == 1 and "built with other weights" in r.output


def test_build_map_without_poses_is_an_error(setup, tmp_path):
    seq = tmp_path / "sequences" / "07"
    (seq / "velodyne").mkdir(parents=True)
    setup["ds"].read_points(0).astype(np.float32).tofile(seq / "velodyne" / "000000.bin")
    r = runner.invoke(app, ["build-map", str(seq), "--weights", str(setup["weights"]), "--out", str(tmp_path / "m")])
    assert r.exit_code == 1 and "has no poses" in r.output


def test_localize_scan_of_another_sensor(setup, map_dir, shared_data):
    """A real NCLT HDL-32E scan against an HDL-64E map: reported, not localized."""
    nclt = shared_data / "nclt" / "2012-01-15" / "velodyne_sync" / "1326652795280148.bin"
    r = runner.invoke(app, ["localize", str(map_dir), str(nclt), "--json"])
    assert r.exit_code == 3, r.output  # read, not localized
    d = json.loads(r.stdout.splitlines()[0])
    assert d["success"] is False and "does not fit the map's sensor 'hdl64'" in d["reason"] and d["x"] is None
    # its rows pass (an HDL-32E fills them all); the fill check fails and the message says so, with both numbers
    assert d["status"] == "other_sensor" and "image rows" not in d["reason"], d["reason"]
    assert "% of the image pixels, fewer than the " in d["reason"] and "% the map's scans fill" in d["reason"]


def test_localize_with_approximate_index(setup, map_dir):
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), "--json", "--k", "4", "--index", "hnsw"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout.splitlines()[0])["candidate"] == 2
    r = runner.invoke(app, ["localize", str(map_dir), str(setup["good"]), "--index", "kdtree"])
    assert r.exit_code == 1 and "index kind 'kdtree' unknown" in r.output


def test_demo_figures(tmp_path):
    from oreos.cli.demo import _plots

    map_xy = np.c_[np.cos(np.linspace(0, 6, 20)), np.sin(np.linspace(0, 6, 20))] * 30
    rows = [{"gt_x": float(x), "gt_y": float(y), "candidate": i, "heading_deg": 18.0 * i, "place_ok": i % 3 > 0,
             "outcome": ("correct", "wrong", "failed")[i % 3]} for i, (x, y) in enumerate(map_xy)]
    traj, rec = _plots(tmp_path, map_xy, rows)
    for p in (traj, rec):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
