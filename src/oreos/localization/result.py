"""What a localization returns: the answer (a pose, only on success), the best guess of a failure, diagnostics.

A failed localization (``success=False``) never carries a pose in its answer
fields: ``x_m``, ``y_m``, ``yaw_deg`` are NaN and ``T_world_scan`` is None.
Where ICP ran but did not verify, its best alignment is kept under its own
name, :attr:`LocalizationResult.best_guess`, a diagnostic, never the answer.

``status`` says in one word what happened (scripts can branch on it):

- ``ok``: localized;
- ``unreadable``: the scan file could not be read;
- ``bad_scan``: read, but empty, tiny or all NaN;
- ``other_sensor``: the scan does not fit the map's sensor;
- ``not_verified``: no candidate place passed the ICP verification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

STATUSES: tuple[str, ...] = ("ok", "unreadable", "bad_scan", "other_sensor", "not_verified")


@dataclass
class Candidate:
    """One place tried by the verification."""

    index: int
    frame_id: int
    descriptor_distance: float
    yaw_delta_deg: float
    """Model's yaw of the query in this place's frame."""
    yaw_confidence: float
    fitness: float = float("nan")
    """Best fitness of the tries on this place (nan if not tried)."""


@dataclass(frozen=True)
class BestGuess:
    """The best ICP alignment of a failed localization: a diagnostic, not a pose the localizer vouches for."""

    x_m: float
    y_m: float
    yaw_deg: float
    T_world_scan: np.ndarray
    candidate: int
    candidate_frame_id: int
    yaw_estimate_deg: float
    fitness: float

    def to_json_dict(self) -> dict[str, Any]:
        return {"x": _num(self.x_m), "y": _num(self.y_m), "yaw_deg": _num(self.yaw_deg, 3),
                "candidate": self.candidate, "candidate_frame_id": self.candidate_frame_id,
                "yaw_estimate_deg": _num(self.yaw_estimate_deg, 3), "fitness": _num(self.fitness)}


@dataclass
class LocalizationResult:
    """What :meth:`oreos.localization.localizer.Localizer.localize` found; see the module docstring.

    Angles in degrees, positions in metres, all in the map's world frame. The
    answer is ``x_m``, ``y_m``, ``yaw_deg``, ``T_world_scan``: set only when
    ``success`` (NaN / None otherwise). The other fields are diagnostics:
    ``candidate`` is the verified place, or on a failure the place of the
    best try; ``yaw_estimate_deg`` is the model's heading of the query before
    ICP, in the world frame (candidate's yaw + ``yaw_delta_deg``).
    """

    success: bool
    reason: str
    status: str = ""
    """One of :data:`STATUSES`; derived from ``success`` when left empty."""
    x_m: float = float("nan")
    y_m: float = float("nan")
    yaw_deg: float = float("nan")
    T_world_scan: np.ndarray | None = None
    best_guess: BestGuess | None = None
    """A failure's best ICP alignment (None on success, or where ICP never ran)."""
    candidate: int = -1
    """Index of the verified map place, or a failure's best-tried place (-1: none tried)."""
    candidate_frame_id: int = -1
    yaw_estimate_deg: float = float("nan")
    yaw_delta_deg: float = float("nan")
    """Model's yaw of the query in the candidate's frame, before ICP."""
    yaw_confidence: float = float("nan")
    yaw_hypothesis_deg: float = float("nan")
    """The initial yaw (place frame) of the winning ICP try."""
    fitness: float = 0.0
    """Best ICP fitness reached (share of query points near the place's cloud; 0 when ICP never ran)."""
    rmse_m: float = float("nan")
    icp_iterations: int = 0
    icp_converged: bool = False
    icp_tries: int = 0
    candidates: list[Candidate] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    """Wall time per stage (:data:`oreos.localization.localizer.STAGES`) in milliseconds."""
    cpu_ms: dict[str, float] = field(default_factory=dict)
    """CPU time of the process per stage (all threads summed): with one thread, the wall time the
    stage would take on an otherwise idle core (the benchmarks report it on a shared machine)."""

    def __post_init__(self) -> None:
        if not self.status:
            self.status = "ok" if self.success else "not_verified"
        if self.status not in STATUSES:
            raise ValueError(f"unknown localization status {self.status!r}")
        if self.success != (self.status == "ok"):
            raise ValueError(f"status {self.status!r} contradicts success={self.success}")
        if not self.success:  # a failure never answers with a pose
            self.x_m = self.y_m = self.yaw_deg = float("nan")
            self.T_world_scan = None

    def to_json_dict(self, scan: str | None = None) -> dict[str, Any]:
        """The JSON line of ``oreos localize --json`` (NaN -> null).

        On a failure every answer field (``x``, ``y``, ``yaw_deg``, ``candidate``,
        ``candidate_frame_id``, ``yaw_estimate_deg``, ``yaw_confidence``) is null
        or -1; ICP's best try, if any, is only under ``best_guess``.
        """
        ok = self.success
        out: dict[str, Any] = {}
        if scan is not None:
            out["scan"] = scan
        out.update({
            "x": _num(self.x_m), "y": _num(self.y_m), "yaw_deg": _num(self.yaw_deg, 3),
            "candidate": self.candidate if ok else -1, "candidate_frame_id": self.candidate_frame_id if ok else -1,
            "yaw_estimate_deg": _num(self.yaw_estimate_deg, 3) if ok else None,
            "yaw_confidence": _num(self.yaw_confidence, 3) if ok else None,
            "fitness": _num(self.fitness), "success": ok, "status": self.status, "reason": self.reason,
            "best_guess": self.best_guess.to_json_dict() if self.best_guess is not None else None,
            "timings_ms": {k: round(float(v), 3) for k, v in self.timings_ms.items()},
        })
        return out


def _num(x: float | None, nd: int = 4) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)
