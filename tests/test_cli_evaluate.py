"""`oreos evaluate` end to end on a tiny two-session world written in the KITTI layout."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from eval_world import WorldDataset, box_world, write_kitti_layout
from oreos.cli.main import app

runner = CliRunner()


def test_evaluate_two_sessions_scancontext(tmp_path):
    world = box_world(1)
    a = WorldDataset(world, np.c_[np.arange(-30, 31, 4.0), np.zeros(16), np.zeros(16)], "a")
    b = WorldDataset(world, np.c_[np.arange(-27, 28, 9.0) + 0.2, np.full(7, 0.4), np.full(7, -20.0)], "b")
    seqs = write_kitti_layout(tmp_path / "world", [a, b])
    out = tmp_path / "eval"
    r = runner.invoke(app, ["evaluate", str(tmp_path / "world"), "--methods", "scancontext", "--out", str(out),
                            "--rotation-step", "90", "--queries", "4", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout[r.stdout.index("{"):])
    m = data["datasets"][0]["methods"]["scancontext"]
    assert data["datasets"][0]["queries"] == 4
    assert m["localization_recall_vs_rotation"] == [1.0, 1.0, 1.0]
    assert json.loads((out / "results.json").read_text())["datasets"][0]["methods"]["scancontext"]["yaw"]["estimate_fraction"] == 1.0
    assert (out / "results.md").read_text().startswith("# oreos evaluate")
    assert len(list(out.glob("*.png"))) == 3
    # the same sessions named explicitly give the same numbers
    r2 = runner.invoke(app, ["evaluate", f"{seqs[0]},{seqs[1]}", "--methods", "scancontext", "--out", str(out),
                             "--rotation-step", "90", "--queries", "4", "--json"])
    assert r2.exit_code == 0, r2.output
    m2 = json.loads(r2.stdout[r2.stdout.index("{"):])["datasets"][0]["methods"]["scancontext"]
    assert m2["recall_at_k_mean"] == m["recall_at_k_mean"]


def test_evaluate_bad_arguments_are_one_line_errors(tmp_path):
    r = runner.invoke(app, ["evaluate", str(tmp_path), "--methods", "oreos,bogus", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "unknown method(s) bogus" in r.output
    r = runner.invoke(app, ["evaluate", str(tmp_path / "missing"), "--methods", "scancontext", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "no such data folder" in r.output
    r = runner.invoke(app, ["evaluate", str(tmp_path), "--methods", "scancontext", "--out", str(tmp_path / "o"),
                            "--rotation-step", "0"])
    assert r.exit_code == 1 and "--rotation-step" in r.output


def test_fpfh_subset_mask_picks_spread_queries_at_rotation_multiples():
    from oreos.cli.evaluate import _subset_mask

    rot = np.arange(0.0, 181.0, 10.0)
    mask = _subset_mask(len(rot), 9, rot, 3, 60.0)
    assert mask.shape == (19, 9)
    assert np.flatnonzero(mask.any(axis=1)).tolist() == [0, 6, 12, 18]
    assert np.flatnonzero(mask.any(axis=0)).tolist() == [0, 4, 8]
    assert mask.sum() == 12
    assert not _subset_mask(len(rot), 9, rot, 0, 60.0).any()


def test_default_methods_are_those_that_run_here_and_every_rotation_is_printed(tmp_path, monkeypatch):
    import oreos.baselines.fpfh as fpfh
    from oreos.errors import ConfigError

    def no_open3d():
        raise ConfigError("method 'fpfh' needs Open3D")

    monkeypatch.setattr(fpfh, "require_open3d", no_open3d)
    world = box_world(1)
    a = WorldDataset(world, np.c_[np.arange(-30, 31, 4.0), np.zeros(16), np.zeros(16)], "a")
    b = WorldDataset(world, np.c_[np.arange(-27, 28, 9.0) + 0.2, np.full(7, 0.4), np.full(7, -20.0)], "b")
    write_kitti_layout(tmp_path / "world", [a, b])
    out = tmp_path / "eval"
    r = runner.invoke(app, ["evaluate", str(tmp_path / "world"), "--out", str(out), "--queries", "2",
                            "--rotation-step", "45"])
    assert r.exit_code == 0, r.output
    skipped = [ln for ln in r.output.splitlines() if ln.startswith("skipped:")]
    assert skipped == ["skipped: fpfh (needs Open3D: pip install '.[baselines]'); name the methods with --methods"]
    data = json.loads((out / "results.json").read_text())
    assert set(data["datasets"][0]["methods"]) == {"oreos", "oreos-eq", "locnet", "locnet++", "scancontext"}
    md = (out / "results.md").read_text()
    # the localization table has a column for every rotation its mean averages over (45 and 135 too)
    assert "| method | 0 | 45 | 90 | 135 | 180 | mean | max - min |" in md
    sc = data["datasets"][0]["methods"]["scancontext"]
    cells = next(ln for ln in md.splitlines() if ln.startswith("| scancontext | ")).split("|")[2:7]
    assert [c.strip() for c in cells] == [f"{100 * v:.1f}" for v in sc["localization_recall_vs_rotation"]]
    assert "Why `oreos demo` reports more on the same world" in md


def test_a_sequence_without_queries_says_which_map_split_would_give_some(tmp_path):
    world = box_world(2)
    # out along x (t = 0..4 s) and back 0.5 m aside (t = 5..9 s): all within the default 170 s map
    xs = np.r_[np.arange(0.0, 25.0, 5.0), np.arange(20.0, -1.0, -5.0)]
    ys = np.r_[np.zeros(5), np.full(5, 0.5)]
    ds = WorldDataset(world, np.c_[xs, ys, np.r_[np.zeros(5), np.full(5, 180.0)]], "seq")
    seq = write_kitti_layout(tmp_path / "w", [ds])[0]
    r = runner.invoke(app, ["evaluate", str(seq), "--methods", "scancontext", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1
    assert ("no query has a map place within 1.5 m: 10 frames at 0.0-9.0 s, 10 of them in the first --map-split "
            "170 s (the map) and 0 left as queries; --map-split 4.5 gives 5 queries with a map place (5 map frames)"
            ) in " ".join(r.output.split())
    r = runner.invoke(app, ["evaluate", str(seq), "--methods", "scancontext", "--out", str(tmp_path / "o"),
                            "--map-split", "4.5", "--rotation-step", "180"])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "o" / "results.json").read_text())["datasets"][0]["queries"] == 5
