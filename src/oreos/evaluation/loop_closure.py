"""Loop-closure detection on one drive, the way Scan Context's paper evaluates it on KITTI 00.

Every frame of a drive is a query, in driving order; its database is every
earlier frame except the most recent ones (Scan Context's evaluator skips the
last 50 frames, 5 s at KITTI's 10 Hz, so that the frames just driven are not
"revisits"). The query's top-1 match is *declared* a loop when its descriptor
distance is below a threshold; a declared loop is a true positive when the
matched frame lies within ``positive_m`` of the query (5 m in the authors'
evaluator) and a false positive otherwise. A query whose database holds a
frame within ``positive_m`` is a real revisit: recall divides the true
positives by the number of real revisits. F1 max is the best F1 over every
threshold (:func:`oreos.evaluation.metrics.precision_recall`).

The published F1 max figures on real KITTI 00 (Scan Context 0.835, OverlapNet
0.865, OverlapTransformer 0.877: OverlapNet's paper measured all three, and
OverlapTransformer's repeats them) were measured with OverlapNet's ground truth
instead (:class:`OverlapProtocol`): a match is a true loop when the two scans
overlap (at least 0.3 of the query's range image agrees within 1 m with the
other scan projected into it) and lie within 30 m, and the database leaves out
the last 100 frames (10 s). :func:`overlap_positives` makes that ground truth
from a drive's scans and poses; :func:`evaluate_positives` scores against it.

Both differ from the benchmark's map / query splits (a map of first visits,
queries at random headings): they are loop closure on one drive, so the
simulator can be calibrated against the published figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from oreos.baselines.scancontext import ScanContextDescriptor, refine_shift, shift_distances
from oreos.errors import ConfigError
from oreos.evaluation.metrics import PRCurve, precision_recall
from oreos.models.base import DescriptorModel
from oreos.sensors.projection import project
from oreos.localization.retrieval import can_rerank, rerank
from oreos.sensors.lookup import get_sensor

PUBLISHED_F1_KITTI00: dict[str, float] = {"scancontext": 0.835, "overlapnet": 0.865, "overlaptransformer": 0.877}
"""F1 max on real KITTI 00 as published (the numbers the issue on realism quotes)."""


@dataclass(frozen=True)
class LoopProtocol:
    """Which frames are a query's database and which matches are true."""

    positive_m: float = 5.0
    """A match within this distance of the query is a true loop (Scan Context's evaluator: 5 m)."""
    exclude_frames: int = 50
    """The most recent frames left out of the database (Scan Context: 50)."""
    frame_rate_hz: float = 10.0
    """The rate those frames are counted at (KITTI: 10 Hz); a subsampled drive excludes the same time."""

    def __post_init__(self) -> None:
        if self.positive_m <= 0 or self.exclude_frames < 0 or self.frame_rate_hz <= 0:
            raise ConfigError(f"bad loop-closure protocol {self}")

    @property
    def exclude_s(self) -> float:
        return self.exclude_frames / self.frame_rate_hz


@dataclass(frozen=True)
class OverlapProtocol:
    """OverlapNet's loop-closure ground truth on KITTI (``loop_gt_seq00_0.3overlap_inactive``)."""

    min_overlap: float = 0.3
    """A match is a true loop when the scans overlap more than this."""
    radius_m: float = 30.0
    """Only frames this close are looked at for overlap."""
    exclude_frames: int = 100
    """The most recent frames left out of the database (OverlapNet: 100)."""
    frame_rate_hz: float = 10.0
    agree_m: float = 1.0
    """Pixels whose ranges agree within this count as overlapping."""
    sensor: str = "overlapnet"
    """The range image the overlap is counted on (OverlapNet's: 64 x 900, +3..-25 deg, 50 m)."""

    def __post_init__(self) -> None:
        if not 0 < self.min_overlap < 1 or self.radius_m <= 0 or self.exclude_frames < 0 or self.agree_m <= 0:
            raise ConfigError(f"bad overlap protocol {self}")

    @property
    def exclude_s(self) -> float:
        return self.exclude_frames / self.frame_rate_hz


