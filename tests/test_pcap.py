"""Velodyne .pcap captures (oreos[pcap]): a VLP-16 capture the test writes itself, packet by packet, is read
back turn by turn with its ranges, beams and times; poses from a TUM file; `oreos localize` gives a row a turn."""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("velodyne_decoder", reason="the optional extra oreos[pcap] (velodyne-decoder) is not installed")
dpkt = pytest.importorskip("dpkt", reason="dpkt (installed with velodyne-decoder) is missing")

from oreos.cli.main import app  # noqa: E402
from oreos.datasets.factory import open_dataset  # noqa: E402
from oreos.errors import DatasetError  # noqa: E402

runner = CliRunner()
VLP16_BEAMS_DEG = (-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15)  # laser order of the packets
PACKETS_A_TURN = 75  # 75 packets x 12 blocks x 2 firings x 0.2 deg = 360 deg


def range_m(azimuth_deg: float, laser: int) -> float:
    """The range the test encodes: 8..16 m, changing with azimuth and laser."""
    return 12.0 + 4.0 * math.sin(math.radians(azimuth_deg)) + 0.1 * laser


def vlp16_packet(first_azimuth_cdeg: int, t_us: int) -> bytes:
    blocks = b""
    for b in range(12):
        az = (first_azimuth_cdeg + 40 * b) % 36000
        channels = b"".join(struct.pack("<HB", round(range_m((az + 20 * (c // 16)) / 100, c % 16) / 0.002), 50)
                            for c in range(32))
        blocks += struct.pack("<HH", 0xEEFF, az) + channels
    return blocks + struct.pack("<IBB", t_us, 0x37, 0x22)  # strongest return, VLP-16


def write_pcap(path, turns: int, t0_s: float = 1000.0) -> None:
    with open(path, "wb") as fh:
        w = dpkt.pcap.Writer(fh)
        t_us = 0
        for _ in range(turns):
            for p in range(PACKETS_A_TURN):
                udp = dpkt.udp.UDP(sport=2368, dport=2368, data=vlp16_packet(480 * p, t_us))
                udp.ulen = len(udp)
                ip = dpkt.ip.IP(src=b"\xc0\xa8\x01\xc9", dst=b"\xff\xff\xff\xff", p=17, data=udp)
                ip.len = len(ip)
                w.writepkt(bytes(dpkt.ethernet.Ethernet(data=ip, type=dpkt.ethernet.ETH_TYPE_IP)), ts=t0_s + t_us / 1e6)
                t_us += 1333


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    path = tmp_path_factory.mktemp("pcap") / "drive.pcap"
    write_pcap(path, turns=4)
    return path


def test_turns_ranges_beams_and_times(capture):
    ds = open_dataset(capture)
    assert ds.model == "VLP16" and ds.sensor == "vlp16" and ds.poses is None
    assert 3 <= len(ds) <= 4  # the last turn may end with the capture
    assert np.all(np.diff(ds.times_s) > 0.09) and 1000.0 < ds.times_s[0] < 1000.5
    pts = ds.read_points(1)
    assert pts.dtype == np.float32 and pts.shape[1] == 4 and len(pts) > 20_000
    r = np.linalg.norm(pts[:, :3], axis=1)
    el = np.degrees(np.arcsin(pts[:, 2] / r))
    beams = np.asarray(sorted(VLP16_BEAMS_DEG), dtype=np.float64)
    assert np.abs(el[:, None] - beams[None]).min(axis=1).max() < 0.2
    assert 7.9 < r.min() and r.max() < 17.6  # the encoded 8..16 m (+0.1 m a laser)
    assert 0.0 <= pts[:, 3].min() and pts[:, 3].max() <= 1.0
    assert np.array_equal(ds.read_points(0), ds.read_points(0)) and np.array_equal(pts, ds.read_points(1))


def test_a_turn_out_of_range_is_one_clear_error(capture):
    from oreos.errors import OreosError

    ds = open_dataset(capture)
    n = len(ds)
    np.testing.assert_array_equal(ds.read_frame(1), ds.read_points(1))
    with pytest.raises(OreosError, match=rf"^{capture}: no position {n}: it has {n} frames, positions 0\.\.{n - 1}$"):
        ds.read_points(n)
    with pytest.raises(OreosError, match=rf"^{capture}: no frame 99: its {n} frames are 0-{n - 1}$"):
        ds.read_frame(99)


def test_detect_on_a_decoded_turn(capture):
    from oreos.sensors.detect import best_preset, detect_sensor

    det = detect_sensor(open_dataset(capture).read_points(0))
    assert det.rings == 16 and best_preset(det).name == "vlp16"
    assert abs(det.azimuth_samples - 1800) <= 20  # 0.2 deg: the preset's 1800 a turn


def test_poses_from_a_tum_file_by_time(capture, tmp_path):
    ds = open_dataset(capture)
    tum = tmp_path / "gt.tum"
    tum.write_text("".join(f"{t:.6f} {i:.1f} 0 0 0 0 0 1\n" for i, t in enumerate(np.arange(999.0, 1002.0, 0.05))))
    with_poses = open_dataset(capture, poses_file=tum)
    assert with_poses.poses is not None and len(with_poses) == len(ds)
    expected_x = (with_poses.times_s - 999.0) / 0.05
    assert np.allclose(with_poses.poses[:, 0, 3], expected_x, atol=1e-6)
    far = tmp_path / "far.tum"
    far.write_text("5.0 0 0 0 0 0 0 1\n6.0 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match="no pose within"):
        open_dataset(capture, poses_file=far)


def test_localize_gives_a_row_a_turn(capture, tmp_path):
    from localize_helpers import street_kitti_and_tiny_eq

    _ds, seq, weights = street_kitti_and_tiny_eq(tmp_path)
    map_dir = tmp_path / "map"
    r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out", str(map_dir)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["localize", str(map_dir), str(capture), "--json"])
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    n = len(open_dataset(capture))
    assert [row["scan"] for row in rows] == [f"{capture}#{i}" for i in range(n)]
    assert all(row["time_s"] > 1000.0 for row in rows)
    assert r.exit_code in (0, 3)  # read, localized or not (a VLP-16 in an HDL-64E map: other sensor)


def test_a_missing_pcap_is_the_same_one_line_for_every_command(tmp_path):
    """build-map said 'no such dataset folder', localize 'no such pcap file' (issue 26)."""
    from localize_helpers import street_kitti_and_tiny_eq

    _ds, seq, weights = street_kitti_and_tiny_eq(tmp_path)
    map_dir = tmp_path / "map"
    assert runner.invoke(app, ["build-map", str(seq), "--frames", "0", "--every-m", "0", "--weights", str(weights),
                               "--out", str(map_dir)]).exit_code == 0
    gone = tmp_path / "gone.pcap"
    tum = tmp_path / "gt.tum"
    tum.write_text("0 0 0 0 0 0 0 1\n")
    lines = {}
    for words in (["build-map", str(gone), "--poses", str(tum), "--out", str(tmp_path / "m")],
                  ["localize", str(map_dir), str(gone)], ["sensor", "detect", str(gone)],
                  ["map", "add", str(map_dir), str(gone), "--poses", str(tum)]):
        r = runner.invoke(app, words)
        errors = [line for line in r.output.splitlines() if line.startswith("error:")]
        assert r.exit_code == 1 and len(errors) == 1 and "Traceback" not in r.output, r.output
        lines[words[0]] = errors[0]
    assert set(lines.values()) == {f"error: {gone}: no such pcap file"}, lines


def test_not_a_pcap(tmp_path):
    bad = tmp_path / "bad.pcap"
    bad.write_bytes(b"not a capture at all")
    with pytest.raises(DatasetError, match="bad.pcap"):
        open_dataset(bad)


def test_without_the_extra_the_error_says_what_to_install(capture, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "velodyne_decoder", None)  # import fails as if not installed
    r = runner.invoke(app, ["build-map", str(capture), "--out", str(capture.parent / "m")])
    assert r.exit_code == 1 and "pip install 'oreos[pcap]'" in r.output and "Traceback" not in r.output


def test_sensor_detect_reads_the_first_turn_of_a_pcap(capture, tmp_path):
    out = tmp_path / "vlp.yaml"
    r = runner.invoke(app, ["sensor", "detect", str(capture), "--out", str(out), "--name", "puck"])
    assert r.exit_code == 0, r.output
    assert "16 rings" in r.output and "best fit: preset vlp16" in r.output
    from oreos.sensors.file import load_sensor_file

    assert (load_sensor_file(out).rows, load_sensor_file(out).cols) == (16, 900)


def test_a_vlp16_capture_maps_with_its_own_sensor_and_localizes_without_a_circle(capture, tmp_path):
    """Issue 28: build-map --sensor vlp16 was refused (the model takes 64x900); with --sensor hdl64 the map built
    and every turn was other_sensor with a hint to use --sensor vlp16. Now the map is the VLP-16's, its turns are
    judged against it, and detection, the fit check and an HDL-64E map's refusal agree."""
    from localize_helpers import street_kitti_and_tiny_eq

    from oreos.sensors import SENSORS
    from oreos.sensors.detect import detect_sensor, fitting_preset
    from oreos.sensors.fit import does_not_fit

    _ds, seq, weights = street_kitti_and_tiny_eq(tmp_path)
    tum = tmp_path / "gt.tum"
    tum.write_text("".join(f"{t:.6f} {0.01 * i:.2f} 0 0 0 0 0 1\n" for i, t in enumerate(np.arange(999.0, 1002.0, 0.05))))
    r = runner.invoke(app, ["build-map", str(capture), "--sensor", "vlp16", "--poses", str(tum), "--every-m", "0",
                            "--weights", str(weights), "--out", str(tmp_path / "vlp")])
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "vlp" / "manifest.json").read_text())
    assert (manifest["sensor"]["name"], manifest["model_input"]["name"]) == ("vlp16", "hdl64")
    r = runner.invoke(app, ["localize", str(tmp_path / "vlp"), str(capture), "--json"])
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert rows and all(row["status"] != "other_sensor" for row in rows), [row["reason"] for row in rows]
    # the same turn: detected as vlp16, fits it, does not fit hdl64; an HDL-64E map refuses it with that reason
    pts = open_dataset(capture).read_points(1)
    assert fitting_preset(pts, detect_sensor(pts)).name == "vlp16" and does_not_fit(pts, SENSORS["vlp16"]) == ("", "")
    check, why = does_not_fit(pts, SENSORS["hdl64"])
    assert check == "outside"
    r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out",
                            str(tmp_path / "hdl64")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["localize", str(tmp_path / "hdl64"), str(capture), "--json"])
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert rows[1]["status"] == "other_sensor" and rows[1]["reason"] == f"scan does not fit the map's sensor 'hdl64': {why}"
