"""The JSON of one localization: the line of ``oreos localize --json`` and the answer of ``POST /localize``.

One function makes it, :func:`result_line`, for the CLI and the service alike. Its fields are
documented once, by :class:`ResultLine` (a pydantic model that only describes them);
``docs/result.schema.json`` is that model's JSON Schema, written by ``python scripts/result_schema.py``
and checked to be up to date by ``tests/test_result_schema.py``, which also validates real lines of
the CLI and the service against it.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    from oreos.localization.result import LocalizationResult

Status = Literal["ok", "unreadable", "bad_scan", "other_sensor", "not_verified"]
""":data:`~oreos.localization.result.STATUSES` (a test checks they are the same)."""
Ms = Annotated[float, Field(ge=0)]
Row = Annotated[list[float], Field(min_length=4, max_length=4)]
Matrix4 = Annotated[list[Row], Field(min_length=4, max_length=4)]


class Timings(BaseModel):
    """Wall time of each stage of this scan's localization, in milliseconds (0 for a stage not reached)."""

    model_config = ConfigDict(extra="forbid")
    project: Ms = Field(description="Checking the scan and its range image.")
    describe: Ms = Field(description="The model's descriptors of the scan.")
    search: Ms = Field(description="The nearest map places (and their re-ranking).")
    yaw: Ms = Field(description="The model's yaw of the scan in each candidate place.")
    icp: Ms = Field(description="ICP on the candidates, the verification, preparing a place's cloud on its first use.")
    total: Ms = Field(description="The whole localization of this scan (the table's ms); never the start-up.")


class BestGuessLine(BaseModel):
    """ICP's best alignment of a failed localization: a diagnostic, never the answer."""

    model_config = ConfigDict(extra="forbid")
    x: float | None
    y: float | None
    yaw_deg: float | None
    candidate: int
    candidate_frame_id: int
    yaw_estimate_deg: float | None
    fitness: float | None


class TruthLine(BaseModel):
    """The scan's ground-truth pose (``oreos localize --gt``), in the map's world frame."""

    model_config = ConfigDict(extra="forbid")
    x: float | None = Field(description="[m]")
    y: float | None = Field(description="[m]")
    yaw_deg: float | None = Field(description="[deg]")


class ResultLine(BaseModel):
    """One scan's localization in a place map; positions in metres and angles in degrees, in the map's world
    frame. A failure (``success: false``) carries no pose: ``x``, ``y``, ``yaw_deg``, ``yaw_estimate_deg``,
    ``yaw_confidence`` and ``T_world_scan`` are null, ``candidate`` and ``candidate_frame_id`` -1."""

    model_config = ConfigDict(extra="forbid", title="oreos localization result")
    scan: str = Field(description="The scan: its path (CLI), BAG:TOPIC#I or FILE.pcap#I, or the uploaded file's name "
                      "(service).")
    x: float | None = Field(description="Position x of the scan's LiDAR in the map's world frame [m].")
    y: float | None = Field(description="Position y [m].")
    yaw_deg: float | None = Field(description="Heading about z [deg], after ICP.")
    candidate: int = Field(ge=-1, description="Index of the verified map place (-1 on a failure).")
    candidate_frame_id: int = Field(description="That place's frame number in the dataset it came from (-1 on a "
                                    "failure).")
    yaw_estimate_deg: float | None = Field(description="The model's heading before ICP [deg].")
    yaw_confidence: float | None = Field(description="The model's confidence in that heading, 0..1.")
    fitness: float | None = Field(description="Share of the scan's points near the place's cloud after ICP (0 when "
                                  "ICP never ran).")
    success: bool = Field(description="Whether the pose was verified; only then is there a pose.")
    status: Status = Field(description="ok, unreadable (the file), bad_scan (empty, tiny, all NaN), other_sensor, "
                           "not_verified (no candidate passed ICP's checks).")
    reason: str = Field(description="Why, in one line ('ok' on a success).")
    best_guess: BestGuessLine | None = Field(description="ICP's best try of a failure, if ICP ran.")
    timings_ms: Timings
    T_world_scan: Matrix4 | None = Field(description="The pose as a 4x4 matrix (rows), T_world_lidar; null on a "
                                         "failure.")
    time_s: float | None = Field(description="The scan's time [s] when known: a bag message's header stamp, a pcap "
                                 "turn's capture time, KITTI times.txt, an NCLT file name; null otherwise (always "
                                 "in the service: an upload has no time).")
    startup_ms: Ms | None = Field(default=None, description="oreos localize only (the service's is load_s of GET "
                                  "/map): the run's start-up before its first scan, loading the model and the map "
                                  "and a warm-up call [ms]; the same on every line of a run, never in timings_ms.")
    rotate_deg: float | None = Field(default=None, description="oreos localize --rotate only: how far the scan "
                                     "was turned about z before it was localized [deg].")
    truth: TruthLine | None = Field(default=None, description="oreos localize --gt (or a bag's --pose-topic) only: "
                                    "the scan's true pose.")
    error_m: float | None = Field(default=None, description="With the truth: the position's error [m]; null for "
                                  "a scan not localized.")
    error_yaw_deg: float | None = Field(default=None, description="With the truth: the heading's error [deg]; null "
                                      "for a scan not localized.")
    right: bool | None = Field(default=None, description="With the truth: within --right-m and --right-deg of it; "
                               "null for a scan not localized.")


def pose_matrix_json(T: np.ndarray | None) -> list[list[float]] | None:
    """A 4x4 pose as nested lists (rows), 9 decimals; None for no pose."""
    if T is None:
        return None
    return [[round(float(v), 9) for v in row] for row in T]


def result_line(result: LocalizationResult, scan: str, *, time_s: float | None = None,
                startup_ms: float | None = None) -> dict[str, Any]:
    """The JSON object of ``result`` (:class:`ResultLine`): every stage in ``timings_ms``, the pose matrix,
    the scan's time; ``startup_ms`` only where given (the CLI's run)."""
    from oreos.localization.localizer import STAGES

    line = result.to_json_dict(scan)
    line["timings_ms"] = {s: line["timings_ms"].get(s, 0.0) for s in STAGES}
    line["T_world_scan"] = pose_matrix_json(result.T_world_scan if result.success else None)
    line["time_s"] = None if time_s is None else float(time_s)
    if startup_ms is not None:
        line["startup_ms"] = round(float(startup_ms), 3)
    return line


def result_schema() -> dict[str, Any]:
    """The JSON Schema of a result line (what ``docs/result.schema.json`` holds)."""
    schema = ResultLine.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def result_schema_text() -> str:
    """:func:`result_schema` as the file's text (sorted keys, 2 spaces, a final newline)."""
    return json.dumps(result_schema(), indent=2, sort_keys=True) + "\n"

