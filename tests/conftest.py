"""Shared fixtures: the real data in ../shared/data (skipped when absent), small synthetic scans."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    env = os.environ.get("OREOS_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The folder of real KITTI/NCLT files; tests using it skip when it is absent."""
    path = shared_data_dir()
    if not (path / "kitti").is_dir():
        pytest.skip(f"real data not found at {path} (set OREOS_SHARED_DATA); a fresh clone has no ../shared")
    return path


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def synthetic_scan(n: int = 5000, seed: int = 0) -> np.ndarray:
    """A random but LiDAR-like (N, 4) scan: ground ring plus walls, z-up, in range."""
    g = np.random.default_rng(seed)
    az = g.uniform(-np.pi, np.pi, n)
    r = g.uniform(3.0, 40.0, n)
    z = np.where(g.random(n) < 0.5, -1.73 + g.normal(0, 0.02, n), g.uniform(-1.5, 3.0, n))
    inten = g.random(n)
    return np.stack([r * np.cos(az), r * np.sin(az), z, inten], axis=1).astype(np.float32)
