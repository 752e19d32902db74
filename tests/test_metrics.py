"""Metrics on hand-made cases with numbers computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.errors import ConfigError
from oreos.evaluation import metrics


def test_correct_matrix_uses_planar_radius_and_ignores_missing():
    map_xy = np.array([[0.0, 0.0], [10.0, 0.0], [1.5, 0.0]])
    query_xy = np.array([[0.0, 0.0]])
    retrieved = np.array([[1, 2, 0, -1]])
    c = metrics.correct_matrix(retrieved, query_xy, map_xy, 1.5)
    assert c.tolist() == [[False, True, True, False]]  # 1.5 m exactly counts, -1 is no place


def test_recall_at_k_known_values():
    correct = np.array([
        [True, False, False],
        [False, False, True],
        [False, True, False],
        [False, False, False],
    ])
    assert metrics.recall_at_k(correct, 1) == pytest.approx(0.25)
    assert metrics.recall_at_k(correct, 2) == pytest.approx(0.5)
    assert metrics.recall_at_k(correct, 3) == pytest.approx(0.75)
    np.testing.assert_allclose(metrics.recall_curve(correct, 3), [0.25, 0.5, 0.75])


def test_recall_at_k_bad_k_names_the_problem():
    with pytest.raises(ConfigError, match="k must be at least 1"):
        metrics.recall_at_k(np.ones((2, 3), bool), 0)
    with pytest.raises(ConfigError, match="needs at least 5 retrieved places"):
        metrics.recall_at_k(np.ones((2, 3), bool), 5)


def test_one_percent_k():
    assert metrics.one_percent_k(50) == 1
    assert metrics.one_percent_k(1000) == 10
    assert metrics.one_percent_k(2460) == 25


def test_precision_recall_f1_max_and_auc_by_hand():
    # sorted by distance: T, T, F, T, F  (5 queries, all have a true match)
    d = np.array([0.4, 0.1, 0.3, 0.2, 0.5])
    c = np.array([True, True, False, True, False])
    # order by d: 0.1 T, 0.2 T, 0.3 F, 0.4 T, 0.5 F
    pr = metrics.precision_recall(d, c)
    np.testing.assert_allclose(pr.precision, [1.0, 1.0, 2 / 3, 3 / 4, 3 / 5])
    np.testing.assert_allclose(pr.recall, [0.2, 0.4, 0.4, 0.6, 0.6])
    # F1: 2*1*.2/1.2=.3333, 2*.4/1.4=.5714, 2*(2/3)(.4)/(2/3+.4)=.5, 2*.75*.6/1.35=.6667, 2*.6*.6/1.2=.6
    assert pr.f1_max == pytest.approx(2 / 3)
    assert pr.f1_max_threshold == pytest.approx(0.4)
    # AUC (step): .2*1 + .2*1 + 0 + .2*.75 + 0 = 0.55
    assert pr.auc == pytest.approx(0.55)


def test_precision_recall_ties_and_positives():
    d = np.array([0.1, 0.1, 0.2])
    c = np.array([True, False, True])
    pr = metrics.precision_recall(d, c, n_positives=4)
    np.testing.assert_allclose(pr.thresholds, [0.1, 0.2])
    np.testing.assert_allclose(pr.precision, [0.5, 2 / 3])
    np.testing.assert_allclose(pr.recall, [0.25, 0.5])


def test_perfect_retrieval_has_f1_and_auc_one():
    pr = metrics.precision_recall(np.array([0.1, 0.2, 0.3]), np.ones(3, bool))
    assert pr.f1_max == pytest.approx(1.0)
    assert pr.auc == pytest.approx(1.0)


def test_yaw_error_wraps_and_stats_count_missing_estimates():
    err = metrics.abs_yaw_error_deg(np.array([179.0, -170.0, 10.0]), np.array([-179.0, 170.0, 10.0]))
    np.testing.assert_allclose(err, [2.0, 20.0, 0.0])
    st = metrics.yaw_stats(np.array([12.0, np.nan, -5.0, np.nan]), np.array([10.0, 0.0, -1.0, 3.0]))
    assert st.mean_deg == pytest.approx(3.0)
    assert st.std_deg == pytest.approx(1.0)
    assert st.estimate_fraction == pytest.approx(0.5)
    assert st.count == 2


def test_localization_success_criteria_boundaries():
    d = np.array([1.5, 1.51, 0.2, 0.2, 0.2])
    y = np.array([2.5, 0.0, 2.51, np.nan, -1.0])
    assert metrics.localization_success(d, y).tolist() == [True, False, False, False, True]
