"""The benchmark: retrieval and verified localization of every model, its random control and Scan Context.

For each world of a :class:`~oreos.evaluation.benchmark_worlds.ModeSpec` and
each damage condition (:mod:`oreos.evaluation.damage`, every query at a
random heading drawn from a seed of its own), every *row* ranks the whole map
for every query:

* a learned model (each shipped model and the same architecture at random
  initialisation, two seeds) by the distance of ``v`` (ranker ``v``) and,
  where ``w`` is yaw-equivariant, by ``v`` then the aligned correlation of
  ``w`` over the first candidates (ranker ``rerank``, :mod:`oreos.localization.retrieval`);
* Scan Context (ring key, then the column-shift distance).

Retrieval metrics are computed at k = 1 from the ranking alone (recall@1,
@5, @1 %, F1 max and AUC over the top-1 distance), separately from the
*verified* result of the whole :class:`~oreos.localization.localizer.Localizer` (default k,
ICP) on a subset of the queries: success, wrong pose reported as success,
latency median / p90.

:func:`run_benchmark` returns plain dicts (JSON-ready); the report is written
by :mod:`oreos.evaluation.benchmark_report`.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation import metrics
from oreos.evaluation.benchmark_worlds import POSITIVE_RADIUS_M
from oreos.evaluation.damage import Condition
from oreos.evaluation.protocols import EvalSplit, rotated_query_pose
from oreos.geometry import relative_yaw_deg, rotate_points_yaw, wrap_deg
from oreos.map.place_map import describe_images, scan_to_input
from oreos.models.base import DescriptorModel
from oreos.localization.retrieval import can_rerank, rerank
from oreos.sensors.lookup import get_sensor

log = logging.getLogger(__name__)

MAX_K = 25
"""Places kept per query (recall@1..25 and recall@1 % up to 2,500-place maps)."""
SCANCONTEXT = "scancontext"


@dataclass
class ModelRow:
    """A learned model as a benchmark row: ``label`` (e.g. ``oreos-eq``, ``oreos-eq random-0``) and its weights."""

    label: str
    arch: str
    model: DescriptorModel
    control: bool
    """True for a random initialisation (the control of its architecture)."""


def random_control(model: DescriptorModel, seed: int) -> DescriptorModel:
    """The same architecture and config as ``model`` at a fresh random initialisation (seeded), eval mode."""
    from oreos.models.registry import build_model

    torch.manual_seed(seed)
    return build_model(model.config).eval()


def query_seed(world: str, condition: str, query: int) -> int:
    """The seed of one damaged query: a function of its world, condition and number only."""
    return zlib.crc32(f"{world}/{condition}/{query}".encode())


def damaged_query(points: np.ndarray, condition: Condition, seed: int,
                  heading_deg: float | None = None) -> tuple[np.ndarray, float]:
    """The query scan under ``condition`` at a random heading (or ``heading_deg``); returns points and heading."""
    rng = np.random.default_rng(seed)
    drawn = float(rng.uniform(0.0, 360.0))
    heading = drawn if heading_deg is None else float(heading_deg)
    return rotate_points_yaw(condition.apply(points, rng), heading).astype(np.float32), heading


# ----------------------------------------------------------------------------- rankings


@dataclass
class Ranking:
    """The first ``K`` map places of every query, best first, and the top-1's yaw estimate."""

    indices: np.ndarray
    """(Q, K) int64."""
    distances: np.ndarray
    """(Q, K) float64 (lower = more similar)."""
    yaw_delta_deg: np.ndarray
    """(Q,) the method's yaw of the query in its top-1 place's frame (NaN: none)."""
    ms_per_query: float = float("nan")


