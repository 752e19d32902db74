"""A failed localization never answers with a pose; each refusal names the check (and option) really at fault."""

from __future__ import annotations

import math

import numpy as np
import pytest
from typer.testing import CliRunner

from oreos.baselines.factory import make_method
from oreos.cli.localize import EXIT_NOT_LOCALIZED, EXIT_UNREADABLE, summarize, table_row
from oreos.cli.main import app
from oreos.errors import ConfigError, WeightsError
from oreos.localization.result import BestGuess, LocalizationResult
from oreos.localization.localizer import LocalizerConfig
from oreos.localization.scan_checks import check_image_fit
from oreos.sensors import get_sensor


def _guess() -> BestGuess:
    T = np.eye(4)
    T[:2, 3] = (123.4567, -76.5432)
    return BestGuess(123.4567, -76.5432, 0.0, T, candidate=7, candidate_frame_id=70, yaw_estimate_deg=12.5,
                     fitness=0.21)


def test_a_failure_cannot_carry_a_pose_even_when_given_one():
    res = LocalizationResult(False, "no candidate verified", x_m=1.0, y_m=2.0, yaw_deg=3.0, T_world_scan=np.eye(4),
                             best_guess=_guess(), candidate=7, fitness=0.21)
    assert res.status == "not_verified"
    assert math.isnan(res.x_m) and math.isnan(res.y_m) and math.isnan(res.yaw_deg) and res.T_world_scan is None
    assert res.best_guess is not None and res.best_guess.x_m == 123.4567
    with pytest.raises(ValueError, match="contradicts"):
        LocalizationResult(True, "ok", status="unreadable")


def test_json_of_a_failure_has_null_answer_fields_and_the_guess_under_its_own_name():
    res = LocalizationResult(False, "no candidate verified", best_guess=_guess(), candidate=7, candidate_frame_id=70,
                             yaw_estimate_deg=12.5, yaw_confidence=0.9, fitness=0.21, icp_tries=4)
    d = res.to_json_dict("q.bin")
    assert {k: d[k] for k in ("x", "y", "yaw_deg", "yaw_estimate_deg", "yaw_confidence")} == dict.fromkeys(
        ("x", "y", "yaw_deg", "yaw_estimate_deg", "yaw_confidence"))
    assert d["candidate"] == -1 and d["candidate_frame_id"] == -1
    assert d["success"] is False and d["status"] == "not_verified" and d["fitness"] == 0.21
    assert d["best_guess"] == {"x": 123.4567, "y": -76.5432, "yaw_deg": 0.0, "candidate": 7, "candidate_frame_id": 70,
                               "yaw_estimate_deg": 12.5, "fitness": 0.21}
    ok = LocalizationResult(True, "ok", x_m=1.0, y_m=2.0, yaw_deg=3.0, candidate=7).to_json_dict()
    assert ok["x"] == 1.0 and ok["candidate"] == 7 and ok["best_guess"] is None and ok["status"] == "ok"


def test_table_row_of_a_failure_shows_dashes_and_why():
    res = LocalizationResult(False, "no candidate verified", best_guess=_guess(), candidate=7,
                             yaw_estimate_deg=12.5, fitness=0.21, icp_tries=4, timings_ms={"total": 30.0})
    row = table_row("q.bin", res)
    assert row[1:5] == ["-", "-", "-", "-"]  # x, y, yaw, place
    assert row[5] == "0.21" and "not verified" in row[6]
    assert not any("123.4" in c or "-76.5" in c or "12.5" in c for c in row)
    unread = table_row("u.bin", LocalizationResult(False, "cannot read scan: u.bin: gone", status="unreadable"))
    assert unread[1:6] == ["-"] * 5 and "unreadable" in unread[6]


