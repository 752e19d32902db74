"""The command line as users type it: -h beside --help everywhere, no <bool> after flags, arguments in
capitals in usage; `oreos project` of something that is not a scan says what it is."""

from __future__ import annotations

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from oreos.cli.main import app

runner = CliRunner()


def _commands() -> list[list[str]]:
    group = typer.main.get_command(app)
    out = [[]]
    for name, cmd in group.commands.items():
        out.append([name])
        for sub in getattr(cmd, "commands", {}):
            out.append([name, sub])
    return out


@pytest.mark.parametrize("words", _commands(), ids=lambda w: " ".join(w) or "oreos")
def test_dash_h_is_help_without_bool_metavars(words):
    short = runner.invoke(app, [*words, "-h"], terminal_width=120)
    long = runner.invoke(app, [*words, "--help"], terminal_width=120)
    assert short.exit_code == 0 and long.exit_code == 0, short.output
    assert short.output == long.output and "Usage:" in short.output
    assert "<bool>" not in short.output
    usage = next(line for line in short.output.splitlines() if "Usage:" in line)
    assert "{" not in usage  # typer's {scan}: users type SCAN


def test_usage_names_arguments_as_typed():
    r = runner.invoke(app, ["localize", "-h"], terminal_width=120)
    assert "MAP_DIR SCANS..." in r.output
    r = runner.invoke(app, ["sensor", "detect", "-h"], terminal_width=120)
    assert "SCAN" in next(line for line in r.output.splitlines() if "Usage:" in line)


def test_project_of_what_is_not_a_scan_says_what_it_is(tmp_path):
    seq = tmp_path / "seq"
    (seq / "velodyne").mkdir(parents=True)
    np.zeros((200, 4), np.float32).tofile(seq / "velodyne" / "000000.bin")
    image = tmp_path / "range.npy"
    np.save(image, np.full((64, 900), -1.0, np.float32))
    both = tmp_path / "range2.npy"
    np.save(both, np.full((2, 64, 900), -1.0, np.float32))
    cases = {seq: "is a KITTI sequence folder (1 scan in velodyne/)", tmp_path / "seq" / "velodyne": "is a folder (1 scan file)",
             image: "is a range image (64 x 900 array", both: "is a range image (2 x 64 x 900 array",
             tmp_path / "x.png": "is a picture"}
    (tmp_path / "x.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    for path, says in cases.items():
        r = runner.invoke(app, ["project", str(path), "--out", str(tmp_path / "o.npy")])
        assert r.exit_code == 1 and "error:" in r.output and says in r.output, r.output
        assert "Traceback" not in r.output and not (tmp_path / "o.npy").exists()
