"""The command line as users type it: -h beside --help everywhere, no <bool> after flags, arguments in
capitals in usage; `oreos project` of something that is not a scan says what it is."""

from __future__ import annotations

import re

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


def _walk(cmd, words=()):
    yield list(words), cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _walk(sub, (*words, name))


BRACKETED = re.compile(r"\\?\[([^\[\]\s]+)\]")
"""A bracketed word of a help text as written in the source (``oreos[pcap]``; a backslash before it escaped rich)."""


def test_every_bracketed_word_of_the_help_texts_is_shown():
    """Rich markup took ``[pcap]`` for a style: ``localize -h`` said ``pip install 'oreos'`` (issue 26)."""
    checked = 0
    for words, cmd in _walk(typer.main.get_command(app)):
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        wanted = {m.group(0).lstrip("\\") for t in texts for m in BRACKETED.finditer(t)}
        if not wanted:
            continue
        shown = runner.invoke(app, [*words, "--help"], terminal_width=200).output
        for word in wanted:
            assert word in shown, f"oreos {' '.join(words)} --help lost {word!r}:\n{shown}"
            checked += 1
    assert checked >= 4  # the pcap, ros, rerun and distributed extras at least


def test_localize_help_names_the_pcap_extra():
    shown = runner.invoke(app, ["localize", "-h"], terminal_width=200).output
    assert "'oreos[pcap]'" in shown and "'oreos[rerun]'" in shown and "pip install 'oreos'" not in shown
    shown = runner.invoke(app, ["build-map", "-h"], terminal_width=200).output
    assert "'oreos[ros]'" in shown and "'oreos[distributed]'" in shown


def _cli_options() -> set[str]:
    found: set[str] = set()

    def walk(cmd) -> None:
        for p in cmd.params:
            found.update(o for o in [*p.opts, *p.secondary_opts] if o.startswith("--"))
        for sub in getattr(cmd, "commands", {}).values():
            walk(sub)

    walk(typer.main.get_command(app))
    return found


OTHER_TOOLS = {"--data-binary": "curl", "--head": "ray start", "--option": "the README's placeholder"}
"""Options the README names that belong to no oreos command nor script of this repository."""


def test_every_option_the_readme_names_exists():
    """An option the README names is one of an oreos command, or of a script in scripts/ or benchmarks/ (or of
    curl/ray): the README says what the code takes (issue 26: it once said train had no --pose-topic)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text()
    scripts = "".join(p.read_text() for d in ("scripts", "benchmarks") for p in sorted((root / d).glob("*.py")))
    cli = _cli_options() | {"--help"}
    named = set(re.findall(r"(?<![\w-])(--[a-z][\w-]*)", readme))
    unknown = sorted(o for o in named - cli if o not in OTHER_TOOLS and f'"{o}"' not in scripts)
    assert not unknown, f"the README names options no command or script takes: {unknown}"
    assert {"--pose-topic", "--topic", "--poses"} <= cli & named
    assert _false_absences(readme) == []
    assert _false_absences("bags not yet: `train` has no `--pose-topic`") == ["train --pose-topic"]


def _false_absences(text: str) -> list[str]:
    """The README's "`CMD` has no `--OPT`" claims that are false: CMD takes OPT."""
    group = typer.main.get_command(app)
    false = []
    for words, opt in re.findall(r"`(?:oreos )?([a-z][\w -]*)` has no `(--[\w-]+)`", text):
        cmd = group
        for w in words.split():
            cmd = cmd.commands[w]
        if any(opt in p.opts for p in cmd.params):
            false.append(f"{words} {opt}")
    return false


def test_python_dash_m_runs_the_command():
    """`python -m oreos.cli.main ...` is the oreos command (it once imported the commands and did nothing)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "oreos.cli.main", "map", "-h"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Usage:" in r.stdout and "merge" in r.stdout
