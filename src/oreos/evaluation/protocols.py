"""The paper's evaluation protocols (Experiments section) and the modern metrics.

One run (:func:`run_evaluation`) feeds every protocol: each query scan is
rotated about its yaw axis by every angle of ``ProtocolConfig.rotations_deg``
and every method describes the rotated copy, retrieves ``max_k`` places, and
for a top-1 place near the query estimates the yaw (or the pose) and refines
it with the *same* ICP (:mod:`oreos.registration`, one prepared query cloud
shared by all methods). The per-(rotation, query) records then give:

1. **Metric global localization** (paper Fig. 4): recall against rotation at
   k = 1; success = retrieved place within ``positive_radius_m`` (1.5 m) of the
   query's true pose AND world yaw after ICP within ``yaw_tol_deg`` (2.5 deg).
2. **Place recognition** (Fig. 5): recall@1..25, mean and std over the
   rotated copies.
3. **Yaw estimation** (Table II): mean / std of |yaw error| before ICP over
   the queries whose top-1 place is correct (the yaw is measured against
   that place), and the fraction of them with an estimate.
4. **Runtime** (Table I): median ms per stage and method, totals as a ratio
   to OREOS.
5. **Modern metrics**: precision-recall over a threshold on the top-1
   descriptor distance, F1 max, AUC, recall@1, recall@1%.
6. **The demo's criteria on the same queries** (:func:`demo_criteria`): top-1
   place within ``demo_place_radius_m`` (3 m) and the pose after the one ICP
   within 1 m / 5 deg, as ``oreos demo`` counts (which, unlike this protocol,
   re-ranks, verifies k = 5 candidates and tries yaw hypotheses).

The split is :func:`oreos.evaluation.splits.make_split` (re-exported here).
A top-1 place farther than ``icp_radius_m`` (3 m) fails both criteria whatever
the yaw, so yaw and ICP run only for top-1 places that close (this also keeps
FPFH + RANSAC affordable).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from oreos.baselines.base import Method
from oreos.errors import ConfigError
from oreos.evaluation import metrics
from oreos.evaluation.splits import EvalSplit, ProtocolConfig, make_split, select_queries  # noqa: F401 (their API)
from oreos.geometry import relative_yaw_deg, rot_z, rotate_points_yaw, wrap_deg, yaw_deg_of
from oreos.registration import RegistrationConfig, prepare_source, prepare_target, register

log = logging.getLogger(__name__)


@dataclass
class MethodResult:
    """Every per-(rotation, query) record of one method. Arrays are (R, Q, ...)."""

    name: str
    has_yaw: bool
    rotations_deg: np.ndarray
    retrieved: np.ndarray
    """(R, Q, K) int64 map place indices, best first (-1: not evaluated)."""
    distances: np.ndarray
    """(R, Q, K) float64 descriptor distances."""
    correct: np.ndarray
    """(R, Q, K) bool: retrieved place within the positive radius."""
    evaluated: np.ndarray
    """(R, Q) bool: this (rotation, query) was run (FPFH may run a subset)."""
    yaw_estimate_deg: np.ndarray
    """(R, Q) yaw of the initial guess relative to the top-1 place; NaN = no estimate / not run."""
    yaw_truth_deg: np.ndarray
    """(R, Q) true yaw of the query relative to the top-1 place."""
    yaw_error_icp_deg: np.ndarray
    """(R, Q) |world yaw after ICP - truth|; NaN where ICP did not run."""
    translation_error_icp_m: np.ndarray
    """(R, Q) planar position error after ICP; NaN where ICP did not run."""
    success: np.ndarray
    """(R, Q) bool, the paper's criterion."""
    top1_distance_m: np.ndarray | None = None
    """(R, Q) planar distance of the top-1 place from the query (NaN: not run or nothing retrieved)."""
    pose_success: np.ndarray | None = None
    """(R, Q) bool: the pose after ICP within the demo's 1 m / 5 deg (``ProtocolConfig.demo_pose_tol_*``)."""
    timings_ms: dict[str, float] = field(default_factory=dict)
    """Median ms per stage (queries only)."""
    map_size: int = 0
    descriptor_bytes: int | None = None
    """In-memory bytes of one map place's descriptor (as this evaluation stores it)."""


def _empty_result(method: Method, R: int, Q: int, K: int, rotations: np.ndarray, map_size: int) -> MethodResult:
    nan = np.full((R, Q), np.nan)
    return MethodResult(
        name=method.name, has_yaw=method.has_yaw, rotations_deg=rotations,
        retrieved=np.full((R, Q, K), -1, dtype=np.int64), distances=np.full((R, Q, K), np.nan),
        correct=np.zeros((R, Q, K), dtype=bool), evaluated=np.zeros((R, Q), dtype=bool),
        yaw_estimate_deg=nan.copy(), yaw_truth_deg=nan.copy(), yaw_error_icp_deg=nan.copy(),
        translation_error_icp_m=nan.copy(), success=np.zeros((R, Q), dtype=bool), map_size=map_size,
        top1_distance_m=nan.copy(), pose_success=np.zeros((R, Q), dtype=bool),
    )


