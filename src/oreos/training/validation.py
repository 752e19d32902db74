"""Validation of a model during training: recall@1 and yaw error on held-out sequences, and the order of epochs."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from oreos.datasets.sampling import nearest_within, sample_by_distance
from oreos.geometry import wrap_deg
from oreos.models.base import DescriptorModel
from oreos.models.registry import has_yaw
from oreos.sensors.projection import yaw_to_shift
from oreos.training.batches import describe
from oreos.training.cache import CachedSequence
from oreos.training.config import TrainConfig
from oreos.training.sampling import augmented_yaw_deg, relative_yaw_batch_deg, roll_images


def split_map_queries(seqs: list[CachedSequence]) -> list[tuple[CachedSequence, CachedSequence | None]]:
    """Pairs (map, query sequence) of a group: first session = map, each other session = queries.

    A group of one session is split in halves by time (queries are the second
    half; only revisits count then).
    """
    if len(seqs) >= 2:
        return [(seqs[0], q) for q in seqs[1:]]
    return [(seqs[0], None)]


def validate(
    model: DescriptorModel, val: list[tuple[CachedSequence, int]], config: TrainConfig,
    device: torch.device | str = "cpu", query_rotation_deg: float | None = None,
) -> dict[str, float]:
    """Recall@1 and yaw error on held-out sequences; queries at random headings.

    Per world (group): map = first session, queries = the other sessions'
    scans at least ``val_query_spacing_m`` apart that have a map scan within
    ``val_radius_m``; each query is rolled by a random number of columns
    (seeded), or by ``query_rotation_deg`` when given. Recall@1: the nearest map descriptor lies within
    ``val_radius_m``. Yaw error: between the query and its true nearest map
    scan, against the ground truth including the roll.
    """
    was_training = model.training
    model.eval()
    if hasattr(model, "fused_copy"):
        infer = model.fused_copy()  # same outputs, about 2x faster (tested in test_models_oreos)
    else:
        infer = model
    rng = np.random.default_rng([config.seed, 7919])
    hits: list[bool] = []
    yaw_err: list[float] = []
    by_group: dict[int, list[CachedSequence]] = {}
    for seq, g in val:
        by_group.setdefault(g, []).append(seq)
    try:
        for g in sorted(by_group):
            for map_seq, q_seq in split_map_queries(by_group[g]):
                if q_seq is None:
                    n = len(map_seq)
                    m_idx, q_idx = np.arange(n // 2), np.arange(n // 2, n)
                    q_seq = map_seq
                else:
                    m_idx, q_idx = np.arange(len(map_seq)), np.arange(len(q_seq))
                m_xy = map_seq.poses[m_idx, :2, 3]
                q_xy_all = q_seq.poses[q_idx, :2, 3]
                near = nearest_within(q_xy_all, m_xy, config.val_radius_m)
                cand = np.flatnonzero(near >= 0)
                if len(cand) == 0:
                    continue
                keep = sample_by_distance(q_xy_all, config.val_query_spacing_m, candidates=cand)
                keep = keep[: config.val_max_queries]
                if len(keep) == 0:
                    continue
                cols = q_seq.images_u16.shape[-1]
                shifts = rng.integers(0, cols, size=len(keep))
                if query_rotation_deg is not None:
                    shifts[:] = int(round(yaw_to_shift(query_rotation_deg, cols)))
                q_imgs = roll_images(np.asarray(q_seq.images_u16[q_idx[keep]]), shifts)
                v_m, w_m = describe(infer, np.asarray(map_seq.images_u16[m_idx]), device)
                v_q, w_q = describe(infer, q_imgs, device)
                nn_idx = torch.cdist(v_q, v_m).argmin(dim=1).numpy()
                d = np.linalg.norm(m_xy[nn_idx] - q_xy_all[keep], axis=1)
                hits.extend((d <= config.val_radius_m).tolist())
                if has_yaw(model):
                    true_m = near[keep]
                    delta = relative_yaw_batch_deg(map_seq.poses[m_idx[true_m]], q_seq.poses[q_idx[keep]])
                    target = augmented_yaw_deg(delta, shifts, 0, cols)
                    with torch.inference_mode():
                        est, _ = infer.estimate_yaw(w_q.to(device), w_m[true_m].to(device))
                    err = np.abs(wrap_deg(est.float().cpu().numpy().astype(np.float64) - target))
                    yaw_err.extend(err.tolist())
    finally:
        model.train(was_training)
    out = {"val_queries": float(len(hits)),
           "val_recall_at_1": float(np.mean(hits)) if hits else math.nan,
           "val_mean_yaw_error_deg": float(np.mean(yaw_err)) if yaw_err else math.nan,
           "val_median_yaw_error_deg": float(np.median(yaw_err)) if yaw_err else math.nan}
    return out


def validation_rank(row: dict[str, Any]) -> tuple[float, float]:
    """Order of validation rows: higher recall@1 first, then lower mean yaw error."""
    recall = row["val_recall_at_1"]
    yaw = row["val_mean_yaw_error_deg"]
    return (-1.0 if math.isnan(recall) else recall, 0.0 if math.isnan(yaw) else -yaw)
