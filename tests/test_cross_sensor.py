"""Scans of another sensor than the model's (OS1-64, HDL-32E in the HDL-64E projection): the map records how its
own scans fit, queries are checked against that; the real scans of ../shared/data localize or fail, never wrongly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.geometry import rot_z, wrap_deg, yaw_deg_of
from oreos.io.readers import read_scan
from oreos.io.writers import write_pcd
from oreos.localization.localizer import LocalizerConfig
from oreos.map.describe import median_fit, outside_fov_share, row_share
from oreos.localization.scan_checks import check_image_fit, check_scan
from oreos.sensors import get_sensor


def _at_elevations(elevations_deg: list[float], n_each: int = 1000, r_m: float = 10.0) -> np.ndarray:
    """``n_each`` points at each elevation, all around, ``r_m`` away."""
    az = np.linspace(-np.pi, np.pi, n_each, endpoint=False)
    rows = []
    for el in np.radians(elevations_deg):
        rows.append(np.stack([r_m * np.cos(el) * np.cos(az), r_m * np.cos(el) * np.sin(az),
                              np.full_like(az, r_m * np.sin(el)), np.zeros_like(az)], axis=1))
    return np.concatenate(rows).astype(np.float32)


def test_outside_share_counts_the_points_beyond_the_fov_and_its_3_deg_margin():
    hdl64 = get_sensor("hdl64")  # +2 .. -24.8 deg: inside means -27.8 .. +5 deg
    pts = _at_elevations([10.0, 4.0, -10.0, -27.0, -29.0])
    assert outside_fov_share(pts, hdl64) == pytest.approx(2 / 5)  # +10 and -29 are outside
    assert outside_fov_share(np.zeros((0, 3), np.float32), hdl64) == 0.0


def test_row_share_and_the_medians_a_map_records():
    image = np.full((64, 900), -1.0, np.float32)
    image[:16, :] = 0.5           # 16 rows full
    image[16, :10] = 0.5          # 10 / 900 pixels: less than 2 % of the row
    assert row_share(image) == 16 / 64
    assert median_fit([(0.2, 0.3, 0.5), (0.4, 0.1, 0.25), (0.3, 0.5, 1.0)]) == {
        "median_image_fill": 0.3, "median_outside_fov": 0.3, "median_row_share": 0.5}


def test_a_query_is_checked_against_what_the_maps_own_scans_look_like():
    hdl64, cfg = get_sensor("hdl64"), LocalizerConfig()
    pts = _at_elevations([12.0, -5.0, -10.0], n_each=2000)  # a third outside the HDL-64E's view
    refused = check_scan(pts, hdl64, cfg)
    assert refused.status == "other_sensor" and "33% of its points" in refused.reason and "10% allowed" in refused.reason
    assert check_scan(pts, hdl64, cfg, map_outside_fov=0.30).status == "ok"            # a map of such scans
    far = check_scan(pts, hdl64, cfg, map_outside_fov=0.20)                             # 33 % > 20 + 10 %
    assert far.status == "other_sensor" and "30% allowed; the map's own scans have 20%" in far.reason
    image = np.full((64, 900), -1.0, np.float32)
    image[::3, :] = 0.5  # 22 of the 64 rows: an HDL-32E seen in an HDL-64E image
    assert "22 of the 64 image rows, fewer than the 26 required" in check_image_fit(image, hdl64, 0.3, cfg)
    assert check_image_fit(image, hdl64, 0.3, cfg, map_row_share=22 / 64) == ""
    # a map whose own scans fill 89 % of the rows: 0.4 * 0.89 * 64 = 22.8 rows required
    assert "fewer than the 23 required" in check_image_fit(image, hdl64, 0.3, cfg, map_row_share=0.89)


# ------------------------------------------------------------------ the real scans
def _folder(root: Path, scans: list[Path], poses: list[np.ndarray]) -> Path:
    root.mkdir()
    for s in scans:
        (root / s.name).symlink_to(s)
    (root / "poses.txt").write_text("".join(" ".join(f"{v:.9g}" for v in T[:3].ravel()) + "\n" for T in poses))
    return root


def _localize_turned(runner: CliRunner, map_dir: Path, scan: Path, heading_deg: float, tmp: Path) -> dict:
    pts = read_scan(scan)
    pts[:, :3] = pts[:, :3] @ rot_z(heading_deg)[:3, :3].astype(np.float32)  # the sensor turned by +heading
    q = tmp / f"{scan.stem}_{heading_deg:g}.pcd"
    write_pcd(q, pts)
    res = runner.invoke(app, ["localize", str(map_dir), str(q), "--json"])
    assert res.exit_code in (0, 3), res.output
    return json.loads(res.stdout.splitlines()[0])


def _error(row: dict, T_ref: np.ndarray) -> tuple[float, float]:
    T = np.asarray(row["T_world_scan"])
    return float(np.hypot(*(T[:2, 3] - T_ref[:2, 3]))), abs(float(wrap_deg(yaw_deg_of(T) - yaw_deg_of(T_ref))))


def test_mulran_os1_64_keyframes_localize_at_a_turned_heading_with_the_shipped_weights(shared_data, tmp_path):
    d = shared_data / "mulran" / "KAIST03"
    poses = [np.vstack([p.reshape(3, 4), [0, 0, 0, 1]]) for p in np.loadtxt(d / "poses.txt")]
    scans = sorted((d / "Scans").glob("*.pcd"))
    src = _folder(tmp_path / "src", scans[0:8:2], poses[0:8:2])  # keyframes 0, 2, 4, 6
    runner = CliRunner()
    res = runner.invoke(app, ["build-map", str(src), "--out", str(tmp_path / "map"), "--every-m", "0"])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "map" / "manifest.json").read_text())["build"]
    assert 0.25 < info["median_outside_fov"] < 0.4  # OS1-64's +17.8 deg top beyond the HDL-64E's +2 (+3)
    assert "note: these scans are not hdl64's" in " ".join(res.output.split())
    row = _localize_turned(runner, tmp_path / "map", scans[3], 90.0, tmp_path)  # keyframe 3, between 2 and 4
    assert row["success"], row["reason"]
    err_m, err_deg = _error(row, poses[3] @ rot_z(90.0))
    assert err_m < 0.3 and err_deg < 1.0


def test_a_map_of_the_sensors_own_scans_records_that_they_fit(shared_data, tmp_path):
    res = CliRunner().invoke(app, ["build-map", str(shared_data / "kitti" / "sequences" / "00"), "--frames", "0-1",
                                   "--every-m", "0", "--out", str(tmp_path / "map")])
    assert res.exit_code == 0, res.output
    build = json.loads((tmp_path / "map" / "manifest.json").read_text())["build"]
    assert build["median_outside_fov"] < 0.01 and build["median_row_share"] > 0.9
    assert "note:" not in res.output


def test_hdl32_pair_localizes_and_a_scan_of_another_city_is_refused(shared_data, tmp_path):
    d = shared_data / "hdl32_pair"
    a, b = d / "251370668.pcd", d / "251371071.pcd"
    rel = np.loadtxt(d / "relative.txt")
    runner = CliRunner()
    res = runner.invoke(app, ["build-map", str(_folder(tmp_path / "src", [a], [np.eye(4)])),
                              "--out", str(tmp_path / "map"), "--every-m", "0"])
    assert res.exit_code == 0, res.output
    row = _localize_turned(runner, tmp_path / "map", b, 180.0, tmp_path)
    assert row["success"], row["reason"]
    err_m, err_deg = _error(row, rel @ rot_z(180.0))
    assert err_m < 0.3 and err_deg < 1.0
    other = _localize_turned(runner, tmp_path / "map", shared_data / "mulran" / "KAIST03" / "Scans" / "000003.pcd",
                             0.0, tmp_path)
    assert not other["success"] and other["x"] is None and math.isfinite(other["fitness"])
