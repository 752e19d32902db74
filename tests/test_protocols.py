"""The paper's protocols: the 170 s split, 3 m query sampling, 1.5 m / 2.5 deg success, end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eval_world import WorldDataset, box_world
from oreos.baselines.base import Method, Retrieval, top_k_euclidean
from oreos.baselines.scancontext import ScanContextMethod
from oreos.errors import ConfigError, DatasetError
from oreos.evaluation.protocols import (
    ProtocolConfig,
    localization_recall,
    make_split,
    modern_metrics,
    place_recognition,
    rotated_query_pose,
    run_evaluation,
    runtime_table,
    select_queries,
    yaw_summary,
)
from oreos.evaluation.report import markdown, summarize, write_outputs
from oreos.geometry import relative_yaw_deg, rotate_points_yaw, se2_to_matrix, transform_points, yaw_deg_of


def test_select_queries_keeps_map_matches_then_spaces_3m():
    map_xy = np.c_[np.arange(0.0, 20.0, 1.0), np.zeros(20)]
    # queries every 1 m along the map line, then off to the side (no map place within 1.5 m)
    q_xy = np.r_[np.c_[np.arange(0.0, 12.0, 1.0), np.full(12, 1.0)], np.c_[np.arange(0.0, 5.0), np.full(5, 10.0)]]
    kept = select_queries(q_xy, map_xy, spacing_m=3.0, radius_m=1.5)
    assert kept.tolist() == [0, 3, 6, 9]
    # 1.6 m off the line: no match within 1.5 m
    assert select_queries(np.array([[5.0, 1.6]]), map_xy, spacing_m=3.0, radius_m=1.5).tolist() == []
    assert select_queries(q_xy, map_xy, spacing_m=3.0, radius_m=1.5, max_queries=2).tolist() == [0, 9]


def test_single_sequence_split_uses_first_170_s():
    world = np.zeros((10, 4), np.float32)
    # a loop: out along x for 200 s, then back on the same line 0.5 m aside
    out = np.c_[np.arange(200.0) * 0.5, np.zeros(200), np.zeros(200)]
    back = np.c_[np.arange(100.0, 0.0, -1.0), np.full(100, 0.5), np.full(100, 180.0)]
    ds = WorldDataset(world, np.r_[out, back])
    split = make_split([ds], ProtocolConfig())
    assert [i for _, i in split.map_refs] == list(range(170))
    map_x = split.map_poses[:, 0, 3]
    assert map_x.max() == pytest.approx(84.5)
    q = split.query_poses[:, :2, 3]
    # every query has a map place within 1.5 m and they are >= 3 m apart
    d_map = np.hypot(q[:, None, 0] - map_x[None], q[:, None, 1]).min(axis=1)
    assert (d_map <= 1.5).all()
    dq = np.hypot(*(q[:, None] - q[None]).transpose(2, 0, 1))
    assert (dq[~np.eye(len(q), dtype=bool)] >= 3.0).all()
    # frame 170 (x = 85.0) is 0.5 m from the last map place; frames 173..199 (x >= 86.5) have
    # no map place within 1.5 m, so the next query comes on the way back, at x <= 86 - 3
    refs = [i for _, i in split.query_refs]
    assert refs[0] == 170
    assert not any(173 <= i < 200 for i in refs)
    assert refs[1] >= 200 and split.query_poses[1, 0, 3] <= 82.0


def test_split_without_matches_is_a_clear_error():
    world = np.zeros((10, 4), np.float32)
    a = WorldDataset(world, np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)], "a")
    b = WorldDataset(world, np.c_[np.arange(5.0), np.full(5, 50.0), np.zeros(5)], "b")
    with pytest.raises(DatasetError, match="no query has a map place within 1.5 m"):
        make_split([a, b], ProtocolConfig())


def test_protocol_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="max_queries"):
        ProtocolConfig(max_queries=0)


def test_rotated_query_pose_matches_points():
    T = se2_to_matrix(3.0, -2.0, 25.0)
    p = np.array([[4.0, 1.0, 0.5, 0.0]], np.float32)
    T_rot = rotated_query_pose(T, 70.0)
    world_a = transform_points(p, T)
    world_b = transform_points(rotate_points_yaw(p, 70.0), T_rot)
    np.testing.assert_allclose(world_a, world_b, atol=1e-5)
    assert yaw_deg_of(T_rot) == pytest.approx(-45.0)


class OracleYawMethod(Method):
    """Test double: retrieves by true position and reports a yaw off by a fixed bias.

    It lets the test check the 2.5 deg criterion after ICP: an initial guess
    far off (60 deg) makes ICP converge to a wrong yaw on this world.
    """

    name = "oracle"
    has_yaw = True

    def __init__(self, split, bias_deg: float) -> None:
        super().__init__()
        self.split, self.bias = split, bias_deg
        self._xy = split.map_poses[:, :2, 3]

    def describe(self, points):
        return points

    def build_map(self, descriptors, load_points):
        pass

    def retrieve(self, query, k):
        # position of the query scan via its identity within the split's queries
        xy = self.current[:2, 3]
        return top_k_euclidean(xy, self._xy, k)

    def estimate_yaw(self, query, map_index):
        return relative_yaw_deg(self.split.map_poses[map_index], self.current) + self.bias


@pytest.fixture(scope="module")
def two_sessions():
    world = box_world(0)
    map_xy = np.c_[np.arange(-40, 41, 4.0), np.zeros(21), np.zeros(21)]
    q_xy = np.c_[np.arange(-36, 37, 6.0) + 0.3, np.full(13, 0.5), np.full(13, 30.0)]
    return WorldDataset(world, map_xy, "map"), WorldDataset(world, q_xy, "query")


def test_scancontext_end_to_end_localizes_every_rotation(two_sessions, tmp_path):
    cfg = ProtocolConfig(rotations_deg=(0.0, 90.0, 180.0), max_k=5, max_queries=6)
    split = make_split(list(two_sessions), cfg)
    assert len(split.query_refs) == 6
    res = run_evaluation(split, [ScanContextMethod()], cfg)["scancontext"]
    np.testing.assert_allclose(localization_recall(res), [1.0, 1.0, 1.0])
    mean, std = place_recognition(res, 5)
    np.testing.assert_allclose(mean, 1.0)
    np.testing.assert_allclose(std, 0.0)
    yaw, per_rot = yaw_summary(res)
    assert yaw.estimate_fraction == 1.0 and yaw.mean_deg < 3.0  # 6-deg sectors, refined
    assert (res.yaw_error_icp_deg[res.evaluated] < 0.5).all()
    mm = modern_metrics(res)
    assert mm.recall_at_1 == 1.0 and mm.f1_max == pytest.approx(1.0)
    table = runtime_table({"oreos": res, "scancontext": res})
    assert table["scancontext"]["ratio_to_oreos"] == pytest.approx(1.0)
    assert {"feature_extraction", "nn_search", "yaw", "icp"} <= set(table["scancontext"])
    summary = summarize(split, {"scancontext": res}, cfg)
    md = markdown(summary)
    assert "| scancontext | 100.0 | 100.0 | 100.0 | 100.0 | 0.0 |" in md  # 0, 90, 180 deg, mean, max - min
    assert summary["methods"]["scancontext"]["descriptor_bytes_per_place"] == 20 * 60 * 4 + 20 * 4
    files = write_outputs(tmp_path, [summary], [{"scancontext": res}], "oreos evaluate test")
    data = json.loads(files["json"].read_text())
    assert data["datasets"][0]["methods"]["scancontext"]["localization_recall_mean"] == 1.0
    assert all(p.stat().st_size > 1000 for k, p in files.items() if k.endswith(("fig4", "fig5", "yaw")))


class _OracleOnSplit(OracleYawMethod):
    """Feeds the oracle the true (rotated) pose of the query being described."""

    def __init__(self, split, bias_deg, rotations):
        super().__init__(split, bias_deg)
        self.rotations = rotations
        self.calls = 0

    def describe_map(self, points):
        return points

    def describe(self, points):
        n_rot = len(self.rotations)
        qi, ri = divmod(self.calls, n_rot)
        self.calls += 1
        self.current = rotated_query_pose(self.split.query_poses[qi], self.rotations[ri])
        return points


def test_yaw_criterion_after_icp(two_sessions):
    cfg = ProtocolConfig(rotations_deg=(0.0, 90.0), max_k=3, max_queries=4)
    split = make_split(list(two_sessions), cfg)
    good = run_evaluation(split, [_OracleOnSplit(split, 1.0, cfg.rotations_deg)], cfg)["oracle"]
    assert good.success.all()
    assert np.nanmax(np.abs(good.yaw_estimate_deg - good.yaw_truth_deg)) == pytest.approx(1.0, abs=1e-6)
    bad = run_evaluation(split, [_OracleOnSplit(split, 120.0, cfg.rotations_deg)], cfg)["oracle"]
    # the place is right (within 1.5 m) but ICP from 120 deg off cannot reach 2.5 deg
    assert bad.correct[:, :, 0].all()
    assert not bad.success.any()
    assert (bad.yaw_error_icp_deg > 2.5).all()


def test_split_needs_poses_and_times():
    world = np.zeros((10, 4), np.float32)
    ds = WorldDataset(world, np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)], "noposes")
    ds.poses = None
    with pytest.raises(DatasetError, match="'noposes' has no ground-truth poses"):
        make_split([ds], ProtocolConfig())
    ds2 = WorldDataset(world, np.c_[np.arange(5.0), np.zeros(5), np.zeros(5)], "notimes")
    ds2.times_s = None
    with pytest.raises(DatasetError, match="'notimes' has no timestamps"):
        make_split([ds2], ProtocolConfig())


def test_rates_per_rotation_and_the_demo_criteria_by_hand():
    from oreos.evaluation.protocols import MethodResult, demo_criteria, rate_per_rotation

    hits = np.array([[True, False, True, True], [False, False, True, False]])
    ev = np.array([[True, True, True, False], [False, False, False, False]])
    # rotation 0: 2 hits among the 3 evaluated queries (the 4th hit was not run); rotation 1: none run
    out = rate_per_rotation(hits, ev)
    assert out[0] == pytest.approx(2 / 3) and np.isnan(out[1])
    R, Q, K = 1, 4, 1
    res = MethodResult(
        name="m", has_yaw=True, rotations_deg=np.zeros(1), retrieved=np.zeros((R, Q, K), int),
        distances=np.zeros((R, Q, K)), correct=np.zeros((R, Q, K), bool), evaluated=np.ones((R, Q), bool),
        yaw_estimate_deg=np.zeros((R, Q)), yaw_truth_deg=np.zeros((R, Q)), yaw_error_icp_deg=np.zeros((R, Q)),
        translation_error_icp_m=np.zeros((R, Q)), success=np.zeros((R, Q), bool),
        top1_distance_m=np.array([[1.6, 2.9, 3.1, np.nan]]), pose_success=np.array([[True, False, False, False]]))
    place, pose = demo_criteria(res, 3.0)
    assert place.tolist() == [0.5] and pose.tolist() == [0.25]  # 1.6 and 2.9 m within 3 m; NaN: nothing retrieved


class _SecondNearest(_OracleOnSplit):
    """Retrieves the second-nearest map place of the true position (the oracle yaw relative to it)."""

    def retrieve(self, query, k):
        d = np.hypot(*(self._xy - self.current[:2, 3]).T)
        order = np.argsort(d)[1:k + 1]
        return Retrieval(order.astype(np.int64), d[order])


def test_the_place_radius_and_pose_criteria_on_a_near_neighbour():
    # map places 2 m apart; queries 0.4 m along and 1.2 m aside: the nearest place 1.26 m away, the next 2.0 m.
    # Given the next one, the paper's 1.5 m counts the place wrong, the demo's 3 m right, and ICP from it
    # lands on the true pose (within 1 m / 5 deg).
    world = box_world(0)
    a = WorldDataset(world, np.c_[np.arange(-20, 21, 2.0), np.zeros(21), np.zeros(21)], "map")
    b = WorldDataset(world, np.c_[np.arange(-15, 16, 6.0) + 0.6, np.full(6, 1.2), np.full(6, 10.0)], "query")
    cfg = ProtocolConfig(rotations_deg=(0.0,), max_k=2)
    split = make_split([a, b], cfg)
    res = run_evaluation(split, [_SecondNearest(split, 0.0, cfg.rotations_deg)], cfg)["oracle"]
    np.testing.assert_allclose(res.top1_distance_m[0], np.hypot(1.6, 1.2), atol=1e-6)
    assert not res.correct[:, :, 0].any() and not res.success.any()
    assert res.pose_success.all() and (res.translation_error_icp_m < 0.2).all()


def test_suggest_map_split_by_hand():
    from oreos.evaluation.splits import suggest_map_split

    world = np.zeros((10, 4), np.float32)
    # out to x = 20 (t = 0, 1, 2) and back 0.5 m aside at x = 0.5 and 10.5 (t = 3, 4)
    ds = WorldDataset(world, np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [0.5, 0, 180], [10.5, 0, 180]], float))
    hint = suggest_map_split(ds.times_s, ds.poses[:, :2, 3], ProtocolConfig())
    # splits at 0.5 s and 3.5 s leave one query with a map place, 2.5 s two (frames 3, 4; map 0, 1, 2)
    assert (hint.split_s, hint.queries, hint.map_places) == (2.5, 2, 3)
    with pytest.raises(DatasetError, match=r"5 frames at 0.0-4.0 s, 5 of them in the first --map-split 170 s .*"
                                           r"--map-split 2.5 gives 2 queries with a map place \(3 map frames\)"):
        make_split([ds], ProtocolConfig())
    straight = WorldDataset(world, np.c_[np.arange(0.0, 50.0, 10.0), np.zeros(5), np.zeros(5)])
    assert suggest_map_split(straight.times_s, straight.poses[:, :2, 3], ProtocolConfig()) is None
    with pytest.raises(DatasetError, match="no --map-split gives a query within 1.5 m of an earlier frame"):
        make_split([straight], ProtocolConfig())


def test_the_tables_take_their_criteria_from_the_protocol(two_sessions):
    from oreos.evaluation.report import markdown, summarize

    cfg = ProtocolConfig(rotations_deg=(0.0, 45.0, 90.0), max_k=2, max_queries=2, positive_radius_m=2.0,
                         yaw_tol_deg=4.0)
    split = make_split(list(two_sessions), cfg)
    res = run_evaluation(split, [_OracleOnSplit(split, 1.0, cfg.rotations_deg)], cfg)
    md = markdown(summarize(split, res, cfg, rerank=7))
    assert "place within 2 m and yaw after ICP within 4 deg" in md and "paper's success (2 m / 4 deg)" in md
    assert "| place counted right | top-1 place within 3 m | top-1 place within 2 m |" in md
    assert "| ranking | the first 50 places by `v`, re-ranked by the aligned correlation of `w` | the first 7 " in md
    assert "1.5 m" not in md and "2.5 deg" not in md
    # every rotation the means average over has its column; recall@k says which k it shows of how many
    assert "| method | 0 | 45 | 90 | mean | max - min |" in md and "k = 1 shown of 1..2" in md