def rank_by_v(v_map: np.ndarray, v_query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact kNN of every query row among the map rows: ``(Q, k)`` indices and Euclidean distances."""
    d2 = (np.sum(v_query ** 2, axis=1)[:, None] + np.sum(v_map ** 2, axis=1)[None, :]
          - 2.0 * v_query @ v_map.T)
    k = min(k, v_map.shape[0])
    idx = np.argpartition(d2, k - 1, axis=1)[:, :k]
    part = np.take_along_axis(d2, idx, axis=1)
    order = np.argsort(part, axis=1, kind="stable")
    idx = np.take_along_axis(idx, order, axis=1)
    return idx.astype(np.int64), np.sqrt(np.maximum(np.take_along_axis(part, order, axis=1), 0.0))


def model_rankings(model: DescriptorModel, v_map: np.ndarray, w_map: np.ndarray, v_q: np.ndarray,
                   w_q: np.ndarray, k: int, rerank_n: int) -> dict[str, Ranking]:
    """The ``v`` ranking and, when the model supports it, the re-ranked one."""
    t0 = time.perf_counter()
    idx, dist = rank_by_v(v_map, v_q, max(k, rerank_n))
    ms_v = 1e3 * (time.perf_counter() - t0) / max(len(v_q), 1)
    with torch.inference_mode():
        yaw_v, _ = model.estimate_yaw(torch.from_numpy(w_q), torch.from_numpy(w_map[idx[:, 0]].astype(np.float32)))
    out = {"v": Ranking(idx[:, :k], dist[:, :k], yaw_v.double().numpy(), ms_v)}
    if can_rerank(model) and rerank_n > 1:
        t0 = time.perf_counter()
        r_idx = np.zeros((len(v_q), k), np.int64)
        r_dist = np.zeros((len(v_q), k))
        r_yaw = np.zeros(len(v_q))
        for q in range(len(v_q)):
            ranked = rerank(model, w_q[q], idx[q, :rerank_n], w_map)  # the localizer's own re-ranking
            top = min(k, len(ranked.indices))
            r_idx[q, :top] = ranked.indices[:top]
            r_dist[q, :top] = ranked.distances[:top]
            r_yaw[q] = ranked.delta_deg[0]
            rest = idx[q, top:k]  # fewer re-ranked places than k: the rest keeps the v order, ranked last
            r_idx[q, top:top + len(rest)] = rest
            r_dist[q, top:top + len(rest)] = 2.0
        out["rerank"] = Ranking(r_idx, r_dist, r_yaw, ms_v + 1e3 * (time.perf_counter() - t0) / max(len(v_q), 1))
    return out


def describe_all(model: DescriptorModel, images: np.ndarray, batch: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """``v`` float32 and ``w`` float16 (as a map stores it) of a ``(N, rows, cols)`` stack of inputs."""
    vs, ws = [], []
    for a in range(0, len(images), batch):
        v, w = describe_images(model, images[a:a + batch].astype(np.float32))
        vs.append(v)
        ws.append(w.astype(np.float16))
    return np.concatenate(vs), np.concatenate(ws)


# ----------------------------------------------------------------------------- metrics


def retrieval_metrics(ranking: Ranking, query_xy: np.ndarray, map_xy: np.ndarray,
                      yaw_truth_deg: np.ndarray, radius_m: float = POSITIVE_RADIUS_M) -> dict[str, float]:
    """recall@1, @5, @1 %, F1 max, AUC and the yaw error of correct top-1s, of one ranking."""
    correct = metrics.correct_matrix(ranking.indices, query_xy, map_xy, radius_m)
    k1pct = min(metrics.one_percent_k(len(map_xy)), correct.shape[1])
    pr = metrics.precision_recall(ranking.distances[:, 0], correct[:, 0])
    ok = correct[:, 0] & np.isfinite(ranking.yaw_delta_deg)
    yaw_err = metrics.abs_yaw_error_deg(ranking.yaw_delta_deg[ok], yaw_truth_deg[ok])
    return {
        "queries": int(len(correct)),
        "recall_at_1": metrics.recall_at_k(correct, 1),
        "recall_at_5": metrics.recall_at_k(correct, min(5, correct.shape[1])),
        "recall_at_1pct": metrics.recall_at_k(correct, k1pct),
        "k_1pct": int(k1pct),
        "f1_max": pr.f1_max,
        "auc": pr.auc,
        "yaw_err_median_deg": float(np.median(yaw_err)) if len(yaw_err) else float("nan"),
        "yaw_err_p90_deg": float(np.percentile(yaw_err, 90)) if len(yaw_err) else float("nan"),
        "ms_per_query_search": float(ranking.ms_per_query),
    }


# ----------------------------------------------------------------------------- one world


@dataclass
class WorldData:
    """Everything a world's rankings need, computed once: inputs, Scan Contexts, truths."""

    map_images: np.ndarray
    """(M, rows, cols) float16 normalised inputs of the map places."""
    map_sc: list
    query_images: dict[str, np.ndarray]
    """condition -> (Q, rows, cols) float16."""
    query_sc: dict[str, list]
    headings: dict[str, np.ndarray]
    """condition -> (Q,) heading (deg) each damaged query was turned by."""


def prepare_world(split: EvalSplit, conditions: list[Condition], *, sensor: str, max_range_m: float,
                  sc: ScanContextMethod, world: str, on_step: Callable[[], None] | None = None,
                  headings_deg: np.ndarray | None = None) -> WorldData:
    """Project and Scan-Context every map place and every damaged query once.

    Queries are turned to random headings, or to ``headings_deg[q]`` where given (the real-frame table).
    """
    preset = get_sensor(sensor)
    map_images, map_sc = [], []
    for ref in split.map_refs:
        pts = split.read(ref)
        map_images.append(scan_to_input(pts, preset, max_range_m).astype(np.float16))
        map_sc.append(sc.describe_map(pts))
        if on_step:
            on_step()
    q_images = {c.name: [] for c in conditions}
    q_sc = {c.name: [] for c in conditions}
    headings = {c.name: [] for c in conditions}
    for qi, ref in enumerate(split.query_refs):
        pts = split.read(ref)
        for c in conditions:
            dmg, heading = damaged_query(pts, c, query_seed(world, c.name, qi),
                                         None if headings_deg is None else float(headings_deg[qi]))
            q_images[c.name].append(scan_to_input(dmg, preset, max_range_m).astype(np.float16))
            q_sc[c.name].append(sc.describe(dmg))
            headings[c.name].append(heading)
        if on_step:
            on_step()
    return WorldData(np.stack(map_images), map_sc, {k: np.stack(v) for k, v in q_images.items()}, q_sc,
                     {k: np.asarray(v) for k, v in headings.items()})


def yaw_truth_of_top1(split: EvalSplit, top1: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """True yaw of each rotated query in its top-1 place's frame (the target of the yaw estimate)."""
    out = np.full(len(top1), np.nan)
    for q, (m, h) in enumerate(zip(top1, headings)):
        if m >= 0:
            out[q] = relative_yaw_deg(split.map_poses[int(m)], rotated_query_pose(split.query_poses[q], h))
    return out


def scancontext_ranking(sc: ScanContextMethod, queries: list, k: int) -> Ranking:
    """Scan Context's ranking (ring key, then shift distance) and yaw of the top-1."""
    idx = np.full((len(queries), k), -1, np.int64)
    dist = np.full((len(queries), k), np.inf)
    yaw = np.full(len(queries), np.nan)
    t0 = time.perf_counter()
    for q, desc in enumerate(queries):
        ret = sc.retrieve(desc, k)
        n = min(k, len(ret.indices))
        idx[q, :n] = ret.indices[:n]
        dist[q, :n] = ret.distances[:n]
        if n:
            yaw[q] = wrap_deg(sc.estimate_yaw(desc, int(ret.indices[0])))
    return Ranking(idx, dist, yaw, 1e3 * (time.perf_counter() - t0) / max(len(queries), 1))


def evaluate_world(split: EvalSplit, data: WorldData, rows: list[ModelRow], sc: ScanContextMethod,
                   conditions: list[Condition], *, rerank_n: int) -> dict[str, dict[str, dict[str, float]]]:
    """``{row name: {condition: metrics}}`` of every ranking of every row on one world."""
    map_xy = split.map_poses[:, :2, 3]
    q_xy = split.query_poses[:, :2, 3]
    k = min(MAX_K, len(map_xy))
    out: dict[str, dict[str, dict[str, float]]] = {}

    def record(name: str, cond: str, ranking: Ranking) -> None:
        truth = yaw_truth_of_top1(split, ranking.indices[:, 0], data.headings[cond])
        out.setdefault(name, {})[cond] = retrieval_metrics(ranking, q_xy, map_xy, truth)

    sc.build_map(data.map_sc, lambda i: split.read(split.map_refs[i]))
    for c in conditions:
        record(SCANCONTEXT, c.name, scancontext_ranking(sc, data.query_sc[c.name], k))
    for row in rows:
        v_map, w_map = describe_all(row.model, data.map_images)
        for c in conditions:
            v_q, w_q = describe_all(row.model, data.query_images[c.name])
            for ranker, ranking in model_rankings(row.model, v_map, w_map, v_q, w_q.astype(np.float32), k,
                                                  rerank_n).items():
                record(f"{row.label} / {ranker}", c.name, ranking)
    return out

