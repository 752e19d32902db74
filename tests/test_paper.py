"""The paper mode: its claims' rules by hand, its worlds' seeds, and a tiny end-to-end run whose page is checked
against its own per-query records."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from eval_world import WorldDataset, box_world, write_kitti_layout
from oreos.evaluation import paper_claims as pc
from oreos.evaluation.benchmark_worlds import MODES
from oreos.evaluation.demo_protocol import differences, differences_markdown
from oreos.evaluation.paper_spec import PAPER_MODES, PAPER_SEEDS, PaperMode, PaperWorld

runner = CliRunner()


def _row(recall, r_at_k=(0.5, 0.6, 0.7), yaw_mean=None, frac=None, total=None, has_yaw=True):
    vals = [v for v in recall if v is not None]
    return {"localization_recall_vs_rotation": list(recall), "localization_recall_mean": float(np.mean(vals)),
            "recall_at_k_mean": list(r_at_k), "has_yaw": has_yaw, "evaluated_queries": 4,
            "yaw": {"mean_abs_error_deg": yaw_mean, "std_abs_error_deg": 1.0, "estimate_fraction": frac, "count": 8},
            "runtime_ms": {"total": total}}


@pytest.fixture()
def summary():
    return {"rotations_deg": [0.0, 30.0, 60.0, 90.0], "methods": {
        "oreos": _row([0.5, 0.45, 0.55, 0.5], (0.3, 0.5, 0.7), yaw_mean=12.0, frac=1.0, total=40.0),
        "oreos random-0": _row([0.1, 0.1, 0.1, 0.1], (0.05, 0.1, 0.2), yaw_mean=60.0, frac=1.0),
        "locnet": _row([0.8, 0.12, 0.12, 0.12], (0.2, 0.5, 0.6), has_yaw=False),
        "locnet++": _row([0.55, 0.1, 0.1, 0.1], (0.4, 0.5, 0.6), has_yaw=False),
        "locnet++ + FR": _row([0.9, 0.3, None, 0.25], total=2000.0),
        "scancontext": _row([0.7, 0.7, 0.7, 0.7], yaw_mean=1.0, frac=1.0),
    }}


CONTROLS = {"oreos": "oreos random-0", "locnet": None}


def test_flat_is_every_rotation_within_ten_points_of_the_mean(summary):
    c = pc.flat("w", summary, CONTROLS)
    # mean 0.5; the farthest rotations are 0.45 and 0.55: 5 points
    assert c.holds is True and "farthest 5.0 points" in c.measured
    assert "random control 10.0 %" in c.measured and "Scan Context 70.0 %" in c.measured
    summary["methods"]["oreos"]["localization_recall_vs_rotation"] = [0.8, 0.4, 0.4, 0.4]  # mean 0.5, 0.8 is 30 off
    assert pc.flat("w", summary, CONTROLS).holds is False


def test_locnet_collapse_and_the_level_of_oreos(summary):
    c = pc.collapse("w", summary, CONTROLS)
    # 0 deg 80 %, 30-90 deg mean 12 % = 0.15 of it <= 0.25
    assert c.holds is True and "30-90 deg mean 12.0 % (0.15 of it" in c.measured
    summary["methods"]["locnet"]["localization_recall_vs_rotation"] = [0.8, 0.3, 0.3, 0.3]  # 0.375 of it
    assert pc.collapse("w", summary, CONTROLS).holds is False
    # NCLT: OREOS at 0 deg (50 %) is 5 points below LocNet++ (55 %): within 10
    lv = pc.level("w", "NCLT", summary, CONTROLS)
    assert lv.holds is True and "-5.0 points" in lv.measured
    # KITTI: OREOS's mean 50 % against LocNet's mean 29 %
    assert pc.level("w", "KITTI", summary, CONTROLS).holds is True


def test_fr_band_on_nclt_and_lead_on_kitti(summary):
    # rotations >= 30 deg that ran: 30 % and 25 % -> 27.5 %, inside 20-40 %
    c = pc.fr("w", "NCLT", summary, {})
    assert c.holds is True and "27.5 %" in c.measured
    on_subset = {"locnet++ + FR": {"mean": 0.6}, "oreos": {"mean": 0.7}, "locnet": {"mean": 0.2}}
    lead = pc.fr("w", "KITTI", summary, on_subset)
    assert lead.holds is False and "oreos 70.0 %" in lead.measured


def test_beats_locnet_at_every_k(summary):
    c = pc.beats_locnet("w", summary, CONTROLS)
    # differences +10, 0, +10 points: the smallest, 0, at k = 2
    assert c.holds is True and "+0.0 at k = 2" in c.measured
    summary["methods"]["oreos"]["recall_at_k_mean"] = [0.3, 0.4, 0.7]
    c = pc.beats_locnet("w", summary, CONTROLS)
    assert c.holds is False and "-10.0 at k = 2" in c.measured


def test_yaw_and_runtime_claims(summary):
    c = pc.yaw("w", "KITTI", summary, CONTROLS)
    assert c.holds is True and "12.00 deg mean (-0.67 against the paper)" in c.measured
    assert "random control 60.00 deg" in c.measured
    assert pc.yaw("w", "NCLT", summary, CONTROLS).holds is True  # 12.00 <= 15.95
    summary["methods"]["oreos"]["yaw"]["estimate_fraction"] = 0.9  # not 100 % yaw recall
    assert pc.yaw("w", "KITTI", summary, CONTROLS).holds is False
    f = pc.faster("w", "KITTI", summary)
    assert f.holds is True and "0.020 of it" in f.measured


def test_a_claim_without_its_rows_is_not_measured(summary):
    del summary["methods"]["locnet++ + FR"]
    assert pc.fr("w", "NCLT", summary, {}).holds is None
    assert pc.faster("w", "KITTI", summary).holds is None


def test_paper_worlds_use_evaluation_only_seeds():
    used = set(range(0, 10)) | set(range(100, 166)) | {200, 201, 210, 220, 300, 301, 20191}
    used |= {w.seed for m in MODES.values() for w in m.worlds}
    seeds = {w.seed for m in PAPER_MODES.values() for w in m.worlds}
    assert seeds == set(PAPER_SEEDS) and not seeds & used
    full = PAPER_MODES["paper"]
    assert full.max_queries >= 300 and full.max_k == 25
    assert full.rotations_deg() == tuple(float(a) for a in range(0, 181, 10))
    assert {w.paper_dataset for w in full.worlds} == {"KITTI", "NCLT"}
    assert {w.sensor for w in full.worlds} == {"hdl64", "hdl32"}
    assert full.with_sizes(queries=20, rotation_step_deg=45).rotations_deg() == (0.0, 45.0, 90.0, 135.0, 180.0)


def test_reranked_method_orders_the_v_candidates_as_the_localizer_does():
    import torch

    from conftest import synthetic_scan
    from oreos.baselines.deep import DeepMethod
    from oreos.evaluation.reranked import UNRANKED_DISTANCE, RerankedMethod
    from oreos.geometry import rotate_points_yaw, wrap_deg
    from oreos.localization.retrieval import rerank
    from oreos.models.weights import load_default

    torch.set_num_threads(1)
    model = load_default("oreos-eq")
    scans = [synthetic_scan(4000, seed=s) for s in range(6)]
    plain, ranked = DeepMethod("v", model), RerankedMethod("r", model, n=3)
    for m in (plain, ranked):
        m.build_map([m.describe_map(p) for p in scans], lambda i: scans[i])
    query = rotate_points_yaw(scans[4], 36.0)  # 90 whole columns of a 900-column image
    by_v = plain.retrieve(plain.describe(query), 5)
    d = ranked.describe(query)
    got = ranked.retrieve(d, 5)
    expect = rerank(model, d.w, by_v.indices[:3], np.stack([plain._w[i].numpy() for i in range(6)]))
    assert got.indices[:3].tolist() == expect.indices.tolist()
    assert got.indices[3:].tolist() == by_v.indices[3:5].tolist()  # past the re-ranked 3: the v order, ranked last
    np.testing.assert_allclose(got.distances[:3], expect.distances, atol=1e-9)
    assert (got.distances[3:] == UNRANKED_DISTANCE).all()
    assert got.indices[0] == 4  # the scan itself, turned: its aligned correlation is the highest
    # p_map = Rz(delta) p_query with p_query = Rz(36) p_map: delta = -36 deg
    assert abs(wrap_deg(ranked.estimate_yaw(d, 4) + 36.0)) < 1.0


# ----------------------------------------------------------------------------- a tiny run, end to end


@pytest.fixture(scope="module")
def tiny_worlds(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper_worlds")
    world = box_world(1)
    # one session: out along x, then back 0.5 m aside (revisits >= 30 s later)
    out = np.c_[np.arange(-30, 31, 3.0), np.zeros(21), np.zeros(21)]
    back = np.c_[np.arange(30.0, -31, -6.0), np.full(11, 0.5), np.full(11, 180.0)]
    one = WorldDataset(world, np.r_[out, back], "one")
    one.times_s = np.arange(len(one)) * 3.0
    write_kitti_layout(root / "kitti00", [one])
    a = WorldDataset(world, np.c_[np.arange(-30, 31, 4.0), np.zeros(16), np.zeros(16)], "a")
    b = WorldDataset(world, np.c_[np.arange(-27, 28, 9.0) + 0.2, np.full(7, 0.4), np.full(7, -20.0)], "b")
    write_kitti_layout(root / "campus", [a, b])
    return root


TINY = PaperMode("paper-quick", (PaperWorld("kitti00", "tiny one-session world", "loop", 930, 1, 1, 0.0),
                                 PaperWorld("campus", "tiny two-session world", "loop", 931, 2, 1, 0.0,
                                            split="sessions", paper_dataset="NCLT")),
                 max_queries=3, rotation_step_deg=90.0, max_k=5, fpfh_queries=1, fpfh_rotation_step_deg=180.0,
                 fpfh_iterations=2000)


def _cells(page: str, heading: str, row: str) -> list[str]:
    """The cells of ``row`` in the first table after ``heading``."""
    part = page[page.index(heading):]
    line = next(ln for ln in part.splitlines() if ln.startswith(f"| {row} |"))
    return [c.strip() for c in line.strip("|").split("|")][1:]


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f}"


def test_tiny_paper_run_writes_a_page_that_matches_its_records(tiny_worlds, tmp_path, monkeypatch):
    import oreos.evaluation.benchmark_worlds as bw
    import oreos.evaluation.paper_spec as spec
    from oreos.cli.main import app
    from oreos.evaluation.benchmark_pose import fpfh_available

    monkeypatch.setitem(spec.PAPER_MODES, "paper-quick", TINY)
    monkeypatch.setattr(bw, "ensure_world", lambda w, root, **kw: (tiny_worlds / w.name, {"frames": None}))
    docs = tmp_path / "docs" / "paper.md"
    docs.parent.mkdir()
    docs.write_text("# prose kept\n\n<!-- oreos benchmark --mode paper: begin -->\nold\n"
                    "<!-- oreos benchmark --mode paper: end -->\n\nmore prose\n")
    out = tmp_path / "out"
    r = runner.invoke(app, ["benchmark", "--mode", "paper-quick", "--data", str(tmp_path / "data"), "--out", str(out),
                            "--docs", str(docs)])
    assert r.exit_code == 0, r.output
    page = docs.read_text()
    assert page.startswith("# prose kept\n") and page.rstrip().endswith("more prose") and "\nold\n" not in page
    assert "A reduced run" in page
    data = json.loads((out / "paper.json").read_text())
    for name in ("kitti00", "campus"):
        assert (docs.parent / "img" / f"paper_quick_{name}_fig4.png").is_file()
        w = data["worlds"][name]
        ms = w["summary"]["methods"]
        rots = w["summary"]["rotations_deg"]
        assert rots == [0.0, 90.0, 180.0] and w["summary"]["queries"] == 3
        assert {"oreos", "oreos random-0", "oreos-eq / rerank", "locnet", "locnet random-0", "scancontext"} <= set(ms)
        assert w["controls"]["locnet++"] == "locnet random-0" and w["controls"]["oreos-eq / rerank"] == \
            "oreos-eq random-0 / rerank"
        for row, m in ms.items():
            rec = m["records"]
            # Fig. 4: each rotation's recall is the share of successes among the queries that ran there
            for ri, cell in enumerate(_cells(page, f"### Fig. 4, {name}", row)[:len(rots)]):
                ran = [s for s in rec["success"][ri] if s is not None]
                assert cell == (_pct(sum(ran) / len(ran)) if ran else "-"), (name, row, ri)
            # Fig. 5: recall@1 is the share of correct top-1 places over every evaluated pair, averaged per rotation
            per_rot = [np.mean([c for c in rec["top1_correct"][ri] if c is not None])
                       for ri in range(len(rots)) if any(c is not None for c in rec["top1_correct"][ri])]
            heads = _cells(page, f"### Fig. 5, {name}", "k")  # paper.json's keys are sorted: find the column
            assert _cells(page, f"### Fig. 5, {name}", "1")[heads.index(row)].startswith(
                f"{100 * np.mean(per_rot):.1f} "), (name, row)
            if m["has_yaw"]:  # Table II: |estimate - truth| over the correct top-1 places
                errs = [abs((e - t + 180) % 360 - 180) for ri in range(len(rots))
                        for e, t, c in zip(rec["yaw_estimate_deg"][ri], rec["yaw_truth_deg"][ri], rec["top1_correct"][ri])
                        if c and e is not None]
                cell = _cells(page, f"### Table II, {name}", row)[0]
                assert cell == (f"{np.mean(errs):.2f}" if errs else "-"), (name, row)
        claims = w["claims"]
        assert [c["subject"] for c in claims][:2] == ["oreos", "oreos"]
        for c in claims:
            assert f"| {name} | {c['subject']} | {c['claim']} |" in page
        if fpfh_available():
            sub = w["fpfh_subset"]
            assert sub["rotations_deg"] == [0.0, 180.0] and len(sub["queries"]) == 1
            assert _cells(page, f"### Fig. 4, {name}", "locnet++ + FR")[1] == "-"  # 90 deg: not run
    # what differs from oreos demo: read off the code, the re-ranking rows' count from the mode
    assert "## `oreos demo`'s figure and this page" in page
    assert f"Rows `... / rerank`: the first {TINY.rerank} places by `v`" in page
    assert "\n".join(differences_markdown(data["worlds"]["kitti00"]["summary"]["protocol"])[2:]) in page
    assert "rerank: 50 -> 50" not in page and "max_queries: 300 -> 3" in page  # sizes that differ, only those
    assert "holds" in r.output


def test_paper_mode_refuses_options_it_does_not_use_and_a_page_without_markers(tmp_path):
    from oreos.cli.main import app

    r = runner.invoke(app, ["benchmark", "--mode", "paper-quick", "--data", str(tmp_path / "d"), "--out",
                            str(tmp_path / "o"), "--conditions", "clean"])
    assert r.exit_code == 1 and "--conditions: not used by --mode paper-quick" in r.output
    r = runner.invoke(app, ["benchmark", "--mode", "quick", "--data", str(tmp_path / "d"), "--out",
                            str(tmp_path / "o"), "--rotation-step", "30"])
    assert r.exit_code == 1 and "--rotation-step: only --mode paper, paper-small and paper-quick use them" in r.output
    page = tmp_path / "mine.md"
    page.write_text("my own notes\n")
    r = runner.invoke(app, ["benchmark", "--mode", "paper-quick", "--data", str(tmp_path / "d"), "--out",
                            str(tmp_path / "o"), "--docs", str(page)])
    assert r.exit_code == 1 and "has no" in r.output and "markers" in r.output
    assert page.read_text() == "my own notes\n" and not (tmp_path / "d").exists() and not (tmp_path / "o").exists()
    assert re.search(r"error: .*--docs", r.output)


def test_the_demo_differences_are_read_off_the_code(monkeypatch):
    import oreos.cli.demo as demo
    import oreos.evaluation.demo_protocol as dp
    from oreos.evaluation.splits import ProtocolConfig
    from oreos.localization.config import LocalizerConfig

    # the demo counts with these very numbers, and the protocol's demo criteria are the same ones
    assert (demo.PLACE_RADIUS_M, demo.POSE_TOL_M, demo.POSE_TOL_DEG) == (dp.DEMO_PLACE_RADIUS_M, dp.DEMO_POSE_TOL_M,
                                                                          dp.DEMO_POSE_TOL_DEG)
    c = ProtocolConfig()
    assert (c.demo_place_radius_m, c.demo_pose_tol_m, c.demo_pose_tol_deg) == (3.0, 1.0, 5.0)
    protocol = {"positive_radius_m": 2.0, "yaw_tol_deg": 4.0, "query_spacing_m": 7.0, "max_k": 9}
    rows = {d.setting: d for d in differences(protocol)}
    assert rows["place counted right"].evaluation == "top-1 place within 2 m"
    assert rows["success"].evaluation == "top-1 place within 2 m and the yaw after ICP within 4 deg"
    assert "at least 7 m apart" in rows["queries"].evaluation and "k = 9" in rows["candidates verified (k)"].evaluation
    assert rows["ranking"].demo.startswith(f"the first {LocalizerConfig().rerank} places")
    assert rows["ranking"].evaluation == "`v` alone" and not rows["ranking"].same
    # another localizer default shows up in the table (nothing typed)
    monkeypatch.setattr(dp, "LocalizerConfig", lambda: LocalizerConfig(rerank=7, yaw_offsets_deg=(90.0,), k=5))
    rows = {d.setting: d for d in differences(protocol, rerank=7)}
    assert rows["ranking"].demo.startswith("the first 7 places") and rows["ranking"].evaluation.startswith(
        "the first 7 places")
    assert "+90 deg added" in rows["yaw tries"].demo
    md = differences_markdown(protocol, rerank=7)
    assert md[0] == "| setting | `oreos demo` | `oreos evaluate` |" and any(ln.endswith("| same |") for ln in md)


def test_readme_states_every_claim_of_the_committed_page():
    from pathlib import Path

    from oreos.evaluation.paper_page import README_BEGIN, README_END, readme_lines

    root = Path(__file__).resolve().parents[1]
    result = json.loads((root / "docs" / "paper.json").read_text(encoding="utf-8"))
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = readme[readme.index(README_BEGIN) + len(README_BEGIN):readme.index(README_END)].strip().splitlines()
    assert block == readme_lines(result)
    n_claims = len({(c["subject"], c["claim"]) for w in result["worlds"].values() for c in w["claims"]})
    verdicts = sum(ln.count(": holds") + ln.count(": does not hold") + ln.count(": not measured") for ln in block)
    assert len(block) == n_claims and verdicts == sum(len(w["claims"]) for w in result["worlds"].values())


def test_readme_lines_follow_the_verdicts():
    from oreos.evaluation.paper_page import readme_lines

    claim = {"subject": "oreos", "claim": "flat", "holds": True}
    result = {"worlds": {"a": {"claims": [claim]}, "b": {"claims": [{**claim, "holds": False}]}}}
    assert readme_lines(result) == ["- `oreos`: flat — a: holds; b: does not hold"]
    result["worlds"]["b"]["claims"][0]["holds"] = None
    assert readme_lines(result) == ["- `oreos`: flat — a: holds; b: not measured"]


def test_issue_targets_misaligned_from_k_and_the_control(summary):
    controls = {"oreos": "oreos random-0"}
    # 30-90 deg: oreos 45-55 % against LocNet's 12 %; 0 deg (80 against 50) does not count
    c = pc.above_locnet_misaligned("w", summary, controls)
    assert c.holds is True and "smallest gap +33.0 points at 30 deg" in c.measured
    summary["methods"]["oreos"]["localization_recall_vs_rotation"] = [0.5, 0.45, 0.1, 0.5]
    assert pc.above_locnet_misaligned("w", summary, controls).holds is False
    # recall@k from k = 2: +0 and +10 points hold; k = 1's -10 is not counted
    summary["methods"]["oreos"]["recall_at_k_mean"] = [0.1, 0.5, 0.7]
    assert pc.beats_locnet_from_k("w", summary, from_k=2).holds is True
    assert pc.beats_locnet_from_k("w", summary, from_k=1).holds is False
    # recall@1 0.1 against the control's 0.05: error 0.90 of 0.95, not half
    h = pc.halves_control("w", summary, controls)
    assert h.holds is False and "0.95 of it" in h.measured
    summary["methods"]["oreos"]["recall_at_k_mean"] = [0.55, 0.6, 0.7]  # error 0.45 <= 0.5 * 0.95
    assert pc.halves_control("w", summary, controls).holds is True
    summary["methods"]["oreos"]["recall_at_k_mean"] = [0.5, 0.6, 0.7]  # error 0.50 > 0.475
    assert pc.halves_control("w", summary, controls).holds is False
    summary["methods"]["oreos random-0"]["recall_at_k_mean"] = [1.0, 1.0, 1.0]  # a perfect control: nothing to halve
    h = pc.halves_control("w", summary, controls)
    assert h.holds is None and "nothing to halve" in h.measured
