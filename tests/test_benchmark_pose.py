"""The benchmark's pose table (from the true place) and its real-frame cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from oreos.evaluation.benchmark_pose import FPFH, fpfh_available, pose_table, subset, summary
from oreos.evaluation.benchmark_real import DISTRACTOR_OFFSET_M, REAL_HEADINGS_DEG, real_cases
from oreos.evaluation.damage import get_conditions
from oreos.localization.localizer import load_model


def test_summary_counts_a_missing_estimate_as_wrong():
    s = summary([1.0, 7.0, float("nan"), 3.0], [0.5, 0.2, float("nan"), 2.0], [10.0, 20.0, 30.0, 40.0], 4)
    assert s["estimated"] == 0.75
    assert s["within_5deg"] == 0.5  # 1 and 3 deg; the missing one is wrong
    assert s["within_1m_5deg"] == 0.25  # 3 deg but 2 m away is wrong
    assert s["yaw_err_median_deg"] == 3.0 and s["t_err_median_m"] == 0.5
    assert s["ms_median"] == 25.0
    assert "within_1m_5deg" not in summary([1.0], None, [1.0], 1)
    assert math.isnan(summary([float("nan")], None, [1.0], 1)["yaw_err_median_deg"])


def test_subset_spreads_and_never_repeats():
    assert subset(10, 3).tolist() == [0, 4, 9] or subset(10, 3).tolist() == [0, 5, 9]
    assert subset(3, 10).tolist() == [0, 1, 2]
    assert subset(0, 5).tolist() == []


def test_real_cases_kitti08_loop_has_one_true_place(shared_data):
    cases = {c.name: c for c in real_cases(shared_data)}
    assert {"kitti00", "kitti08-loop", "mulran-kaist03"} <= set(cases)
    loop = cases["kitti08-loop"].split
    assert len(loop.query_refs) == len(REAL_HEADINGS_DEG)
    d = np.linalg.norm(loop.map_poses[:, :2, 3] - loop.query_poses[0, :2, 3], axis=1)
    assert (d <= 3.0).sum() == 1 and int(np.argmin(d)) == len(loop.map_refs) - 1  # frame 720, the last place
    assert d[:-1].min() > DISTRACTOR_OFFSET_M / 2  # the KITTI 00 distractors are never a true match
    mulran = cases["mulran-kaist03"].split
    assert len(mulran.map_refs) == 11 and len(mulran.query_refs) == 10 * len(REAL_HEADINGS_DEG)


def test_pose_from_the_true_place_on_real_kitti(shared_data):
    """From the true place the shipped yaw and FPFH + RANSAC's pose are right (a wrong truth, e.g. the heading's
    sign flipped, would put every random heading far off). The yaw needs no training: a random initialisation
    of the equivariant model is as right here (measured 0.18 vs 0.10 deg median), so no control is asserted."""
    torch.set_num_threads(1)
    split = next(c.split for c in real_cases(shared_data) if c.name == "kitti00")
    shipped = load_model(arch="oreos-eq")
    conds = get_conditions(["clean"])
    with_fpfh = fpfh_available()
    res = pose_table(split, shipped, "oreos-eq", conds, 8, "test-pose", with_fpfh=with_fpfh)
    ours, sc = res["oreos-eq"]["clean"], res["scancontext"]["clean"]
    assert ours["trials"] == 8 and ours["within_5deg"] == 1.0 and ours["yaw_err_median_deg"] < 1.0
    assert sc["within_5deg"] >= 0.75
    if not with_fpfh:
        pytest.skip("Open3D (the baselines extra) is not installed: no FPFH + RANSAC check")
    fp = res[FPFH]["clean"]
    assert fp["within_1m_5deg"] >= 0.75 and fp["t_err_median_m"] < 1.0
