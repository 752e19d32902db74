"""The CLI: --help, --version, `oreos project` writing exact .npy and a .png, one-line errors."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from oreos import __version__
from oreos.cli.main import app

runner = CliRunner()


def test_help_and_version():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0 and "project" in r.output
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output


def test_project_matches_overlapnet_oracle(shared_data, tmp_path):
    for frame in ("000000", "000001"):
        out = tmp_path / f"{frame}.npy"
        r = runner.invoke(app, ["project", str(shared_data / f"kitti/sequences/00/velodyne/{frame}.bin"),
                                "--sensor", "overlapnet", "--out", str(out)])
        assert r.exit_code == 0, r.output
        assert np.array_equal(np.load(out), np.load(shared_data / f"overlapnet_range/depth/{frame}.npy"))


def test_project_png(shared_data, tmp_path):
    out = tmp_path / "x.png"
    r = runner.invoke(app, ["project", str(shared_data / "nclt/2012-01-15/velodyne_sync/1326652795280148.bin"),
                            "--sensor", "hdl32", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_project_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"\0" * 17)
    r = runner.invoke(app, ["project", str(bad), "--out", str(tmp_path / "o.npy")])
    assert r.exit_code == 1
    assert "error:" in r.output and "not a whole number of KITTI points" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o.npy").exists()
    r = runner.invoke(app, ["project", str(bad), "--sensor", "hdl128", "--out", str(tmp_path / "o.npy")])
    assert r.exit_code == 1 and "unknown sensor 'hdl128'" in r.output
    r = runner.invoke(app, ["project", str(bad), "--out", str(tmp_path / "o.txt")])
    assert r.exit_code == 1 and "must be .npy or .png" in r.output
