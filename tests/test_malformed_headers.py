"""Issue 29, scan headers: fields at extreme values (negative, 0, 2**31, 2**63, 10**26) are one ScanReadError
naming the file, checked against the file's size before anything is allocated; in ``oreos project`` and
``oreos sensor detect`` one ``error:`` line. And a sensor of more than 2**24 pixels projects every point
into its own pixel (the flat index was computed in float32)."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import one_error_line, synthetic_scan
from oreos.cli.main import app
from oreos.errors import ScanReadError
from oreos.io.readers import read_scan

runner = CliRunner()
PTS = synthetic_scan(200)
BODY = PTS.astype("<f4").tobytes()
XYZI = "property float x\nproperty float y\nproperty float z\nproperty float intensity\n"


def npy(shape: str, descr: str = "<f4", body: bytes = BODY) -> bytes:
    header = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}".encode()
    return b"\x93NUMPY\x01\x00v\x00" + header.ljust(117) + b"\n" + body


def pcd(*, count: str = "1 1 1 1", width: str = "200", height: str = "1", points: str = "200", mode: str = "binary",
        body: bytes = BODY) -> bytes:
    return (f"VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT {count}\nWIDTH {width}\n"
            f"HEIGHT {height}\nPOINTS {points}\nDATA {mode}\n").encode() + body


def ply(count: str, fmt: str = "binary_little_endian", body: bytes = BODY) -> bytes:
    return f"ply\nformat {fmt} 1.0\nelement vertex {count}\n{XYZI}end_header\n".encode() + body


ASCII = "".join(f"{x:.3f} {y:.3f} {z:.3f} {i:.3f}\n" for x, y, z, i in PTS).encode()
BIG = {"2**31": str(2**31), "2**63": str(2**63), "10**26": str(10**26)}
CASES = {
    # .npy: numpy's header parser takes negative and huge dimensions
    "neg-2-2.npy": (npy("(-2, -2)"), "a negative size"),
    "neg-rows.npy": (npy("(-50, 4)"), "a negative size"),
    "zero-by-huge.npy": (npy(f"(0, {10**26})"), "larger than any array can be"),
    "huge-by-zero.npy": (npy(f"({2**63}, 0)"), "larger than any array can be"),
    "rows-2-63.npy": (npy(f"({2**62}, 4)"), "larger than any array can be"),
    "rows-2-31.npy": (npy(f"({2**31}, 4)"), "declares a 2147483648 x 4 float32 array (32.00 GiB)"),
    "zero-bytes.npy": (npy("(200, 4)", "|V0"), "items of 0 bytes"),
    # PCD: huge COUNT, POINTS, WIDTH, HEIGHT, binary and ascii
    **{f"count-{k}.pcd": (pcd(count=f"1 1 1 {v}"), f"COUNT {float(v):.3g}" if int(v) >= 10**12 else f"COUNT {v}")
       for k, v in BIG.items()},
    **{f"count-{k}-ascii.pcd": (pcd(count=f"1 1 1 {v}", mode="ascii", body=ASCII), "COUNT") for k, v in BIG.items()},
    **{f"points-{k}.pcd": (pcd(width=v, points=v), "POINTS") for k, v in BIG.items()},
    **{f"points-{k}-ascii.pcd": (pcd(width=v, points=v, mode="ascii", body=ASCII), "POINTS") for k, v in BIG.items()},
    "height-huge.pcd": (pcd(width="0", height=str(10**26), points="0"), "HEIGHT 1e+26"),
    "width-x-height.pcd": (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 3000\nHEIGHT 3000\nDATA ascii\n"
                           + ASCII, "WIDTH x HEIGHT = 3000 x 3000 points are more than a file"),
    "values-vs-bytes.pcd": (pcd(count="1 1 1 600", width="10", points="10", mode="ascii", body=b"1 " * 2000),
                            "cannot hold the 10 x 603 values"),
    # PLY: a huge vertex count, binary and ascii
    **{f"vertex-{k}.ply": (ply(v), "element 'vertex' count") for k, v in BIG.items()},
    **{f"vertex-{k}-ascii.ply": (ply(v, "ascii", ASCII), "element 'vertex' count") for k, v in BIG.items()},
    "vertex-zero-huge-face.ply": (b"ply\nformat ascii 1.0\nelement vertex 0\n" + XYZI.encode()
                                  + f"element face {10**20}\nend_header\n".encode(), "element 'face' count 1e+20"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_extreme_header_fields_are_one_error_naming_the_file(tmp_path, name):
    data, message = CASES[name]
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(ScanReadError) as info:
        read_scan(path, min_points=1)
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and message in msg and "\n" not in msg, msg


def test_headers_of_real_sizes_still_read(tmp_path):
    """The size checks refuse nothing a well-formed file holds: the same 200 points in every format."""
    for name, data in {"a.pcd": pcd(mode="ascii", body=ASCII), "b.pcd": pcd(), "a.ply": ply("200", "ascii", ASCII),
                       "b.ply": ply("200"), "c.npy": npy("(200, 4)")}.items():
        (tmp_path / name).write_bytes(data)
        np.testing.assert_allclose(read_scan(tmp_path / name), PTS, atol=5e-4 if name.startswith("a.") else 0)


@pytest.mark.parametrize("name", ["neg-2-2.npy", "zero-by-huge.npy", "count-10**26.pcd", "points-2**63-ascii.pcd",
                                  "vertex-10**26.ply", "vertex-2**63-ascii.ply"])
def test_project_and_sensor_detect_give_one_error_line(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(CASES[name][0])
    line = one_error_line(runner.invoke(app, ["project", str(path), "--out", str(tmp_path / "img.npy")]), path)
    assert CASES[name][1].split(" ")[0] in line
    assert not (tmp_path / "img.npy").exists()
    one_error_line(runner.invoke(app, ["sensor", "detect", str(path)]), path)


# ------------------------------------------------------------------ projection beyond 2**24 pixels
def test_a_sensor_of_more_than_2_24_pixels_puts_each_point_in_its_own_pixel(tmp_path):
    """1025 x 16384 pixels (the sensor file allows 2048 x 16384): on the last row, the last column and
    column 7, where float32 ``row * cols + col`` rounds past the image's end and to column 8."""
    from oreos.sensors.file import load_sensor_file
    from oreos.sensors.projection import EMPTY, project

    (tmp_path / "big.yaml").write_text("name: big\nrows: 1025\ncols: 16384\nfov_up_deg: 10.0\nfov_down_deg: -10.0\n"
                                       "max_range_m: 100.0\n")
    sensor = load_sensor_file(tmp_path / "big.yaml")
    assert sensor.rows * sensor.cols > 2**24
    # both far below the field of view (clipped into the last row); azimuth just under -180 deg: the last
    # column; azimuth (1 - 15 / 16384) * 180 deg: the middle of column 7 (column 0 looks backwards)
    az = np.pi * (1 - 15 / 16384)
    pts = np.array([[-20.0, -1e-5, -40.0], [15.0 * np.cos(az), 15.0 * np.sin(az), -30.0]], np.float32)
    image = project(pts, sensor)
    assert sorted(np.argwhere(image != EMPTY).tolist()) == [[1024, 7], [1024, 16383]]
    assert image[1024, 16383] == pytest.approx(np.hypot(20.0, 40.0), rel=1e-6)
    assert image[1024, 7] == pytest.approx(np.hypot(15.0, 30.0), rel=1e-6)