def subset_mask(R: int, Q: int, rotations: np.ndarray, n_queries: int, rotation_step_deg: float) -> np.ndarray:
    """(R, Q) mask: ``n_queries`` evenly spread queries at rotations that are multiples of the step
    (the pairs a slow method, FPFH + RANSAC, runs)."""
    mask = np.zeros((R, Q), dtype=bool)
    qs = np.unique(np.linspace(0, Q - 1, min(n_queries, Q)).round().astype(int)) if n_queries > 0 and Q else []
    rs = [i for i, a in enumerate(rotations) if abs((a / rotation_step_deg) - round(a / rotation_step_deg)) < 1e-6]
    for r in rs:
        mask[r, qs] = True
    return mask


def rotated_query_pose(T_world_query: np.ndarray, rotation_deg: float) -> np.ndarray:
    """World pose of a query scan whose points were rotated by ``rotation_deg`` about z.

    ``p_rot = Rz(a) p`` so ``T_world_rot = T_world_query Rz(-a)``.
    """
    return T_world_query @ rot_z(-rotation_deg)


def run_evaluation(
    split: EvalSplit,
    methods: Sequence[Method],
    config: ProtocolConfig,
    *,
    registration: RegistrationConfig | None = None,
    subsets: dict[str, np.ndarray] | None = None,
    on_map_place: Callable[[], None] | None = None,
    on_query: Callable[[], None] | None = None,
) -> dict[str, MethodResult]:
    """Run every method on the split; see the module docstring.

    ``subsets`` maps a method name to an (R, Q) bool mask of the (rotation,
    query) pairs it runs (default: all).
    """
    if not methods:
        raise ConfigError("no method to evaluate")
    # One thread: on a shared 2-core machine two threads measured 8x slower per ICP.
    reg = registration or RegistrationConfig(num_threads=1)
    rotations = np.asarray(config.rotations_deg, dtype=np.float64)
    R, Q, M = len(rotations), len(split.query_refs), len(split.map_refs)
    K = min(config.max_k, M)
    masks = {m.name: np.ones((R, Q), dtype=bool) for m in methods}
    for name, mask in (subsets or {}).items():
        if name in masks:
            if mask.shape != (R, Q):
                raise ConfigError(f"subset of {name!r} has shape {mask.shape}, expected {(R, Q)}")
            masks[name] = mask.astype(bool)

    # Map: read every place once, describe it with every method, prepare it for ICP.
    targets = []
    descs: dict[str, list] = {m.name: [] for m in methods}
    for ref in split.map_refs:
        pts = split.read(ref)
        targets.append(prepare_target(pts, reg))
        for m in methods:
            descs[m.name].append(m.describe_map(pts))
        if on_map_place:
            on_map_place()
    map_xy = split.map_poses[:, :2, 3]
    results = {m.name: _empty_result(m, R, Q, K, rotations, M) for m in methods}
    for m in methods:
        m.build_map(descs[m.name], lambda i, _s=split: _s.read(_s.map_refs[i]))
        m.reset_timers()
        results[m.name].descriptor_bytes = m.descriptor_bytes(descs[m.name][0])
    del descs

    for qi, ref in enumerate(split.query_refs):
        points = split.read(ref)
        T_wq = split.query_poses[qi]
        for ri, angle in enumerate(rotations):
            todo = [m for m in methods if masks[m.name][ri, qi]]
            if not todo:
                continue
            rot_pts = rotate_points_yaw(points, float(angle))
            T_wq_rot = rotated_query_pose(T_wq, float(angle))
            true_yaw_world = yaw_deg_of(T_wq_rot)
            source = None
            source_ms = 0.0
            for m in todo:
                res = results[m.name]
                res.evaluated[ri, qi] = True
                desc = m.describe(rot_pts)
                ret = m.retrieve(desc, K)
                n = len(ret.indices)
                res.retrieved[ri, qi, :n] = ret.indices
                res.distances[ri, qi, :n] = ret.distances
                res.correct[ri, qi] = metrics.correct_matrix(
                    res.retrieved[ri, qi][None], T_wq[None, :2, 3], map_xy, config.positive_radius_m)[0]
                if n == 0:
                    continue
                top = int(ret.indices[0])
                T_wm = split.map_poses[top]
                place_m = float(np.hypot(*(T_wm[:2, 3] - T_wq[:2, 3])))
                res.top1_distance_m[ri, qi] = place_m
                if place_m > config.icp_radius_m:
                    continue
                res.yaw_truth_deg[ri, qi] = relative_yaw_deg(T_wm, T_wq_rot)
                T_init = m.estimate_pose(desc, top)
                if T_init is not None:
                    res.yaw_estimate_deg[ri, qi] = wrap_deg(yaw_deg_of(T_init))
                if source is None:
                    t0 = time.perf_counter()
                    source = prepare_source(rot_pts, reg)
                    source_ms = (time.perf_counter() - t0) * 1000.0
                icp = register(targets[top], source, np.eye(4) if T_init is None else T_init, reg)
                m.timer.add("icp", source_ms + icp.time_ms)
                T_w_est = T_wm @ icp.T_target_source
                yaw_err = float(metrics.abs_yaw_error_deg(yaw_deg_of(T_w_est), true_yaw_world))
                t_err = float(np.hypot(*(T_w_est[:2, 3] - T_wq_rot[:2, 3])))
                res.yaw_error_icp_deg[ri, qi] = yaw_err
                res.translation_error_icp_m[ri, qi] = t_err
                res.success[ri, qi] = bool(metrics.localization_success(
                    place_m, yaw_err, place_radius_m=config.positive_radius_m, yaw_tol_deg=config.yaw_tol_deg))
                res.pose_success[ri, qi] = t_err <= config.demo_pose_tol_m and yaw_err <= config.demo_pose_tol_deg
        if on_query:
            on_query()
    for m in methods:
        results[m.name].timings_ms = m.timings_ms()
    return results


