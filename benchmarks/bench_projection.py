"""Projection speed: one 120k-point HDL-64E scan to a range image, per sensor preset.

Uses the real KITTI frame in ../shared/data when present, else a synthetic scan
of the same size. Run: ``.venv/bin/python benchmarks/bench_projection.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from common import median_ms, print_table

from oreos.sensors.projection import project
from oreos.sensors import SENSORS

REAL = Path(__file__).resolve().parents[2] / "shared/data/kitti/sequences/00/velodyne/000000.bin"


def load_scan() -> tuple[np.ndarray, str]:
    if REAL.is_file():
        return np.fromfile(REAL, dtype=np.float32).reshape(-1, 4), "KITTI 00 frame 0 (real)"
    g = np.random.default_rng(0)
    n = 124_668
    az, el, r = g.uniform(-np.pi, np.pi, n), np.radians(g.uniform(-24.8, 2.0, n)), g.uniform(2, 80, n)
    pts = np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el), g.random(n)], 1)
    return pts.astype(np.float32), "synthetic"


def main() -> None:
    pts, source = load_scan()
    rows = []
    for name in ("hdl64", "overlapnet", "hdl32", "os1-64"):
        s = SENSORS[name]
        rows.append([name, f"{s.rows}x{s.cols}", len(pts), median_ms(lambda: project(pts, s), repeats=100, warmup=10),
                     median_ms(lambda: project(pts, s, with_intensity=True), repeats=100, warmup=10)])
    print_table(f"Spherical projection ({source}), median of 100 after 10 warm-up",
                ["preset", "image", "points", "range [ms]", "range+intensity [ms]"], rows)


if __name__ == "__main__":
    main()
