"""Simulated HDL-64E scans land in a sane band around the real KITTI 00 frames."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "realism.py"


@pytest.fixture(scope="module")
def realism():
    spec = importlib.util.spec_from_file_location("oreos_realism_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_scan_stats_hand_computed(realism):
    pts = np.array([[3.0, 0, -1.6, 0.2], [0, 12.0, 0.5, 0.4], [-30.0, 0, 2.0, 0.6], [100.0, 0, 0, 0.1]],
                   np.float32)
    st = realism.scan_stats(pts)
    assert st.points == 4
    np.testing.assert_allclose(st.range_hist, [0.25, 0.0, 0.25, 0.25, 0.0])  # 100 m is beyond 80 m
    assert st.ground_frac == 0.25 and st.intensity_median == pytest.approx(0.3)
    assert st.empty_frac == pytest.approx(1 - 3 / (64 * 900))  # 100 m is beyond the image's 50 m


def test_simulated_figures_are_in_a_sane_band(realism, shared_data):
    sim = realism.simulated_scans(2, seed=0, first_poses=300)
    real = realism.summarize([realism.scan_stats(p) for _, p in realism.real_scans(shared_data)])
    s = realism.summarize([realism.scan_stats(p) for p in sim])
    assert 95_000 < s["points per scan"][0] < 135_000
    assert abs(s["empty pixels, 64x900"][0] - real["empty pixels, 64x900"][0]) < 0.12
    assert 0.35 < s["ground points (z < -1.43 m)"][0] < 0.85
    assert abs(s["intensity median"][0] - real["intensity median"][0]) < 0.1
    near = s["range 5-10 m"][0] + s["range 10-20 m"][0]
    assert near > 0.45  # most points within 20 m, as in a street
    assert s["range 40-80 m"][0] < 0.2
