"""Scan Context's loop-closure protocol, checked on hand-made drives."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.baselines.scancontext import ScanContextMethod
from oreos.errors import ConfigError
from oreos.evaluation import loop_closure as lc


def test_database_excludes_the_recent_frames():
    t = np.arange(10) * 1.0  # 1 Hz
    ends = lc.database_ends(t, exclude_s=3.0)
    # frame i sees frames 0 .. i-3 (t_j <= t_i - 3)
    np.testing.assert_array_equal(ends, [0, 0, 0, 1, 2, 3, 4, 5, 6, 7])
    assert lc.LoopProtocol().exclude_s == pytest.approx(5.0)  # 50 frames at 10 Hz
    with pytest.raises(ConfigError):
        lc.database_ends(t[::-1], 3.0)


def test_f1_of_a_hand_made_drive():
    # a line drive that comes back over its first 3 poses: frames 6, 7, 8 revisit frames 0, 1, 2
    xy = np.array([[0, 0], [10, 0], [20, 0], [30, 0], [40, 0], [50, 0], [1, 0], [11, 0], [21, 0]], float)
    t = np.arange(9) * 10.0
    ends = lc.database_ends(t, exclude_s=25.0)  # frame i sees frames <= i - 3
    top1 = np.array([0, 0, 0, 0, 1, 2, 0, 4, 2])
    dist = np.array([0, 0, 0, 0.9, 0.8, 0.7, 0.1, 0.2, 0.3])
    res = lc.evaluate(top1, dist, xy, ends, lc.LoopProtocol(positive_m=5.0))
    np.testing.assert_array_equal(res.queries, [3, 4, 5, 6, 7, 8])
    np.testing.assert_array_equal(res.revisit, [False, False, False, True, True, True])
    np.testing.assert_array_equal(res.correct, [False, False, False, True, False, True])
    # thresholds: 0.1 -> TP 1/1 declared, R 1/3; 0.2 -> 1 TP of 2, R 1/3; 0.3 -> 2 of 3, R 2/3 -> F1 2/3
    assert res.f1_max == pytest.approx(2 / 3)
    assert res.revisits == 3


def test_a_match_outside_the_database_is_refused():
    xy = np.zeros((4, 2))
    ends = np.array([0, 0, 1, 2])
    with pytest.raises(ConfigError):
        lc.evaluate(np.array([0, 0, 1, 0]), np.zeros(4), xy, ends, lc.LoopProtocol())


def test_scancontext_finds_the_revisit_and_not_the_recent_frame():
    rng = np.random.default_rng(0)

    def place(seed: int) -> np.ndarray:
        r = np.random.default_rng(seed)
        pts = r.uniform(-40, 40, (3000, 3)).astype(np.float32)
        pts[:, 2] = r.uniform(-1.7, 6.0, 3000)
        return pts

    a, b, c = place(1), place(2), place(3)
    yaw = np.radians(90.0)
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]], np.float32)
    # frames: A, B, C, then A again turned by 90 deg (a revisit), then C again right after (too recent)
    scans = [a, b, c, a @ R.T + rng.normal(0, 0.02, a.shape).astype(np.float32), c]
    sc = ScanContextMethod()
    desc = [sc.describe(s) for s in scans]
    ends = lc.database_ends(np.array([0.0, 10, 20, 30, 31]), exclude_s=5.0)
    top1, dist = lc.scancontext_top1(desc, ends)
    assert top1[3] == 0 and dist[3] < 0.1
    assert ends[4] == 3 and top1[4] == 2  # frame 3 (1 s before) is not in its database; C of t = 20 is


def _walls(n: int = 4000, seed: int = 0) -> np.ndarray:
    """A scan of a closed room: walls 10-20 m away all round, within OverlapNet's field of view."""
    g = np.random.default_rng(seed)
    az = g.uniform(-np.pi, np.pi, n)
    r = 10.0 + 10.0 * (np.abs(np.sin(3 * az)))
    z = g.uniform(-1.5, 0.5, n)
    return np.c_[r * np.cos(az), r * np.sin(az), z, np.zeros(n)].astype(np.float32)


def test_overlap_of_a_scan_with_itself_with_half_of_it_and_with_another_place():
    from oreos.sensors.projection import project

    scan = _walls()
    img = project(scan, "overlapnet")
    assert lc.overlap(img, scan) == pytest.approx(1.0)
    # the other scan sees only the left half (y > 0): the pixels of the right half do not agree
    left = scan[scan[:, 1] > 0]
    share = float((project(left, "overlapnet") > 0).sum() / (img > 0).sum())
    assert lc.overlap(img, left) == pytest.approx(share) and 0.3 < share < 0.7
    # the same walls 5 m further out: no range agrees within 1 m
    far = scan.copy()
    far[:, :2] *= 1 + 5.0 / np.hypot(far[:, 0], far[:, 1])[:, None]
    assert lc.overlap(img, far) == 0.0


def test_overlap_positives_find_the_revisit_and_leave_out_the_recent_frames():
    scan = _walls()
    other = _walls(seed=1)
    other[:, :2] *= 1.7  # another room
    poses = np.repeat(np.eye(4)[None], 4, axis=0)
    poses[1, :3, 3] = [200.0, 0.0, 0.0]
    poses[2, :3, 3] = [0.0, 8.0, 0.0]  # near the first place, another room: within 30 m, no overlap
    scans = [scan, scan, other, scan]
    ends = lc.database_ends(np.array([0.0, 20.0, 40.0, 60.0]), 10.0)
    pos = lc.overlap_positives(scans, poses, ends)
    assert [p.tolist() for p in pos] == [[], [], [], [0]]
    # a frame 5 s old is left out by OverlapNet's 10 s
    ends = lc.database_ends(np.array([0.0, 20.0, 40.0, 45.0]), lc.OverlapProtocol().exclude_s)
    assert ends[3] == 2 and lc.overlap_positives(scans, poses, ends)[3].tolist() == [0]


def test_f1_against_a_ground_truth_of_positives():
    # queries 1-4 (frame 0 has no database); loops: 2 -> 0, 4 -> {0, 1}
    ends = np.array([0, 1, 2, 3, 4])
    positives = [np.array([], np.int64), np.array([], np.int64), np.array([0]), np.array([], np.int64),
                 np.array([0, 1])]
    top1 = np.array([0, 0, 0, 1, 1])
    dist = np.array([1.0, 0.3, 0.1, 0.2, 0.9])
    res = lc.evaluate_positives(top1, dist, positives, ends)
    assert res.correct.tolist() == [False, True, False, True] and res.revisits == 2
    # by distance: 0.1 (query 2 right: P 1, R 1/2, F1 2/3), 0.2 and 0.3 (3 and 1 wrong),
    # 0.9 (4 right: P 2/4, R 1, F1 2/3)
    assert res.f1_max == pytest.approx(2 / 3)
    with pytest.raises(ConfigError):
        lc.evaluate_positives(np.array([0, 1, 0, 0, 0]), dist, positives, ends)
