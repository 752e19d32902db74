"""`oreos localize --rerun FILE`: a Rerun recording of the run (the optional extra oreos[rerun])."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from localize_helpers import street_map_with_queries
from typer.testing import CliRunner

from oreos.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return street_map_with_queries(tmp_path_factory.mktemp("rerun"))


def test_without_the_extra_it_is_one_error_line(setup, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    out = setup["root"] / "none.rrd"
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--rerun", str(out)])
    assert r.exit_code == 1 and "error: --rerun needs the rerun-sdk package: pip install 'oreos[rerun]'" in r.output
    assert "Traceback" not in r.output and not out.exists()


def test_a_recording_of_the_map_the_scans_and_the_poses(setup):
    pytest.importorskip("rerun", reason="the optional extra oreos[rerun] (rerun-sdk) is not installed")
    out = setup["root"] / "run.rrd"
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"]), "--rerun", str(out)])
    assert r.exit_code == 1, r.output  # one file unreadable: its row, and the recording all the same
    assert f"wrote {out}: a Rerun recording of 2 scans" in " ".join(r.output.split())
    assert out.read_bytes()[:4] == b"RRF2"  # the RRD stream header
    assert not list(out.parent.glob(f".{out.name}.oreos-tmp-*"))
    cli = shutil.which("rerun", path=str(Path(sys.executable).parent))
    if cli is not None:  # the SDK's own tool reads it back
        assert subprocess.run([cli, "rrd", "verify", str(out)], capture_output=True, timeout=120).returncode == 0
        printed = subprocess.run([cli, "rrd", "print", str(out)], capture_output=True, text=True, timeout=120).stdout
        for entity in ("/map/places", "/map/trajectory", "/scan/points", "/scan/place_cloud", "/scan/pose",
                       "/scan/status", "/localized/poses"):
            assert entity in printed, entity
    # an existing file is replaced only with --force
    before = out.stat().st_mtime_ns
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--rerun", str(out)])
    assert r.exit_code == 1 and "--rerun" in r.output and "exists; pass --force" in r.output
    assert out.stat().st_mtime_ns == before
    r = runner.invoke(app, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--rerun", str(out),
                            "--force"])
    assert r.exit_code == 0, r.output
