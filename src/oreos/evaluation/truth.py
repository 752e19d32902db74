"""A localization against its ground truth: turned queries, the pose error, right / wrong / failed.

Turning a scan (``oreos localize --rotate DEG``) means: the scan as if the sensor had stood turned by
``DEG`` counter-clockwise (seen from above, the yaw convention of :mod:`oreos.geometry`) at the same place.
Its points, in its own frame, turn by ``-DEG`` (:func:`turned_points`) and its true pose in the world is
the original's turned by ``DEG`` about its own z axis (:func:`turned_truth`): the true yaw is the original's
plus ``DEG``, the position is the same.

A localized scan is *right* when it is within :data:`RIGHT_M` (planar distance) and :data:`RIGHT_DEG`
(yaw) of the truth, the thresholds of the benchmark (:mod:`oreos.evaluation.benchmark_run`,
:mod:`oreos.evaluation.benchmark_pose`), else *wrong*; a scan that was not localized is *failed* and has no
error (its answer holds no pose to compare).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from oreos.geometry import planar_distance_m, rot_z, rotate_points_yaw, wrap_deg, yaw_deg_of

RIGHT_M = 1.0
"""Default position threshold of a right localization: the benchmark's ``LOCALIZED_M`` / ``RIGHT_M``."""
RIGHT_DEG = 5.0
"""Default yaw threshold: the benchmark's ``LOCALIZED_DEG`` / ``RIGHT_DEG``."""


@dataclass(frozen=True)
class PoseError:
    """How far a localized pose is from the truth, and whether that is within the thresholds."""

    error_m: float
    """Planar (x, y) distance in metres."""
    error_yaw_deg: float
    """Absolute yaw difference in degrees, in [0, 180]."""
    right: bool


def pose_error(T_est: np.ndarray, T_true: np.ndarray, right_m: float = RIGHT_M,
               right_deg: float = RIGHT_DEG) -> PoseError:
    """The error of the 4x4 ``T_est`` against ``T_true`` (both ``T_world_lidar``)."""
    e_m = planar_distance_m(T_est, T_true)
    e_deg = abs(float(wrap_deg(yaw_deg_of(T_est) - yaw_deg_of(T_true))))
    return PoseError(e_m, e_deg, bool(e_m <= right_m and e_deg <= right_deg))


def turned_truth(T_world_lidar: np.ndarray, turn_deg: float) -> np.ndarray:
    """The true pose of a scan turned by ``turn_deg``: ``T_world_lidar @ Rz(turn_deg)`` (yaw + ``turn_deg``)."""
    return np.asarray(T_world_lidar, dtype=np.float64) @ rot_z(turn_deg)


def turned_points(points: np.ndarray, turn_deg: float) -> np.ndarray:
    """A scan's points as the sensor turned by ``turn_deg`` sees them: rotated by ``-turn_deg`` about z."""
    return rotate_points_yaw(points, -turn_deg)


def turn_of_scan(turn: float | str, i: int, seed: int = 0) -> float:
    """The turn of the ``i``-th scan of a run: ``turn`` degrees, or for ``"random"`` a heading uniform in
    [-180, 180) drawn from ``(seed, i)`` alone, so a scan's turn does not depend on the others."""
    if turn == "random":
        return float(np.random.default_rng([seed, i]).uniform(-180.0, 180.0))
    return float(turn)


@dataclass(frozen=True)
class TruthTally:
    """Right, wrong and failed scans of a run with ground truth, and the errors of the localized ones."""

    right: int
    wrong: int
    failed: int
    median_m: float
    max_m: float
    median_deg: float
    max_deg: float
    right_m: float
    right_deg: float

    def line(self) -> str:
        """``against the ground truth (1 m, 5 deg): 9 right, 1 wrong, 1 failed; error median ...``."""
        head = (f"against the ground truth ({self.right_m:g} m, {self.right_deg:g} deg): {self.right} right, "
                f"{self.wrong} wrong, {self.failed} failed")
        if math.isnan(self.median_m):
            return head
        return (f"{head}; error median {self.median_m:.2f} m, {self.median_deg:.2f} deg, "
                f"max {self.max_m:.2f} m, {self.max_deg:.2f} deg")


def tally(errors: Sequence[PoseError | None], right_m: float = RIGHT_M, right_deg: float = RIGHT_DEG) -> TruthTally:
    """The tally of a run: ``errors[i]`` is the error of a localized scan, None for one that failed."""
    done = [e for e in errors if e is not None]
    m = np.array([e.error_m for e in done], dtype=np.float64)
    d = np.array([e.error_yaw_deg for e in done], dtype=np.float64)
    right = sum(e.right for e in done)

    def stat(f, a: np.ndarray) -> float:
        return float(f(a)) if len(a) else float("nan")

    return TruthTally(right, len(done) - right, len(errors) - len(done), stat(np.median, m), stat(np.max, m),
                      stat(np.median, d), stat(np.max, d), right_m, right_deg)
