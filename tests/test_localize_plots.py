"""`oreos localize --plot DIR` (a picture per scan, the batch on the map), folders of scans as queries, and the
hint naming the preset a scan of another sensor fits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from localize_helpers import street_map_with_queries
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.storage.outputs import MARKER

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return street_map_with_queries(tmp_path_factory.mktemp("plots"))


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_plot_writes_a_picture_per_scan_and_the_trajectory(setup):
    plot = setup["root"] / "pics"
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"]), "--plot", str(plot), "--json"])
    assert r.exit_code == 1, r.output  # one file unreadable
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert [row["scan"].rsplit("/", 1)[1] for row in rows] == ["a_turned.bin", "b_broken.bin"]  # the folder's scans
    assert rows[0]["success"] is True
    names = sorted(p.name for p in plot.iterdir())
    assert names == [MARKER, "0000_a_turned.bin.png", "0001_b_broken.bin.png", "trajectory.png"]
    for name in names[1:]:
        w, h = _png_size((plot / name).read_bytes())
        assert w >= 600 and h >= 600
    assert json.loads((plot / MARKER).read_text())["kind"] == "plots"
    # the same run again replaces the folder whole; a folder of the user's files is refused before any work
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--plot", str(plot)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in plot.iterdir()) == [MARKER, "0000_a_turned.bin.png"]  # one scan: no trajectory
    mine = setup["root"] / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--plot", str(mine)])
    assert r.exit_code == 1 and "error:" in r.output and "notes.txt" in r.output
    assert (mine / "notes.txt").read_text() == "keep me" and len(list(mine.iterdir())) == 1
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"),
                            "--plot", str(setup["map"])])
    assert r.exit_code == 1 and "the input" in r.output


def test_scan_figure_titles_say_the_verdict():
    from oreos.localization.result import LocalizationResult
    from oreos.plots.localization import picture_name, scan_figure, verdict

    ok = LocalizationResult(True, "ok", x_m=1.0, y_m=2.0, yaw_deg=30.0, T_world_scan=np.eye(4), fitness=0.9,
                            icp_tries=1)
    bad = LocalizationResult(False, "scan does not fit", status="other_sensor")
    assert verdict(ok) == "localized" and verdict(bad) == "not localized (other sensor)"
    pts = np.random.default_rng(0).uniform(-20, 20, (500, 4)).astype(np.float32)
    assert scan_figure("q", ok, pts, None)[:8] == PNG
    assert scan_figure("q", bad, None, None)[:8] == PNG  # nothing to draw but the verdict
    assert picture_name(3, "drive.bag#17") == "0003_drive.bag_17.png"


def test_localize_of_a_kitti_sequence_folder_and_an_empty_folder(setup, tmp_path):
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["seq"]), "--json"])
    assert r.exit_code in (0, 3), r.output
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert [row["scan"].rsplit("/", 1)[1] for row in rows] == [f"{i:06d}.bin" for i in range(4)]
    assert rows[0]["time_s"] is not None  # KITTI times.txt found for the sequence's scans
    r = runner.invoke(app, ["localize", str(setup["map"]), str(tmp_path), str(setup["seq"] / "velodyne/000001.bin")])
    assert r.exit_code == 1 and "is a folder, not a scan file" in r.output and "Traceback" not in r.output
    assert "2 scans: 1 localized, 0 not localized, 1 unreadable" in r.output  # the run went on


def test_a_scan_of_another_sensor_gets_the_preset_that_fits(setup, shared_data):
    scan = shared_data / "hdl32_pair/251370668.pcd"
    r = runner.invoke(app, ["localize", str(setup["map"]), str(scan)])
    assert r.exit_code == 3, r.output
    assert "other sensor" in r.output
    assert "preset hdl32 fits (--sensor hdl32)" in r.output
