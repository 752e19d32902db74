"""The uint16 range-image cache: identical network input to live projection, reuse, invalidation."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError
from oreos.sensors.projection import normalize_range, project
from oreos.training.cache import cache_dataset


class Scans(ScanDataset):
    def __init__(self, folder: Path, n: int, poses: bool = True) -> None:
        self.name = "scans"
        self.sensor = "hdl64"
        self.paths = []
        for i in range(n):
            p = folder / f"{i}.npy"
            np.save(p, synthetic_scan(4000, seed=i))
            self.paths.append(p)
        self.frame_ids = list(range(n))
        self.poses = np.repeat(np.eye(4)[None], n, axis=0) if poses else None
        self.times_s = np.arange(n, dtype=np.float64)
        self.reads = 0

    def read_points(self, index: int) -> np.ndarray:
        self.reads += 1
        return np.load(self.paths[index])


def test_cache_matches_live_projection_and_is_reused(tmp_path):
    ds = Scans(tmp_path, 3)
    seq = cache_dataset(ds, "hdl64", tmp_path / "cache")
    assert seq.images_u16.dtype == np.uint16 and seq.images_u16.shape == (3, 64, 900)
    live = normalize_range(project(ds.read_points(1), "hdl64"), 80.0)
    assert np.array_equal(seq.normalized(1), live)
    reads = ds.reads
    again = cache_dataset(ds, "hdl64", tmp_path / "cache")
    assert ds.reads == reads  # nothing re-projected
    assert np.array_equal(np.asarray(again.images_u16), seq.images_u16)
    # a changed scan file invalidates the cache
    np.save(ds.paths[0], synthetic_scan(4000, seed=99))
    os.utime(ds.paths[0], ns=(1, 1))
    cache_dataset(ds, "hdl64", tmp_path / "cache")
    assert ds.reads == reads + 3
    assert len(list((tmp_path / "cache").glob("*.npy"))) == 2


def test_cache_needs_poses(tmp_path):
    with pytest.raises(DatasetError, match="'scans' has no poses"):
        cache_dataset(Scans(tmp_path, 1, poses=False), "hdl64", None)