@dataclass(frozen=True)
class LoopResult:
    """Top-1 of every query with a database, and its verdict."""

    queries: np.ndarray
    """(Q,) frame indices that had a non-empty database."""
    top1: np.ndarray
    """(Q,) the matched frame."""
    distance: np.ndarray
    """(Q,) the descriptor distance of the match (lower is more similar)."""
    correct: np.ndarray
    """(Q,) bool: the match lies within the positive distance."""
    revisit: np.ndarray
    """(Q,) bool: the database holds a frame within the positive distance."""
    pr: PRCurve

    @property
    def f1_max(self) -> float:
        return self.pr.f1_max

    @property
    def revisits(self) -> int:
        return int(self.revisit.sum())


def database_ends(times_s: np.ndarray, exclude_s: float) -> np.ndarray:
    """For every frame ``i`` the size of its database, a prefix in time order: the frames of ``t_j <= t_i - exclude_s``."""
    t = np.asarray(times_s, dtype=np.float64)
    if t.ndim != 1 or (len(t) > 1 and np.any(np.diff(t) < 0)):
        raise ConfigError("loop closure needs the frames' times in driving order")
    return np.searchsorted(t, t - exclude_s + 1e-9, side="right").astype(np.int64)


def revisits(xy: np.ndarray, ends: np.ndarray, positive_m: float) -> np.ndarray:
    """Whether each frame's database holds a frame within ``positive_m`` (a real revisit)."""
    xy = np.asarray(xy, dtype=np.float64)
    out = np.zeros(len(xy), bool)
    for i, e in enumerate(ends):
        if e > 0:
            out[i] = bool((np.hypot(*(xy[:e] - xy[i]).T) <= positive_m).any())
    return out


def evaluate(top1: np.ndarray, distance: np.ndarray, xy: np.ndarray, ends: np.ndarray,
             protocol: LoopProtocol) -> LoopResult:
    """The verdict of per-frame top-1 matches (``top1[i]`` must lie in frame ``i``'s database)."""
    xy = np.asarray(xy, dtype=np.float64)
    q = np.flatnonzero(ends > 0)
    t1 = np.asarray(top1, dtype=np.int64)[q]
    if np.any(t1 >= ends[q]) or np.any(t1 < 0):
        raise ConfigError("a top-1 match lies outside its query's database")
    d = np.asarray(distance, dtype=np.float64)[q]
    correct = np.hypot(*(xy[t1] - xy[q]).T) <= protocol.positive_m
    rev = revisits(xy, ends, protocol.positive_m)[q]
    pr = precision_recall(d, correct, n_positives=int(rev.sum()))
    return LoopResult(q, t1, d, correct, rev, pr)


def overlap(query_image: np.ndarray, other_in_query_frame: np.ndarray, sensor: str = "overlapnet",
            agree_m: float = 1.0) -> float:
    """OverlapNet's overlap: the share of the query's valid pixels where the other scan (its points in the query's
    frame), projected alike, returns a range within ``agree_m`` of the query's."""
    valid = query_image > 0
    n = int(valid.sum())
    if n == 0:
        return 0.0
    other = project(other_in_query_frame, sensor)
    both = valid & (other > 0)
    return float((np.abs(other[both] - query_image[both]) < agree_m).sum() / n)


