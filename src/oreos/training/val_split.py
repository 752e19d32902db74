"""A validation split made from the training data itself, for ``oreos train`` without ``--val``.

Per world (a dataset folder, or a KITTI root whose sequences are sessions of
one world), the last contiguous stretch of its last session's trajectory
(``fraction`` of its frames) marks the validation area: every scan of any
session within ``area_m`` of a stretch pose is validation (the stretch itself
and the other sessions' passes there), every scan farther than ``gap_m`` from
all of them stays for training, and the scans between are used by neither, so
no training scan sees a validation place. :func:`validate` then maps the
area's first session and queries the others (one session: its first half maps,
the second half queries; only revisits count). Data covering too small an
area to leave any training scan is not split: all of it trains, nothing
validates (the record says why).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from oreos.errors import ConfigError
from oreos.training.cache import CachedSequence

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SplitConfig:
    fraction: float = 0.15
    """Share of the last session's frames (its end) that marks the validation area."""
    area_m: float = 3.0
    """A scan within this of a stretch pose (x, y) is a validation scan."""
    gap_m: float = 20.0
    """A training scan is farther than this from every stretch pose (beyond the hard-negative ring)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.fraction < 1.0 or not 0.0 < self.area_m <= self.gap_m:
            raise ConfigError("the validation split needs 0 < fraction < 1 and 0 < area_m <= gap_m")


def subset(seq: CachedSequence, index: np.ndarray) -> CachedSequence:
    """The scans ``index`` (sorted positions) of a cached sequence, in memory."""
    index = np.asarray(index, dtype=np.int64)
    return CachedSequence(seq.name, np.asarray(seq.images_u16[index]), np.asarray(seq.poses[index]),
                          [seq.frame_ids[i] for i in index], None if seq.times_s is None else seq.times_s[index])


def _frame_ranges(ids: list[int]) -> list[list[int]]:
    """Sorted frame ids as inclusive ``[first, last]`` runs of consecutive positions (compact to record)."""
    runs: list[list[int]] = []
    for f in ids:
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    return runs


def split_validation(seqs: list[tuple[CachedSequence, int]], world_names: list[str], config: SplitConfig | None = None,
                     ) -> tuple[list[tuple[CachedSequence, int]], list[tuple[CachedSequence, int]], dict[str, Any]]:
    """``(training, validation, record)`` from the training sequences ``[(sequence, world id)]``; the record says
    which frames of which session went where (frame-id runs), for the run's files."""
    cfg = config or SplitConfig()
    train: list[tuple[CachedSequence, int]] = []
    val: list[tuple[CachedSequence, int]] = []
    worlds: list[dict[str, Any]] = []
    for g in sorted({w for _, w in seqs}):
        sessions = [s for s, w in seqs if w == g]
        last = sessions[-1]
        n_stretch = max(1, int(round(cfg.fraction * len(last))))
        stretch = last.poses[len(last) - n_stretch:, :2, 3]
        tree = cKDTree(stretch)
        record: dict[str, Any] = {"world": world_names[g] if g < len(world_names) else str(g),
                                  "stretch": {"session": last.name, "frames": _frame_ranges(
                                      list(last.frame_ids[len(last) - n_stretch:]))}, "sessions": []}
        for seq in sessions:
            dist, _ = tree.query(seq.poses[:, :2, 3])
            is_val, is_train = dist <= cfg.area_m, dist > cfg.gap_m
            if is_train.any():
                train.append((subset(seq, np.flatnonzero(is_train)), g))
            if is_val.any():
                val.append((subset(seq, np.flatnonzero(is_val)), g))
            record["sessions"].append({
                "session": seq.name, "train": int(is_train.sum()), "validation": int(is_val.sum()),
                "unused": int(len(seq) - is_train.sum() - is_val.sum()),
                "validation_frames": _frame_ranges([seq.frame_ids[i] for i in np.flatnonzero(is_val)])})
        worlds.append(record)
    head = {"made_from": "the training data (no --val)", "fraction": cfg.fraction, "area_m": cfg.area_m,
            "gap_m": cfg.gap_m}
    if not train:  # too small an area to keep a validation place apart: train on all of it, validate on nothing
        why = (f"no training scan would be left farther than {cfg.gap_m:g} m from the validation stretch (the data "
               "covers too small an area)")
        log.warning("no validation split: %s", why)
        return list(seqs), [], {**head, "skipped": why}
    log.info("validation split: %d of %d scans for validation, %d for training",
             sum(len(s) for s, _ in val), sum(len(s) for s, _ in seqs), sum(len(s) for s, _ in train))
    return train, val, {**head, "worlds": worlds}