# ----------------------------------------------------------------------------- summaries


def localization_recall(res: MethodResult) -> np.ndarray:
    """(R,) recall at k = 1 per query rotation (over the evaluated queries; NaN if none)."""
    return rate_per_rotation(res.success, res.evaluated)


def rate_per_rotation(hits: np.ndarray, evaluated: np.ndarray) -> np.ndarray:
    """(R,) share of the evaluated (rotation, query) pairs that are ``hits``, per rotation (NaN: none evaluated)."""
    n = evaluated.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, (hits & evaluated).sum(axis=1) / np.maximum(n, 1), np.nan)


def demo_criteria(res: MethodResult, place_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(R,) per rotation: top-1 place within ``place_radius_m`` and pose after the one ICP within the demo's
    tolerances (``res.pose_success``), as shares of the evaluated queries."""
    with np.errstate(invalid="ignore"):
        near = np.nan_to_num(res.top1_distance_m, nan=np.inf) <= place_radius_m
    return rate_per_rotation(near, res.evaluated), rate_per_rotation(res.pose_success, res.evaluated)


def place_recognition(res: MethodResult, max_k: int = 25) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) over the rotations of recall@1..max_k, each (max_k,)."""
    k = min(max_k, res.correct.shape[2])
    curves = []
    for r in range(len(res.rotations_deg)):
        ev = res.evaluated[r]
        if ev.any():
            curves.append(metrics.recall_curve(res.correct[r][ev], k))
    if not curves:
        return np.full(k, np.nan), np.full(k, np.nan)
    c = np.stack(curves)
    return c.mean(axis=0), c.std(axis=0)


def yaw_summary(res: MethodResult) -> tuple[metrics.YawStats, np.ndarray]:
    """Table II over every correct top-1 retrieval, and the (R,) mean |error| per rotation."""
    ok = res.evaluated & res.correct[:, :, 0]
    overall = metrics.yaw_stats(res.yaw_estimate_deg[ok], res.yaw_truth_deg[ok])
    per_rot = np.array([
        metrics.yaw_stats(res.yaw_estimate_deg[r][ok[r]], res.yaw_truth_deg[r][ok[r]]).mean_deg
        for r in range(len(res.rotations_deg))
    ])
    return overall, per_rot


@dataclass(frozen=True)
class ModernMetrics:
    recall_at_1: float
    recall_at_1pct: float
    one_percent_k: int
    f1_max: float
    auc: float
    pr: metrics.PRCurve


def modern_metrics(res: MethodResult) -> ModernMetrics:
    """PR over the top-1 distance, F1 max, AUC, recall@1 and recall@1%, pooled over rotations.

    Every query has a true match in the map (the split keeps only those), so
    recall divides by the number of evaluated (rotation, query) pairs.
    """
    ev = res.evaluated
    correct = res.correct[ev]
    k1p = min(metrics.one_percent_k(res.map_size), correct.shape[1]) if correct.size else 1
    pr = metrics.precision_recall(res.distances[ev][:, 0], correct[:, 0])
    r1 = metrics.recall_at_k(correct, 1) if correct.size else float("nan")
    r1p = metrics.recall_at_k(correct, k1p) if correct.size else float("nan")
    return ModernMetrics(r1, r1p, k1p, pr.f1_max, pr.auc, pr)


def runtime_table(results: dict[str, MethodResult], reference: str = "oreos") -> dict[str, dict[str, float]]:
    """Per method: the median ms per stage, ``total`` (their sum) and ``ratio_to_<reference>``."""
    table: dict[str, dict[str, float]] = {}
    for name, res in results.items():
        row = dict(res.timings_ms)
        row["total"] = float(sum(res.timings_ms.values()))
        table[name] = row
    ref = table.get(reference, {}).get("total")
    for row in table.values():
        row[f"ratio_to_{reference}"] = row["total"] / ref if ref else float("nan")
    return table