def overlap_positives(scans: list[np.ndarray], poses: np.ndarray, ends: np.ndarray,
                      protocol: OverlapProtocol = OverlapProtocol(),
                      frames: np.ndarray | None = None) -> list[np.ndarray]:
    """For every frame (or each of ``frames``), the frames of its database (``ends``) within ``radius_m`` that
    overlap it enough.

    ``poses`` are the scans' ``(N, 4, 4)`` poses in one world frame (the sensor's, with its tilt).
    """
    poses = np.asarray(poses, dtype=np.float64)
    ends = np.asarray(ends, dtype=np.int64)
    xyz = poses[:, :3, 3]
    sensor = get_sensor(protocol.sensor)
    out: list[np.ndarray] = []
    for i in range(len(ends)) if frames is None else frames:
        e = int(ends[i])
        near = np.flatnonzero(np.linalg.norm(xyz[:e] - xyz[i], axis=1) < protocol.radius_m) if e > 0 else []
        pos = []
        if len(near):
            image = project(scans[i], sensor)
            inv = np.linalg.inv(poses[i])
            for j in near:
                T = (inv @ poses[j]).astype(np.float32)
                pts = scans[j][:, :3] @ T[:3, :3].T + T[:3, 3]
                if overlap(image, pts, sensor, protocol.agree_m) > protocol.min_overlap:
                    pos.append(int(j))
        out.append(np.asarray(pos, dtype=np.int64))
    return out


def evaluate_positives(top1: np.ndarray, distance: np.ndarray, positives: list[np.ndarray],
                       ends: np.ndarray) -> LoopResult:
    """The verdict of per-frame top-1 matches against a ground truth of true loops per frame (``positives``)."""
    q = np.flatnonzero(np.asarray(ends) > 0)
    t1 = np.asarray(top1, dtype=np.int64)[q]
    if np.any(t1 >= np.asarray(ends)[q]) or np.any(t1 < 0):
        raise ConfigError("a top-1 match lies outside its query's database")
    d = np.asarray(distance, dtype=np.float64)[q]
    correct = np.array([bool(np.isin(t, positives[i]).any()) for i, t in zip(q, t1)], dtype=bool)
    rev = np.array([len(positives[i]) > 0 for i in q], dtype=bool)
    pr = precision_recall(d, correct, n_positives=int(rev.sum()))
    return LoopResult(q, t1, d, correct, rev, pr)


def scancontext_top1(descriptors: list[ScanContextDescriptor], ends: np.ndarray,
                     candidates: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Scan Context's own search on each frame's database: ring-key candidates, then the shift-minimised distance."""
    keys = np.stack([d.ring_key for d in descriptors]).astype(np.float64)
    ctx = np.stack([d.context for d in descriptors])
    n = len(descriptors)
    top1 = np.zeros(n, np.int64)
    dist = np.ones(n)
    for i in range(n):
        e = int(ends[i])
        if e == 0:
            continue
        d2 = ((keys[:e] - keys[i]) ** 2).sum(1)
        c = min(candidates, e)
        pool = np.argpartition(d2, c - 1)[:c] if c < e else np.arange(e)
        curves = shift_distances(ctx[i], ctx[pool])
        best = np.array([refine_shift(cv)[1] for cv in curves])
        j = int(np.argmin(best))
        top1[i], dist[i] = pool[j], best[j]
    return top1, dist


def model_top1(model: DescriptorModel, v: np.ndarray, w: np.ndarray, ends: np.ndarray,
               rerank_n: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Nearest ``v`` in each frame's database, or the best of the first ``rerank_n`` re-ranked by aligned ``w``."""
    v = np.asarray(v, dtype=np.float32)
    n = len(v)
    top1 = np.zeros(n, np.int64)
    dist = np.ones(n)
    use_rerank = rerank_n > 1 and can_rerank(model)
    with torch.inference_mode():
        for i in range(n):
            e = int(ends[i])
            if e == 0:
                continue
            d2 = ((v[:e] - v[i]) ** 2).sum(1)
            if not use_rerank:
                j = int(np.argmin(d2))
                top1[i], dist[i] = j, float(np.sqrt(max(d2[j], 0.0)))
                continue
            c = min(rerank_n, e)
            pool = np.argpartition(d2, c - 1)[:c] if c < e else np.arange(e)
            pool = pool[np.argsort(d2[pool], kind="stable")]
            ranked = rerank(model, w[i], pool, w)
            top1[i], dist[i] = int(ranked.indices[0]), float(ranked.distances[0])
    return top1, dist
