"""The one schema of a localization's JSON (``oreos localize --json`` and ``POST /localize``): the committed
``docs/result.schema.json`` is what the model gives, and it holds every line :func:`result_line` makes.

Real lines of the CLI and of the service are validated against the file in ``tests/test_cli_localize.py``
and ``tests/test_service.py`` (:func:`check_line` here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema", reason="jsonschema (the dev extra) is not installed")

from oreos.geometry import se2_to_matrix  # noqa: E402
from oreos.localization.result import STATUSES, BestGuess, LocalizationResult  # noqa: E402
from oreos.localization.result_line import ResultLine, Timings, result_line, result_schema  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCHEMA_FILE = ROOT / "docs" / "result.schema.json"


def check_line(line: dict[str, Any]) -> None:
    """Validate one JSON line against the committed schema (jsonschema's ValidationError if it does not fit)."""
    schema = json.loads(SCHEMA_FILE.read_text())
    jsonschema.validate(line, schema, cls=jsonschema.Draft202012Validator)


def test_the_committed_schema_is_what_the_model_gives():
    assert json.loads(SCHEMA_FILE.read_text()) == result_schema()
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "result_schema.py"), "--check"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    jsonschema.Draft202012Validator.check_schema(result_schema())


def test_the_schema_names_every_status_and_stage():
    from oreos.localization.localizer import STAGES

    assert tuple(Timings.model_fields) == STAGES
    status = result_schema()["properties"]["status"]
    assert tuple(status["enum"]) == STATUSES
    required = set(result_schema()["required"])
    assert {"T_world_scan", "time_s", "timings_ms", "success", "status"} <= required
    optional = {"startup_ms", "rotate_deg", "truth", "error_m", "error_yaw_deg", "right"}  # the CLI's run, --rotate, --gt
    assert "startup_ms" not in required and set(ResultLine.model_fields) - required == optional


def _results() -> list[LocalizationResult]:
    T = se2_to_matrix(3.0, -4.0, 30.0, 1.7)
    ok = LocalizationResult(True, "ok", x_m=3.0, y_m=-4.0, yaw_deg=30.0, T_world_scan=T, candidate=2,
                            candidate_frame_id=95, yaw_estimate_deg=29.5, yaw_confidence=0.8, fitness=0.9,
                            timings_ms={s: 1.0 for s in ("project", "describe", "search", "yaw", "icp", "total")})
    guess = BestGuess(1.0, 2.0, 3.0, T, 1, 7, 4.0, 0.2)
    failed = LocalizationResult(False, "fitness 0.2 below 0.5", best_guess=guess, fitness=0.2)
    unreadable = LocalizationResult(False, "cannot read scan: x.bin: no such scan file", status="unreadable",
                                    timings_ms={"total": 0.1})
    return [ok, failed, unreadable, LocalizationResult(False, "no points", status="bad_scan")]


def test_every_kind_of_result_makes_a_line_of_the_schema():
    ok, failed, unreadable, bad = (result_line(r, "q.bin") for r in _results())
    for line in (ok, failed, unreadable, bad):
        check_line(line)
        check_line(json.loads(json.dumps(line)))  # as it is sent
    assert ok["T_world_scan"][0][3] == 3.0 and ok["T_world_scan"][3] == [0.0, 0.0, 0.0, 1.0]
    assert np.allclose(np.asarray(ok["T_world_scan"]), se2_to_matrix(3.0, -4.0, 30.0, 1.7))
    assert failed["T_world_scan"] is None and failed["x"] is None and failed["best_guess"]["x"] == 1.0
    assert unreadable["timings_ms"] == {"project": 0.0, "describe": 0.0, "search": 0.0, "yaw": 0.0, "icp": 0.0,
                                        "total": 0.1}
    timed = result_line(_results()[0], "q.bin", time_s=12.5, startup_ms=812.25)
    check_line(timed)
    assert timed["time_s"] == 12.5 and timed["startup_ms"] == 812.25 and "startup_ms" not in ok


@pytest.mark.parametrize("change", [
    lambda d: d.pop("T_world_scan"),  # the service's line before issue 26
    lambda d: d.pop("time_s"),
    lambda d: d.update(status="lost"),
    lambda d: d.update(extra=1),
    lambda d: d["timings_ms"].pop("icp"),
    lambda d: d.update(T_world_scan=[[1.0, 0.0, 0.0]]),
    lambda d: d.update(startup_ms=-1.0),
])
def test_a_line_that_breaks_the_schema_is_refused(change):
    line = result_line(_results()[0], "q.bin")
    change(line)
    with pytest.raises(jsonschema.ValidationError):
        check_line(line)
