"""A map's world frame: what its poses are relative to, so that only maps of one frame are merged.

A map records its frame in its build record (``manifest.json``, ``build.world_frame``)::

    {"dataset": "/abs/path/of/the/dataset", "poses": null}

``dataset`` is the resolved path of the dataset the map was built from (its name when it has no path);
``poses`` is where the poses came from when they were given apart from the dataset (a TUM/KITTI file,
resolved, or ``topic /odom`` of a bag), null for the dataset's own (KITTI's ``poses/NN.txt``, NCLT's
ground truth, a folder's ``poses.txt``). A point-cloud map's poses are in the cloud's frame, whatever
file lists them: ``poses`` is null. Two maps of equal records are in one world frame and merge as they
are; other maps need ``--same-frame`` (one frame, by the user's word) or ``--transform`` (B's world
in A's: B's poses are moved by it). Maps written before the record have none, and need one of the two.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError, MapError
from oreos.geometry import se2_to_matrix

FIELD = "world_frame"


def world_frame(dataset: Any, poses: str | Path | None = None, pose_topic: str | None = None) -> dict[str, Any]:
    """The world frame of the poses of ``dataset`` (see the module docstring); ``poses`` / ``pose_topic``:
    the poses' source where it was given apart from the dataset (``--poses``, ``--pose-topic``)."""
    root = getattr(dataset, "root", None)
    where = str(Path(root).resolve()) if root is not None else str(getattr(dataset, "name", "") or "")
    if str(getattr(dataset, "name", "")).startswith("cloud-"):  # a point-cloud map: the cloud's own frame
        source = None
    elif poses is not None:
        source = str(Path(poses).resolve())
    else:
        source = f"topic {pose_topic}" if pose_topic else None
    return {"dataset": where, "poses": source}


def frame_of(info: dict[str, Any]) -> dict[str, Any] | None:
    """The world frame a map's build record holds (None: a map written before oreos recorded it)."""
    frame = info.get(FIELD)
    return frame if isinstance(frame, dict) and "dataset" in frame else None


def describe_frame(frame: dict[str, Any] | None) -> str:
    if frame is None:
        return "no world frame recorded (a map written before oreos recorded it)"
    poses = frame.get("poses")
    return f"the poses of {frame['dataset']}" + (f" from {poses}" if poses else "")


def check_same_frame(a_info: dict[str, Any], b_info: dict[str, Any], a_dir: Any, b_dir: Any) -> None:
    """MapError unless both maps record one world frame (merging maps of unrelated frames mixes places)."""
    fa, fb = frame_of(a_info), frame_of(b_info)
    if fa is not None and fa == fb:
        return
    raise MapError(f"{b_dir}: its world frame may not be {a_dir}'s: {describe_frame(fb)}, against "
                   f"{describe_frame(fa)}; merging would put places of unrelated frames in one map. Give "
                   "--same-frame if they are one frame, or --transform FILE|x,y,yaw_deg (the pose of B's world "
                   "in A's; B's poses are moved by it)")


def parse_transform(spec: str) -> np.ndarray:
    """The 4x4 of ``--transform``: ``x,y,yaw_deg`` (metres, degrees), or a file holding a 4x4 matrix (16
    numbers) or a KITTI 3x4 line (12); ConfigError naming it unless it is a rigid transform."""
    parts = [p.strip() for p in spec.split(",")]
    if len(parts) == 3 and not Path(spec).exists():
        try:
            x, y, yaw = (float(p) for p in parts)
        except ValueError:
            raise ConfigError(f"--transform {spec}: x,y,yaw_deg must be three numbers") from None
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise ConfigError(f"--transform {spec}: x,y,yaw_deg must be finite")
        return se2_to_matrix(x, y, yaw)
    path = Path(spec)
    if not path.is_file():
        raise ConfigError(f"--transform {spec}: neither x,y,yaw_deg nor a file (a 4x4 matrix, or a 3x4 KITTI line)")
    try:
        values = np.asarray(path.read_text().split(), dtype=np.float64)
    except (ValueError, OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a matrix of numbers ({type(exc).__name__})") from None
    if values.size not in (12, 16):
        raise ConfigError(f"{path}: holds {values.size} numbers; a transform is a 4x4 matrix (16) or a 3x4 KITTI "
                          "line (12)")
    T = np.eye(4)
    T[: values.size // 4] = values.reshape(-1, 4)
    if not np.isfinite(T).all():
        raise ConfigError(f"{path}: the transform holds NaN or inf")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ConfigError(f"{path}: the last row of a 4x4 transform must be 0 0 0 1")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ConfigError(f"{path}: the rotation part is not a rotation (R^T R != I or det < 0)")
    return T