def test_summary_counts_and_exit_codes():
    def r(status: str, ms: float) -> LocalizationResult:
        return LocalizationResult(status == "ok", status, status=status, timings_ms={"total": ms})

    s = summarize([r("ok", 10.0), r("unreadable", 0.1), r("other_sensor", 2.0), r("ok", 30.0)])
    assert (s.localized, s.failed, s.unreadable, s.median_ms) == (2, 1, 1, 10.0)  # unread files not in latency
    assert s.exit_code == EXIT_UNREADABLE == 1
    assert s.line() == "4 scans: 2 localized, 1 not localized, 1 unreadable; median latency 10.0 ms"
    assert summarize([r("ok", 10.0), r("not_verified", 50.0)]).exit_code == EXIT_NOT_LOCALIZED == 3
    assert summarize([r("ok", 10.0)]).exit_code == 0
    assert summarize([r("unreadable", 1.0)]).line().endswith("median latency -")


# ------------------------------------------------------------------ sensor checks: each says what failed
def _image(rows_filled: int, share_per_row: float, rows: int = 64, cols: int = 900) -> np.ndarray:
    img = np.full((rows, cols), -1.0, np.float32)
    img[:rows_filled, : int(share_per_row * cols)] = 0.5
    return img


def test_row_check_names_the_rows_and_the_requirement():
    msg = check_image_fit(_image(16, 0.9), get_sensor("hdl64"), map_fill=0.2, config=LocalizerConfig())
    assert "fills only 16 of the 64 image rows, fewer than the 26 required" in msg
    assert "pixels" not in msg


def test_fill_check_names_the_pixels_not_the_rows():
    # every row and every column is filled (the row and column checks pass: each holds 3% of its pixels), but only
    # 3% of the pixels against the map's 78%: two pixels a column, on rows that walk down the image
    sparse = np.full((64, 900), -1.0, np.float32)
    cols = np.arange(900)
    sparse[(2 * cols) % 64, cols] = sparse[(2 * cols + 1) % 64, cols] = 0.5
    msg = check_image_fit(sparse, get_sensor("hdl64"), map_fill=0.78, config=LocalizerConfig())
    assert "fills 3% of the image pixels, fewer than the 39% required" in msg and "78%" in msg
    assert "rows" not in msg and "columns" not in msg
    assert check_image_fit(_image(64, 0.8), get_sensor("hdl64"), map_fill=0.78, config=LocalizerConfig()) == ""


# ------------------------------------------------------------------ evaluate --methods fpfh
def test_fpfh_blames_its_place_option(monkeypatch):
    monkeypatch.setattr("oreos.baselines.factory.is_shipped", lambda name: name not in ("locnet", "locnet++"))
    with pytest.raises(WeightsError, match=r"--fpfh-place locnet\+\+.*no shipped weights.*another --fpfh-place "
                                           r"\(oreos, oreos-eq, scancontext\)"):
        make_method("fpfh")  # the default place method, locnet++, without its shipped weights
    for bad in ("fpfh", "bogus"):
        with pytest.raises(ConfigError, match=f"--fpfh-place '{bad}'.*choose from"):
            make_method("fpfh", fpfh_place=bad)


def test_evaluate_fpfh_error_names_the_option(tmp_path, monkeypatch):
    monkeypatch.setattr("oreos.baselines.factory.is_shipped", lambda name: name not in ("locnet", "locnet++"))
    from eval_world import WorldDataset, box_world, write_kitti_layout

    world = box_world(1)
    a = WorldDataset(world, np.c_[np.arange(-12, 13, 6.0), np.zeros(5), np.zeros(5)], "a")
    b = WorldDataset(world, np.c_[np.arange(-9, 10, 9.0), np.full(3, 0.4), np.zeros(3)], "b")
    write_kitti_layout(tmp_path / "world", [a, b])
    r = CliRunner().invoke(app, ["evaluate", str(tmp_path / "world"), "--methods", "fpfh", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1, r.output
    line = r.output.strip().splitlines()[-1]
    assert line.startswith("error:") and "--fpfh-place locnet++" in line, r.output


def test_points_at_float32_max_are_not_called_nan():
    from oreos.localization.localizer import LocalizerConfig
    from oreos.localization.scan_checks import check_scan
    from oreos.sensors import get_sensor

    big = np.full((5000, 4), np.finfo(np.float32).max, dtype=np.float32)
    checked = check_scan(big, get_sensor("hdl64"), LocalizerConfig())
    assert checked.points is None and checked.status == "bad_scan"
    assert "NaN" not in checked.reason and "tiny scan" in checked.reason
