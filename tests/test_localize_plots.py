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


# --------------------------------------------------------------------------- pictures a user can read (issue 26)
def _texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_candidates_are_named_as_places_and_their_labels_do_not_overlap():
    from oreos.localization.result import LocalizationResult
    from oreos.plots.labels import overlapping
    from oreos.plots.localization import PlacePicture, TruthPicture, scan_plot

    ok = LocalizationResult(True, "ok", x_m=1.0, y_m=0.0, yaw_deg=0.0, T_world_scan=np.eye(4), fitness=0.9,
                            icp_tries=1, candidate=7)
    xy = np.array([[0.0, 0.0], [0.4, 0.1], [0.8, 0.0], [1.2, -0.1], [12.0, 0.0]])  # four within 1.2 m
    place = PlacePicture(np.zeros((0, 3), np.float32), xy, (7, 3, 12, 4, 9))
    pts = np.random.default_rng(0).uniform(-20, 20, (500, 4)).astype(np.float32)
    T_true = np.eye(4)
    T_true[0, 3] = 0.3
    truth = TruthPicture(T_true, 0.3, 0.0, True, "1 m, 5 deg")
    fig, labels = scan_plot("q.bin", ok, pts, place, truth=truth, turn_deg=90.0)
    assert [t.get_text() for t in labels] == ["1: place 7", "2: place 3", "3: place 12", "4: place 4", "5: place 9"]
    assert overlapping(fig, labels) == []
    assert not any("#" in t for t in _texts(fig))  # no frame ids: the table's and the reasons' "place N" only
    title = fig.axes[0].get_title()
    assert "q.bin (turned 90.0 deg): localized" in title and "error 0.30 m, 0.00 deg: right (1 m, 5 deg)" in title
    assert "ground truth" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_the_trajectory_names_every_scan_apart_failures_too():
    from oreos.localization.result import BestGuess, LocalizationResult
    from oreos.plots.labels import overlapping
    from oreos.plots.localization import TruthPicture, trajectory_plot

    def at(x: float) -> np.ndarray:
        T = np.eye(4)
        T[0, 3] = x
        return T

    results, names = [], []
    for i in range(10):  # ten scans 0.5 m apart on a 100 m map: their names would cover each other
        results.append(LocalizationResult(True, "ok", x_m=0.5 * i, y_m=0.0, yaw_deg=0.0, T_world_scan=at(0.5 * i)))
        names.append(f"{i:06d}_r090.pcd")
    guess = BestGuess(6.0, 0.5, 0.0, at(6.0), 0, 0, 0.0, 0.2)
    results += [LocalizationResult(False, "no", status="not_verified", best_guess=guess),
                LocalizationResult(False, "gone", status="unreadable")]
    names += ["tried.bin", "gone.bin"]
    map_xy = np.c_[np.linspace(0, 100, 30), np.zeros(30)]
    fig, labels = trajectory_plot("m", map_xy, names, results)
    assert [t.get_text() for t in labels] == [*names[:10], "tried.bin (not localized)"]
    assert overlapping(fig, labels) == []
    assert "not localized, no pose to draw: gone.bin" in fig.axes[0].get_title()
    truths = [TruthPicture(at(0.5 * i), 0.0, 0.0, True, "1 m, 5 deg") for i in range(10)]
    truths[3] = TruthPicture(at(5.0), 3.5, 1.5, False, "1 m, 5 deg")
    truths[4] = TruthPicture(at(2.0), 0.2, 0.5, True, "1 m, 5 deg")
    truths += [TruthPicture(at(6.5), thresholds="1 m, 5 deg"), TruthPicture(at(7.0), thresholds="1 m, 5 deg")]
    fig, labels = trajectory_plot("m", map_xy, names, results, truths)
    texts = [t.get_text() for t in labels]
    assert "000003_r090.pcd (wrong)" in texts and "gone.bin (not localized)" in texts  # at its truth
    assert len(texts) == 12 and overlapping(fig, labels) == []
    title = fig.axes[0].get_title()
    assert "10 of 12 scans localized, 2 not; 9 right, 1 wrong (1 m, 5 deg)" in title
    assert "error median 0.00 m, 0.00 deg, max 3.50 m, 1.50 deg" in title  # the localized ten's, not the failures'
    ax = fig.axes[0]
    assert "ground truth" in [t.get_text() for t in ax.get_legend().get_texts()]
    errors = [ln for ln in ax.lines if ln.get_color() == "black" and len(ln.get_xdata()) == 2]
    assert len(errors) == 10  # a line from the truth to the pose, for each localized scan
    assert max(abs(ln.get_xdata()[1] - ln.get_xdata()[0]) for ln in errors) == 3.5  # scan 3's, 3.5 m off


def test_plot_with_ground_truth_writes_its_pictures(setup):
    plot = setup["root"] / "pics_gt"
    seq = setup["seq"]
    r = runner.invoke(app, ["localize", str(setup["map"]), str(seq / "velodyne/000001.bin"),
                            str(seq / "velodyne/000002.bin"), "--gt", "auto", "--rotate", "45", "--k", "4",
                            "--plot", str(plot)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in plot.iterdir()) == [MARKER, "0000_000001.bin.png", "0001_000002.bin.png",
                                                      "trajectory.png"]
