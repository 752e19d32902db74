"""Frame selection every evaluation needs: spacing by distance, splitting by time."""

from __future__ import annotations

import numpy as np

from oreos.errors import ConfigError


def sample_by_distance(positions_xy: np.ndarray, min_dist_m: float, candidates: np.ndarray | None = None) -> np.ndarray:
    """Greedy, in sequence order: keep a frame if it is at least ``min_dist_m``
    from every frame kept so far. Returns the kept indices (into ``positions_xy``)."""
    if min_dist_m < 0:
        raise ConfigError(f"min_dist_m must be >= 0, got {min_dist_m}")
    pos = np.asarray(positions_xy, dtype=np.float64)[:, :2]
    order = np.arange(len(pos)) if candidates is None else np.asarray(candidates, dtype=np.int64)
    if min_dist_m == 0:
        return order.copy()
    kept: list[int] = []
    kept_pos = np.empty((0, 2))
    thr2 = min_dist_m * min_dist_m
    for i in order:
        if kept and (((kept_pos - pos[i]) ** 2).sum(axis=1) < thr2).any():
            continue
        kept.append(int(i))
        kept_pos = np.vstack([kept_pos, pos[i]])
    return np.asarray(kept, dtype=np.int64)


def split_by_time(times_s: np.ndarray, split_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(map indices, query indices): frames in the first ``split_s`` seconds of
    the sequence, and those after (the paper: map = first 170 s of KITTI 00)."""
    t = np.asarray(times_s, dtype=np.float64)
    rel = t - t.min()
    return np.flatnonzero(rel < split_s), np.flatnonzero(rel >= split_s)


def nearest_within(query_xy: np.ndarray, map_xy: np.ndarray, radius_m: float) -> np.ndarray:
    """For each query, the index of its nearest map position, or -1 when none is within ``radius_m``."""
    q = np.asarray(query_xy, dtype=np.float64)[:, None, :2]
    m = np.asarray(map_xy, dtype=np.float64)[None, :, :2]
    d2 = ((q - m) ** 2).sum(axis=2)
    j = d2.argmin(axis=1)
    return np.where(d2[np.arange(len(j)), j] <= radius_m * radius_m, j, -1)
