"""What ``oreos localize`` adds to its rows with ``--rotate`` and a ground truth (``--gt``, ``--pose-topic``):
each scan's turn, its error against the truth and whether it is right, in the JSON lines, the table and the
summary.

A scan that was not localized has no error (its answer holds no pose): its error cells are ``-`` (null), its
``right`` null, and it counts as *failed*, never as wrong or right.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from oreos.evaluation.truth import RIGHT_DEG, RIGHT_M, PoseError, pose_error, tally

if TYPE_CHECKING:
    import numpy as np

    from oreos.localization.result import LocalizationResult


@dataclass(frozen=True)
class RunTruth:
    """The true pose of every scan of a run, in the run's order, turned like the scans were."""

    poses: np.ndarray
    """(N, 4, 4) float64 ``T_world_lidar``."""
    source: str
    """Where it came from, for a line on stderr and the header of a written file."""


def _num(x: float, nd: int) -> float | None:
    return None if not math.isfinite(x) else round(float(x), nd)


@dataclass(frozen=True)
class RunJudge:
    """The turns and the truth of a run's scans, and the thresholds of a right localization."""

    truth: RunTruth | None = None
    """The true (turned) pose of each scan; None without ground truth."""
    turns_deg: Sequence[float] | None = None
    """Each scan's turn (``--rotate``); None when the scans were not turned."""
    right_m: float = RIGHT_M
    right_deg: float = RIGHT_DEG

    @property
    def judged(self) -> bool:
        return self.truth is not None

    def error(self, i: int, res: LocalizationResult) -> PoseError | None:
        """The error of scan ``i``'s answer; None without truth or when it was not localized."""
        if self.truth is None or not res.success or res.T_world_scan is None:
            return None
        return pose_error(res.T_world_scan, self.truth.poses[i], self.right_m, self.right_deg)

    def json_fields(self, i: int, res: LocalizationResult) -> dict[str, Any]:
        """``rotate_deg``; ``truth`` (x, y, yaw_deg), ``error_m``, ``error_yaw_deg``, ``right``."""
        from oreos.geometry import yaw_deg_of

        out: dict[str, Any] = {}
        if self.turns_deg is not None:
            out["rotate_deg"] = round(float(self.turns_deg[i]), 3)
        if self.truth is not None:
            T = self.truth.poses[i]
            e = self.error(i, res)
            out["truth"] = {"x": _num(T[0, 3], 4), "y": _num(T[1, 3], 4), "yaw_deg": _num(yaw_deg_of(T), 3)}
            out["error_m"] = None if e is None else _num(e.error_m, 4)
            out["error_yaw_deg"] = None if e is None else _num(e.error_yaw_deg, 3)
            out["right"] = None if e is None else e.right
        return out

    def columns(self) -> tuple[list[str], list[str]]:
        """The table's extra columns: (after the scan's name, before the time)."""
        return (["turn"] if self.turns_deg is not None else [],
                ["err m", "err deg", "right"] if self.truth is not None else [])

    def cells(self, i: int, res: LocalizationResult) -> tuple[list[str], list[str]]:
        """Scan ``i``'s cells of :meth:`columns`."""
        turn = [f"{self.turns_deg[i]:.1f}"] if self.turns_deg is not None else []
        if self.truth is None:
            return turn, []
        e = self.error(i, res)
        if e is None:
            return turn, ["-", "-", "-"]
        return turn, [f"{e.error_m:.2f}", f"{e.error_yaw_deg:.2f}",
                      "[green]yes[/]" if e.right else "[red]no[/]"]

    def summary_line(self, results: Sequence[LocalizationResult]) -> str | None:
        """``against the ground truth (1 m, 5 deg): R right, W wrong, F failed; error median ...``."""
        if self.truth is None:
            return None
        return tally([self.error(i, r) for i, r in enumerate(results)], self.right_m, self.right_deg).line()
