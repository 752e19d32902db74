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


def one_error_line(result, path, fragment: str = "") -> str:
    """The CLI run failed with exit code 1 and exactly one ``error:`` line naming ``path`` (and ``fragment``), no
    traceback; that line."""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 1 and "Traceback" not in result.output, result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(path) in errors[0] and fragment in errors[0], result.output
    return errors[0]
