"""The benchmark: splits, rankings, metrics, the targets and the page, on small hand-made cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError
from oreos.evaluation.benchmark import (
    Ranking,
    damaged_query,
    query_seed,
    rank_by_v,
    retrieval_metrics,
)
from oreos.evaluation.benchmark_report import markdown, targets
from oreos.evaluation.benchmark_worlds import MODES, revisit_split, session_split, simulator_digest
from oreos.evaluation.damage import CONDITIONS
from oreos.geometry import se2_to_matrix


class Drive(ScanDataset):
    """Poses only: a drive along x and back along the same road, one frame a second."""

    def __init__(self, xs: list[float], ys: list[float] | None = None, name: str = "drive") -> None:
        n = len(xs)
        self.name, self.sensor = name, "hdl64"
        self.frame_ids = list(range(n))
        self.paths = [Path(f"{name}/{i:06d}.bin") for i in range(n)]
        ys = ys or [0.0] * n
        self.poses = np.stack([se2_to_matrix(x, y, 0.0) for x, y in zip(xs, ys)])
        self.times_s = np.arange(n, dtype=np.float64) * 10.0

    def read_points(self, index: int) -> np.ndarray:
        return synthetic_scan(200, seed=index)


def test_revisit_split_hand_case():
    # frames 0-4 at x = 0..40; frames 5-9 come back at x = 41, 31, 21, 11, 1 (1 m off the first visit)
    ds = Drive([0, 10, 20, 30, 40, 41, 31, 21, 11, 1])
    split = revisit_split(ds, radius_m=3.0, exclude_s=30.0)
    # frame 5 (t=50 s) matches frame 4 (t=40 s) only 10 s earlier: excluded; 6..9 match frames >= 30 s older
    assert [i for _, i in split.query_refs] == [6, 7, 8, 9]
    assert [i for _, i in split.map_refs] == [0, 1, 2, 3, 4, 5]
    assert split.candidate_queries == 4
    with pytest.raises(DatasetError):
        revisit_split(Drive([0, 10, 20]), radius_m=3.0)


def test_session_split_and_query_cap():
    a = Drive([float(x) for x in range(0, 100, 2)], name="s0")
    b = Drive([float(x) + 0.5 for x in range(0, 200, 2)], name="s1")  # the second half has no map place
    split = session_split([a, b], radius_m=3.0, max_queries=10)
    assert len(split.map_refs) == 50
    # x = 0.5 .. 100.5 lie within 3 m of a map place (100.5 is 2.5 m from 98), 102.5 on do not
    assert split.selected_queries == 51 and len(split.query_refs) == 10
    assert all(d == 1 for d, _ in split.query_refs)
    assert split.query_poses[:, 0, 3].max() <= 100.5


def test_rank_by_v_is_exact_knn():
    rng = np.random.default_rng(0)
    vm, vq = rng.normal(size=(50, 8)), rng.normal(size=(7, 8))
    idx, dist = rank_by_v(vm, vq, 5)
    brute = np.linalg.norm(vq[:, None] - vm[None], axis=2)
    assert np.array_equal(idx, np.argsort(brute, axis=1)[:, :5])
    assert np.allclose(dist, np.sort(brute, axis=1)[:, :5])


def test_retrieval_metrics_hand_case():
    map_xy = np.array([[0.0, 0], [10, 0], [20, 0], [30, 0]])
    q_xy = np.array([[0.5, 0], [10.5, 0], [29, 0], [21, 0]])
    # queries 0 and 2 right at rank 1, query 1 right at rank 2, query 3 wrong in both
    ranking = Ranking(indices=np.array([[0, 1], [2, 1], [3, 0], [0, 1]]),
                      distances=np.array([[0.1, 0.5], [0.2, 0.3], [0.3, 0.9], [0.05, 0.6]]),
                      yaw_delta_deg=np.array([10.0, 0.0, -5.0, 3.0]))
    m = retrieval_metrics(ranking, q_xy, map_xy, yaw_truth_deg=np.array([9.0, 0.0, -5.5, 0.0]), radius_m=3.0)
    assert m["recall_at_1"] == 0.5
    assert m["queries"] == 4 and m["k_1pct"] == 1
    # yaw errors of the correct top-1s only: 1.0 and 0.5
    assert m["yaw_err_median_deg"] == pytest.approx(0.75)
    # the most confident query (0.05) is wrong: F1 max is below 1
    assert m["f1_max"] < 1.0


def test_damaged_queries_are_reproducible_and_seeded_per_query():
    pts = synthetic_scan(5000, seed=0)
    a, ha = damaged_query(pts, CONDITIONS["drop30"], query_seed("w", "drop30", 3))
    b, hb = damaged_query(pts, CONDITIONS["drop30"], query_seed("w", "drop30", 3))
    c, hc = damaged_query(pts, CONDITIONS["drop30"], query_seed("w", "drop30", 4))
    assert np.array_equal(a, b) and ha == hb and ha != hc
    fixed, h = damaged_query(pts, CONDITIONS["clean"], 1, heading_deg=90.0)
    assert h == 90.0
    assert np.allclose(fixed[:, 0], -pts[:, 1], atol=1e-4) and np.allclose(fixed[:, 1], pts[:, 0], atol=1e-4)


def test_modes_use_seeds_of_their_own_and_enough_places():
    seeds = [w.seed for m in MODES.values() for w in m.worlds]
    assert len(seeds) == len(set(seeds))
    assert not set(seeds) & (set(range(100, 156)) | {200, 201, 210, 220, 300, 301, 0, 1} | set(range(160, 166)))
    assert MODES["full"].max_queries >= 300
    assert len(simulator_digest()) == 64


def _result(mine: float, ctrl: float, sc: float, sc_worst: float, yaw: float = 0.5) -> dict:
    def per(r1: list[float]) -> dict:
        return {c: {"recall_at_1": r, "recall_at_5": r, "recall_at_1pct": r, "f1_max": r, "auc": r,
                    "yaw_err_median_deg": yaw, "ms_per_query_search": 1.0, "queries": 10, "k_1pct": 1}
                for c, r in zip(("clean", "sector90"), r1)}
    return {
        "default_model": "oreos-eq", "models": {"oreos-eq": {"arch": "oreos-eq", "weights": {}}},
        "retrieval": {"w": {"oreos-eq / rerank": per([mine, mine]), "oreos-eq random-0 / rerank": per([ctrl, ctrl]),
                            "oreos-eq random-1 / rerank": per([ctrl, ctrl]), "scancontext": per([sc, sc_worst])}},
        "localization": {}, "mode": "quick", "oreos_version": "x", "commit": "c", "started_utc": "now",
        "seconds": 60.0, "machine": {"cpus": 2, "cpu": "cpu", "python": "3.11", "load_average": [1.0, 1.0, 1.0]},
        "simulator_sha256": "0" * 64, "positive_radius_m": 3.0, "rerank": 25,
        "conditions": {"clean": "clean", "sector90": "sector"},
        "worlds": {"w": {"spec": {"seed": 910}, "description": "d", "map_places": 100, "queries": 10, "seconds": 5}},
        "real": {},
    }


def test_targets_error_cut_and_scan_context():
    t = {x["target"]: x for x in targets(_result(mine=0.9, ctrl=0.6, sc=0.8, sc_worst=0.8))}
    assert t["recall@1 error cut by >= 50 % against the random control"]["met"]  # 40 % -> 10 %: 75 % cut
    assert t["beats Scan Context on mean recall@1, never > 5 points below"]["met"]
    t = {x["target"]: x for x in targets(_result(mine=0.75, ctrl=0.6, sc=0.8, sc_worst=0.95))}
    assert not t["recall@1 error cut by >= 50 % against the random control"]["met"]  # 40 % -> 25 %: 37.5 %
    assert "error cut 38 %" in t["recall@1 error cut by >= 50 % against the random control"]["measured"]
    assert not t["beats Scan Context on mean recall@1, never > 5 points below"]["met"]
    t = {x["target"]: x for x in targets(_result(0.9, 0.6, 0.8, 0.8, yaw=1.5))}
    assert not t["yaw error before ICP <= 1 deg median in every condition"]["met"]


def test_page_is_written_from_the_result():
    page = markdown(_result(0.9, 0.6, 0.8, 0.8), "oreos benchmark --mode quick", {"w": "img/x.png"})
    assert "oreos benchmark --mode quick" in page
    assert "| oreos-eq / rerank | 90.0 | 90.0 | **90.0** |" in page
    assert "(10.00 points)" in page  # one query of ten is worth 10 points of recall
    assert "![recall@1 per condition, w](img/x.png)" in page


def test_docs_page_is_replaced_only_when_the_benchmark_wrote_it(tmp_path):
    from oreos.errors import OutputError
    from oreos.evaluation.benchmark_report import check_docs_page, write_report

    page = tmp_path / "docs" / "results.md"
    check_docs_page(page)  # absent: fine
    page.parent.mkdir()
    page.write_text("# My own notes\n")
    with pytest.raises(OutputError, match="did not write"):
        check_docs_page(page)
    page.unlink()
    write_report(_result(0.9, 0.6, 0.8, 0.8), None, "oreos benchmark", page)
    check_docs_page(page)  # its own page may be replaced
    assert (tmp_path / "docs" / "img" / "benchmark_quick_w.png").stat().st_size > 1000
    assert '"kind": "oreos-benchmark"' in (tmp_path / "docs" / "results.json").read_text()
    with pytest.raises(OutputError, match="folder"):
        check_docs_page(tmp_path)


def test_cli_refuses_a_users_folder_before_any_work(tmp_path):
    from typer.testing import CliRunner

    from oreos.cli.main import app

    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("x")
    res = CliRunner().invoke(app, ["benchmark", "--out", str(out), "--data", str(tmp_path / "data")])
    assert res.exit_code == 1
    assert "error:" in res.output and "thesis.tex" in res.output
    assert (out / "thesis.tex").read_text() == "x" and not (tmp_path / "data").exists()
    page = tmp_path / "notes.md"
    page.write_text("# notes\n")
    res = CliRunner().invoke(app, ["benchmark", "--out", str(tmp_path / "o"), "--docs", str(page),
                                   "--data", str(tmp_path / "data")])
    assert res.exit_code == 1 and "did not write" in res.output and page.read_text() == "# notes\n"


def test_rerank_narrower_than_k_keeps_the_v_order_for_the_rest():
    import torch

    from oreos.evaluation.benchmark import model_rankings
    from oreos.models.base import ModelConfig
    from oreos.models.oreos_eq import OreosEq

    torch.manual_seed(0)
    eq = OreosEq(ModelConfig(arch="oreos-eq", place_dim=8, orient_dim=2, cols=64, rows=8,
                             extra={"trunk_channels": [4], "trunk_col_dilations": [1], "orient_hidden": 4,
                                    "place_hidden": 8})).eval()
    rng = np.random.default_rng(0)
    v_map, v_q = rng.normal(size=(10, 8)), rng.normal(size=(3, 8))
    w_map, w_q = rng.normal(size=(10, 2, 64)).astype(np.float16), rng.normal(size=(3, 2, 64)).astype(np.float32)
    r = model_rankings(eq, v_map, w_map, v_q, w_q, k=6, rerank_n=3)
    by_v = rank_by_v(v_map, v_q, 6)[0]
    for q in range(3):
        assert sorted(r["rerank"].indices[q, :3]) == sorted(by_v[q, :3])  # the first 3 by v, re-ordered
        assert list(r["rerank"].indices[q, 3:]) == list(by_v[q, 3:])  # then the v order, never place 0 by default
        assert (r["rerank"].distances[q, 3:] == 2.0).all()


def test_a_world_of_another_simulator_is_simulated_again(tmp_path):
    import json

    from oreos.evaluation import benchmark_worlds as bw

    spec = bw.WorldSpec("tiny", "a tiny loop", "loop", 977, 1, 50, 0.0, loop_length_m=200.0, loop_laps=1,
                        max_frames=2)
    path, _ = bw.ensure_world(spec, tmp_path)
    rec = path / "benchmark_world.json"
    first = json.loads(rec.read_text())
    assert bw.ensure_world(spec, tmp_path)[0] == path  # reused: same spec, same simulator
    stale = dict(first, simulator_sha256="0" * 64)
    rec.write_text(json.dumps(stale))
    path2, _ = bw.ensure_world(spec, tmp_path)  # made again, not refused for holding our own record
    assert json.loads(rec.read_text()) == first and len(list((path2 / "sequences" / "00" / "velodyne").iterdir())) == 2


def test_rings_half_removes_every_other_ring_of_the_worlds_own_sensor():
    from oreos.evaluation.damage import CONDITIONS, for_beams, get_conditions
    from oreos.sensors.lookup import get_sensor

    beams = get_sensor("vlp16").beam_elevations()  # 16 rings, 2 deg apart
    az = np.radians(np.arange(0.0, 360.0, 10.0))
    pts = np.array([[10 * np.cos(a), 10 * np.sin(a), 10 * np.tan(np.radians(e)), 0.0] for e in beams for a in az],
                   dtype=np.float32)
    (cond,) = [c for c in for_beams(get_conditions(["clean", "rings_half"]), beams) if c.name == "rings_half"]
    kept = cond.apply(pts, np.random.default_rng(0))
    elev = np.round(np.degrees(np.arctan2(kept[:, 2], np.hypot(kept[:, 0], kept[:, 1]))), 3)
    assert len(kept) == 8 * len(az) and len(np.unique(elev)) == 8  # 8 whole rings of 16 kept
    assert np.all(np.diff(np.sort(np.unique(elev))) > 3.9)  # every other one: 4 deg apart
    hdl64_rings = CONDITIONS["rings_half"].apply(pts, np.random.default_rng(0))  # the HDL-64E's rings: not half
    assert len(hdl64_rings) != 8 * len(az)


def test_sensor_modes_have_a_world_for_each_family():
    for mode in ("sensors", "sensors-quick"):
        sensors = [w.sensor for w in MODES[mode].worlds]
        assert sensors == ["vlp16", "os1-64", "os0-64", "avia"]
        assert all(w.sessions == 2 for w in MODES[mode].worlds)


def test_a_limited_field_of_view_world_keeps_its_queries_heading_and_the_page_says_so():
    from oreos.evaluation.benchmark_worlds import queries_turned

    assert [queries_turned(w) for w in MODES["sensors"].worlds] == [True, True, True, False]  # the Avia's kept
    assert all(queries_turned(w) for w in MODES["full"].worlds)
    res = _result(0.9, 0.6, 0.8, 0.8)
    assert "except on" not in markdown(res, "oreos benchmark", {})
    res["worlds"]["w"]["queries_turned"] = False
    assert "turned to a random heading (its own seed), except on w: a limited field of view" in markdown(
        res, "oreos benchmark", {})
