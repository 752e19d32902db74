"""Small pure functions for rigid transforms, 2-D poses and angles.

Poses are 4x4 float64 matrices ``T_world_sensor`` (they map sensor-frame
points into the world). Angles carry their unit in the name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.errors import OreosError

ROTATION_TOL = 1e-3
"""How far a pose's rotation may be from orthonormal (largest entry of ``R^T R - I``): files of 6 significant
digits are ~1e-6 off; a zero, scaled or sheared matrix is far beyond."""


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


def check_pose(T: np.ndarray, where: str, error: type[OreosError]) -> None:
    """Refuse a 4x4 pose (or a 3x3 rotation) that is no rigid transform: NaN or inf, a rotation that is
    not orthonormal within :data:`ROTATION_TOL` (all zeros, scaled, sheared) or a reflection (det -1).
    ``error`` names ``where`` (``FILE:LINE``): every pose reader calls this on every pose it reads."""
    T = np.asarray(T, dtype=np.float64)
    if not np.isfinite(T).all():
        raise error(f"{where}: the pose holds NaN or inf")
    R = T[:3, :3]
    off = float(np.abs(R.T @ R - np.eye(3)).max())
    if off > ROTATION_TOL:
        scale = float(np.sqrt(max(np.trace(R.T @ R), 0.0) / 3.0))
        raise error(f"{where}: not a rotation: R^T R is {off:.3g} off the identity (rows of mean length "
                    f"{scale:.3g}, a rotation's are 1)")
    if np.linalg.det(R) < 0:
        raise error(f"{where}: not a rotation but a reflection (det -1); is an axis flipped?")


def quaternion_pose(x_m: float, y_m: float, z_m: float, qx: float, qy: float, qz: float, qw: float, where: str,
                    error: type[OreosError]) -> np.ndarray:
    """4x4 pose of a position and a (Hamilton, ``qw`` last) unit quaternion, checked by :func:`check_pose`:
    a quaternion of norm ``s`` is the rotation scaled by ``s^2``, so one whose norm is not 1 (within
    the tolerance; zero included) is refused like a scaled matrix. The result is exactly orthonormal."""
    q = np.array([qw, qx, qy, qz], dtype=np.float64)
    w, x, y, z = q
    scaled = np.array([  # |q|^2 R(q / |q|): the rotation matrix of q without normalising it
        [w * w + x * x - y * y - z * z, 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), w * w - x * x + y * y - z * z, 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), w * w - x * x - y * y + z * z],
    ])
    norm2 = float(q @ q)
    if np.isfinite(norm2) and abs(norm2 - 1.0) > ROTATION_TOL:
        raise error(f"{where}: not a rotation: the quaternion (qx qy qz qw) has norm {np.sqrt(norm2):.6g}, "
                    "a rotation's has norm 1")
    T = np.eye(4)
    T[:3, :3] = scaled
    T[:3, 3] = [x_m, y_m, z_m]
    check_pose(T, where, error)
    T[:3, :3] = scaled / norm2
    return T
