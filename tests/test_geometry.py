"""Pose helpers: hand-computed transforms, inverses, wrapping, atomic writes."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.storage.atomic import atomic_directory, atomic_write_json
from oreos.geometry import (invert, planar_distance_m, pose2d, relative, relative_yaw_deg, rotate_points_yaw,
                            se2_to_matrix, wrap_deg)


def test_se2_and_pose2d():
    T = se2_to_matrix(3.0, -2.0, 135.0, z_m=1.5)
    p = pose2d(T)
    assert (p.x_m, p.y_m) == (3.0, -2.0) and p.yaw_deg == pytest.approx(135.0)
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)


def test_relative_pose_hand_case():
    a = se2_to_matrix(1.0, 1.0, 90.0)
    b = se2_to_matrix(1.0, 3.0, -90.0)
    r = pose2d(relative(a, b))
    # b is 2 m ahead of a (a faces +y), turned around
    assert r.x_m == pytest.approx(2.0) and r.y_m == pytest.approx(0.0, abs=1e-12)
    assert relative_yaw_deg(a, b) == pytest.approx(-180.0)
    assert planar_distance_m(a, b) == pytest.approx(2.0)


def test_wrap_and_rotate():
    assert wrap_deg(190.0) == pytest.approx(-170.0) and wrap_deg(-180.0) == pytest.approx(-180.0)
    np.testing.assert_allclose(wrap_deg(np.array([360.0, 540.0])), [0.0, -180.0])
    p = np.array([[1.0, 0.0, 0.5, 0.3]], dtype=np.float32)
    np.testing.assert_allclose(rotate_points_yaw(p, 90.0), [[0.0, 1.0, 0.5, 0.3]], atol=1e-6)


def test_atomic_directory_keeps_old_on_crash(tmp_path):
    target = tmp_path / "map"
    with atomic_directory(target) as tmp:
        atomic_write_json(tmp / "a.json", {"v": 1})
    with pytest.raises(RuntimeError):
        with atomic_directory(target) as tmp:
            atomic_write_json(tmp / "a.json", {"v": 2})
            raise RuntimeError("crash mid-write")
    assert (target / "a.json").read_text().count('"v": 1') == 1
    assert [p.name for p in tmp_path.iterdir()] == ["map"]  # no temp folder left behind
