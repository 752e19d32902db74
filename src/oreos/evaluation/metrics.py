"""Place-recognition and yaw metrics as small pure functions.

Conventions shared by every function here:

* ``retrieved`` is an ``(Q, K)`` int array: for each query the indices of the
  map places a method returned, best first.
* ``correct`` is an ``(Q, K)`` bool array: whether each retrieved place is a
  true match (within the positive radius of the query's true pose); see
  :func:`correct_matrix`.
* ``scores`` are *distances* (lower = more similar): a query is declared a
  match when its top-1 distance is at most a threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.errors import ConfigError
from oreos.geometry import wrap_deg


def correct_matrix(
    retrieved: np.ndarray, query_xy: np.ndarray, map_xy: np.ndarray, radius_m: float
) -> np.ndarray:
    """``(Q, K)`` bool: retrieved map place ``retrieved[q, j]`` lies within ``radius_m`` of query ``q``.

    Entries of ``retrieved`` below 0 (a method returned fewer than K places)
    count as wrong.
    """
    retrieved = np.asarray(retrieved)
    if retrieved.ndim != 2:
        raise ConfigError(f"retrieved must be a (Q, K) array, got shape {retrieved.shape}")
    valid = retrieved >= 0
    safe = np.where(valid, retrieved, 0)
    diff = map_xy[safe] - query_xy[:, None, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    return valid & (dist <= radius_m)


def recall_at_k(correct: np.ndarray, k: int) -> float:
    """Fraction of queries with at least one true match among their first ``k`` places."""
    correct = np.asarray(correct, dtype=bool)
    if k < 1:
        raise ConfigError(f"k must be at least 1, got {k}")
    if correct.ndim != 2:
        raise ConfigError(f"correct must be a (Q, K) array, got shape {correct.shape}")
    if k > correct.shape[1]:
        raise ConfigError(f"recall@{k} needs at least {k} retrieved places per query, got {correct.shape[1]}")
    if correct.shape[0] == 0:
        return float("nan")
    return float(correct[:, :k].any(axis=1).mean())


def recall_curve(correct: np.ndarray, max_k: int) -> np.ndarray:
    """``(max_k,)`` recall@1 .. recall@max_k."""
    return np.array([recall_at_k(correct, k) for k in range(1, max_k + 1)], dtype=np.float64)


def one_percent_k(map_size: int) -> int:
    """The k of recall@1%: 1% of the map's places, rounded, at least 1."""
    return max(1, int(round(0.01 * map_size)))


@dataclass(frozen=True)
class PRCurve:
    """Precision-recall over a distance threshold on the top-1 match."""

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    f1_max: float
    f1_max_threshold: float
    auc: float


def precision_recall(
    top1_distance: np.ndarray,
    top1_correct: np.ndarray,
    *,
    n_positives: int | None = None,
) -> PRCurve:
    """Precision-recall of accepting the top-1 match when its distance is below a threshold.

    At threshold ``t`` a query is *declared* a match when ``distance <= t``;
    a declared match is a true positive when the place is correct and a false
    positive otherwise. Recall divides the true positives by ``n_positives``:
    the number of queries that have a true match in the map (default: every
    query). The thresholds are every distinct distance; the curve runs from
    the strictest threshold to the loosest. ``auc`` is the area under the
    precision-recall curve (step integration over recall, starting at recall 0
    with the first point's precision).
    """
    d = np.asarray(top1_distance, dtype=np.float64).ravel()
    c = np.asarray(top1_correct, dtype=bool).ravel()
    if d.shape != c.shape:
        raise ConfigError(f"distances {d.shape} and correctness {c.shape} differ in length")
    n_pos = len(d) if n_positives is None else int(n_positives)
    if len(d) == 0 or n_pos <= 0:
        nan = float("nan")
        empty = np.zeros(0)
        return PRCurve(empty, empty, empty, nan, nan, nan)
    order = np.argsort(d, kind="stable")
    d_sorted, c_sorted = d[order], c[order]
    # Keep the last index of every run of equal distances: a threshold accepts all of them.
    last = np.r_[np.nonzero(np.diff(d_sorted))[0], len(d_sorted) - 1]
    tp = np.cumsum(c_sorted)[last].astype(np.float64)
    declared = (last + 1).astype(np.float64)
    precision = tp / declared
    recall = tp / n_pos
    f1 = np.where(precision + recall > 0, 2 * precision * recall / np.maximum(precision + recall, 1e-12), 0.0)
    best = int(np.argmax(f1))
    r_prev = np.r_[0.0, recall[:-1]]
    auc = float(np.sum((recall - r_prev) * precision))
    return PRCurve(
        thresholds=d_sorted[last],
        precision=precision,
        recall=recall,
        f1_max=float(f1[best]),
        f1_max_threshold=float(d_sorted[last][best]),
        auc=auc,
    )


@dataclass(frozen=True)
class YawStats:
    """Absolute yaw error statistics (degrees) and the fraction of queries with an estimate."""

    mean_deg: float
    std_deg: float
    median_deg: float
    estimate_fraction: float
    count: int


def abs_yaw_error_deg(estimate_deg: np.ndarray, truth_deg: np.ndarray) -> np.ndarray:
    """``|wrap(estimate - truth)|`` in [0, 180] degrees, elementwise."""
    e = np.asarray(estimate_deg, dtype=np.float64) - np.asarray(truth_deg, dtype=np.float64)
    return np.abs(wrap_deg(e))


def yaw_stats(estimate_deg: np.ndarray, truth_deg: np.ndarray) -> YawStats:
    """Statistics of the yaw error; NaN estimates mean "no estimate" and only lower the fraction."""
    est = np.asarray(estimate_deg, dtype=np.float64).ravel()
    tru = np.asarray(truth_deg, dtype=np.float64).ravel()
    if est.shape != tru.shape:
        raise ConfigError(f"yaw estimates {est.shape} and truths {tru.shape} differ in length")
    has = np.isfinite(est)
    if len(est) == 0:
        nan = float("nan")
        return YawStats(nan, nan, nan, nan, 0)
    err = abs_yaw_error_deg(est[has], tru[has])
    if len(err) == 0:
        nan = float("nan")
        return YawStats(nan, nan, nan, 0.0, 0)
    return YawStats(
        mean_deg=float(err.mean()),
        std_deg=float(err.std()),
        median_deg=float(np.median(err)),
        estimate_fraction=float(has.mean()),
        count=int(has.sum()),
    )


def localization_success(
    place_distance_m: np.ndarray,
    yaw_error_after_icp_deg: np.ndarray,
    *,
    place_radius_m: float = 1.5,
    yaw_tol_deg: float = 2.5,
) -> np.ndarray:
    """The paper's success criterion: retrieved place within 1.5 m and yaw after ICP within 2.5 deg.

    NaN yaw errors (ICP not run or failed) count as failures.
    """
    d = np.asarray(place_distance_m, dtype=np.float64)
    y = np.asarray(yaw_error_after_icp_deg, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return (d <= place_radius_m) & np.isfinite(y) & (np.abs(y) <= yaw_tol_deg)
