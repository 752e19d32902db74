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
