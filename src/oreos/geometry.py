"""Small pure functions for rigid transforms, 2-D poses and angles.

Poses are 4x4 float64 matrices ``T_world_sensor`` (they map sensor-frame
points into the world). Angles carry their unit in the name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position in metres and heading in degrees."""

    x_m: float
    y_m: float
    yaw_deg: float


def wrap_deg(angle_deg: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles into [-180, 180); an array stays an array, a scalar becomes a float."""
    wrapped = (np.asarray(angle_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0
    return wrapped if isinstance(angle_deg, np.ndarray) else float(wrapped)


def yaw_deg_of(T: np.ndarray) -> float:
    """Heading of a pose (rotation about z) in degrees."""
    return float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))


def pose2d(T: np.ndarray) -> Pose2D:
    """The 3-DoF (x, y, yaw) part of a 4x4 pose."""
    return Pose2D(float(T[0, 3]), float(T[1, 3]), yaw_deg_of(T))


def rot_z(yaw_deg: float) -> np.ndarray:
    """4x4 rotation about z by ``yaw_deg`` (counter-clockwise)."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[0, 0], T[0, 1], T[1, 0], T[1, 1] = c, -s, s, c
    return T


def se2_to_matrix(x_m: float, y_m: float, yaw_deg: float, z_m: float = 0.0) -> np.ndarray:
    """4x4 pose from a planar pose."""
    T = rot_z(yaw_deg)
    T[0, 3], T[1, 3], T[2, 3] = x_m, y_m, z_m
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    Ti = np.eye(4)
    R = T[:3, :3]
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def relative(T_w_a: np.ndarray, T_w_b: np.ndarray) -> np.ndarray:
    """Pose of b in the frame of a: ``T_a_b = T_w_a^-1 T_w_b``."""
    return invert(T_w_a) @ T_w_b


def relative_yaw_deg(T_w_a: np.ndarray, T_w_b: np.ndarray) -> float:
    """Yaw of b in the frame of a, in [-180, 180)."""
    return float(wrap_deg(yaw_deg_of(relative(T_w_a, T_w_b))))


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to the xyz of an (N, >=3) array; other columns kept."""
    out = np.array(points, dtype=np.float32, copy=True)
    xyz = points[:, :3].astype(np.float64)
    out[:, :3] = (xyz @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    return out


def rotate_points_yaw(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Rotate a scan about its z axis by ``yaw_deg`` (counter-clockwise)."""
    return transform_points(points, rot_z(yaw_deg))


def planar_distance_m(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Horizontal (x, y) distance between two poses in metres."""
    return float(np.hypot(T_a[0, 3] - T_b[0, 3], T_a[1, 3] - T_b[1, 3]))
