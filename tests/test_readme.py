"""The README's command blocks run as written, in order, in a fresh working folder.

Every fenced ``bash`` block of README.md is one test, run with ``bash -e`` (a
failing line fails it) in a temporary folder laid out like the repository's
root (``configs``, ``src``, ``benchmarks`` and ``.venv`` linked in, ``../shared``
linked to the real data when it exists), with the venv's ``bin`` first on
PATH; ``python`` blocks run with the venv's interpreter there. The blocks
share the folder, as a reader's shell does: a later block uses the maps an
earlier one built.

A block that cannot run in a test is marked in the README, on the line before
its fence, with ``<!-- readme-test: skip: REASON -->``; it is reported as
skipped with that reason (``pytest -rs`` lists them). A block of an optional
extra is marked ``<!-- readme-test: needs: MODULE -->`` and skips where that
module is not installed. A block that uses
``../shared/data`` skips when the data is absent, and so does every block after
it (they use its outputs).

A block's printed figures are shown after it in a ``text`` block marked
``<!-- readme-test: output -->`` on the line before its fence: every line of it
must be printed by the block (on stdout or stderr; ``...`` stands for any text,
such as a timing, and a run of spaces for any run of whitespace), so a figure
that changes fails the test.

A block whose comments claim a figure it prints ("11 places", "2 localized")
without showing its output asserts it: ``<!-- readme-test: expect: REGEX -->``
before its fence is searched
(Python ``re``, multiline) in what the block printed, stdout and stderr together;
``<!-- readme-test: expect-file: PATH: REGEX -->`` in a file the block wrote
(PATH relative to the working folder). Markers stack, one a line, directly
above the fence; a marker that is followed by no fence fails the parser test.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import pytest

from conftest import shared_data_dir

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MARKER = re.compile(r"^<!--\s*readme-test:\s*([\w-]+)(?::\s*(.*?))?\s*-->\s*$")
MARKER_KINDS = ("skip", "needs", "expect", "expect-file", "output")
FENCE = re.compile(r"^```(\w*)\s*$")
LINKED = ("configs", "src", "benchmarks", "scripts", ".venv")
BLOCK_TIMEOUT_S = 120


@dataclass(frozen=True)
class Block:
    line: int
    """Line of the opening fence (1-based)."""
    lang: str
    text: str
    skip: str | None
    needs: str | None = None
    """A Python module the block needs (an optional extra): it skips where that is not installed."""
    expect: tuple[str, ...] = ()
    """The lines of its ``output`` block: each must be printed by the block (see :func:`missing_lines`)."""
    patterns: tuple[str, ...] = ()
    """Regexes its output must hold (``expect:`` markers): the figures its comments claim."""
    expect_files: tuple[tuple[str, str], ...] = ()
    """(path, pattern): a file the block wrote must hold the pattern."""


def _markers(lines: list[str], fence: int) -> dict[str, list[str]]:
    """The ``readme-test`` markers on the lines directly above line ``fence`` (0-based), by kind, in order."""
    found: dict[str, list[str]] = {}
    i = fence - 1
    while i >= 0 and (m := MARKER.match(lines[i].strip())):
        if m.group(1) not in MARKER_KINDS:
            raise ValueError(f"README.md:{i + 1}: unknown readme-test marker {m.group(1)!r} (one of {MARKER_KINDS})")
        found.setdefault(m.group(1), []).insert(0, m.group(2) or "")
        i -= 1
    return found


def _expect_file(value: str) -> tuple[str, str]:
    path, sep, pattern = value.partition(": ")
    if not sep or not pattern:
        raise ValueError(f"expect-file: {value!r} is not 'PATH: REGEX'")
    return path, pattern


def readme_blocks(text: str) -> list[Block]:
    """The fenced ``bash`` and ``python`` blocks, with the markers on the lines directly above each fence.

    A marker line that is not directly above a fence (a blank line between, or none follows) is an error:
    a claimed figure that is never checked must not pass silently."""
    lines = text.splitlines()
    blocks: list[Block] = []
    attached: set[int] = set()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        found = _markers(lines, start)
        attached.update(range(start - sum(len(v) for v in found.values()), start))
        if lang in ("bash", "python") and "output" in found:
            raise ValueError(f"README.md:{start + 1}: a readme-test marker 'output' goes above the text block "
                             "of what is printed")
        if lang in ("bash", "python"):
            blocks.append(Block(start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n",
                                found.get("skip", [None])[0], found.get("needs", [None])[0], (),
                                tuple(found.get("expect", ())),
                                tuple(_expect_file(v) for v in found.get("expect-file", ()))))
        elif set(found) == {"output"} and lang == "text" and blocks:
            shown = tuple(ln for ln in lines[start + 1 : j] if ln.strip())
            blocks[-1] = replace(blocks[-1], expect=blocks[-1].expect + shown)
        elif found:
            raise ValueError(f"README.md:{start + 1}: readme-test markers above a {lang or 'plain'} block, "
                             "which is not run (only an output marker goes above a text block)")
        i = j + 1
    stray = [n + 1 for n, line in enumerate(lines) if MARKER.match(line.strip()) and n not in attached]
    if stray:
        raise ValueError(f"README.md:{stray[0]}: a readme-test marker not directly above a block's fence")
    return blocks


def unmet_expectations(block: Block, output: str, folder: Path) -> list[str]:
    """What the block claims but did not print or write: one line each (empty: every claim holds)."""
    missing = [f"output lacks /{p}/" for p in block.patterns if not re.search(p, output, re.MULTILINE)]
    for path, pattern in block.expect_files:
        file = folder / path
        if not file.is_file():
            missing.append(f"{path}: not written")
        elif not re.search(pattern, file.read_text(errors="replace"), re.MULTILINE):
            missing.append(f"{path} lacks /{pattern}/")
    return missing


def _word(w: str) -> str:
    """A shown word as a regex; a number in it matches only a whole number (``0.19`` is not ``0.191``)."""
    out = re.escape(w)
    if w[:1].isdigit():
        out = r"(?<![\d.])" + out
    if w[-1:].isdigit():
        out += r"(?![\d])"
    return out


def _pattern(line: str) -> re.Pattern[str]:
    """A shown output line as a regex: ``...`` is any text, a run of whitespace any run of whitespace."""
    pieces = [r"\s+".join(_word(w) for w in re.split(r"\s+", part.strip())) if part.strip() else ""
              for part in line.split("...")]
    return re.compile(r"\s*.*?\s*".join(pieces))


def missing_lines(expected: tuple[str, ...], printed: str) -> list[str]:
    """The ``expected`` lines that no line of ``printed`` holds."""
    out = printed.splitlines()
    return [e for e in expected if not any(_pattern(e).search(line) for line in out)]


BLOCKS = readme_blocks(README.read_text())
_STATE: dict[str, str] = {}


def test_the_parser_finds_blocks_and_their_markers():
    text = ("x\n<!-- readme-test: skip: needs a robot -->\n```bash\nrobot go\n```\n```\nnot run\n```\n"
            "<!-- readme-test: needs: rerun -->\n```python\nprint(1)\n```\n")
    assert readme_blocks(text) == [Block(3, "bash", "robot go\n", "needs a robot"),
                                   Block(10, "python", "print(1)\n", None, "rerun")]
    assert len(BLOCKS) >= 10 and all(b.lang in ("bash", "python") for b in BLOCKS)


def test_expect_markers_stack_and_a_claim_not_shown_fails(tmp_path):
    text = ("<!-- readme-test: needs: rosbags -->\n<!-- readme-test: expect: \\b11 places -->\n"
            "<!-- readme-test: expect-file: out/poses.tum: ^# t: the scan's index -->\n```bash\nrun\n```\n")
    (block,) = readme_blocks(text)
    assert block.needs == "rosbags" and block.skip is None
    assert block.patterns == (r"\b11 places",) and block.expect_files == (("out/poses.tum", "^# t: the scan's index"),)
    assert unmet_expectations(block, "built 11 places\n", tmp_path) == ["out/poses.tum: not written"]
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "poses.tum").write_text("# t: the scan's time\n0 1 2 3 0 0 0 1\n")
    assert unmet_expectations(block, "built 111 places\n", tmp_path) == [
        r"output lacks /\b11 places/", "out/poses.tum lacks /^# t: the scan's index/"]
    (tmp_path / "out" / "poses.tum").write_text("# x\n# t: the scan's index in the run\n")
    assert unmet_expectations(block, "map: 11 places, 1 session\n", tmp_path) == []


@pytest.mark.parametrize("text", ["<!-- readme-test: expect: 3 places -->\n\n```bash\nrun\n```\n",
                                  "text\n<!-- readme-test: expect: 3 places -->\n",
                                  "<!-- readme-test: expect: 3 places -->\n```\nnot run\n```\n",
                                  "<!-- readme-test: expects: 3 places -->\n```bash\nrun\n```\n",
                                  "<!-- readme-test: output -->\n```bash\nrun\n```\n",
                                  "```bash\nrun\n```\n<!-- readme-test: expect: 3 places -->\n```text\n3 places\n```\n"])
def test_a_marker_that_checks_nothing_is_refused(text):
    with pytest.raises(ValueError, match="readme-test marker"):
        readme_blocks(text)


COUNT_CLAIM = re.compile(r"#[^\n]*?(?<![\w.-])(\d+) (?:[\w-]+ )?(frames|keyframes|places|scans|rings|poses)\b")
"""A count in a block's comment: "11 frames", "3 places", "32 rings" (not the 64 of "OS1-64 keyframes")."""


def test_every_count_a_block_claims_is_checked():
    """A block whose comments claim a count ("KITTI 00's 11 frames", "3 places") has an expect marker holding
    that number (issue 26): the README's figures are asserted, not only its exit codes."""
    run = [b for b in BLOCKS if not b.skip]
    claimed = [(b, m.group(1)) for b in run for m in COUNT_CLAIM.finditer(b.text)]
    assert len(claimed) >= 5, claimed
    unchecked = [f"README.md:{b.line}: {n}" for b, n in claimed
                 if not any(n in p for p in b.patterns + b.expect + tuple(p for _, p in b.expect_files))]
    assert not unchecked, f"counts claimed in a block's comments but not in its expect markers: {unchecked}"


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("readme")
    work = base / "repo"
    work.mkdir()
    for name in LINKED:
        if (ROOT / name).exists():
            (work / name).symlink_to(ROOT / name)
    data = shared_data_dir()
    if data.is_dir():
        (base / "shared").mkdir()
        (base / "shared" / "data").symlink_to(data)
    return work


@pytest.mark.parametrize("block", BLOCKS, ids=[f"README.md:{b.line}" for b in BLOCKS])
def test_readme_block_runs_as_written(block: Block, workdir: Path):
    if block.skip:
        pytest.skip(f"README.md:{block.line}: marked in the README: {block.skip}")
    if block.needs and importlib.util.find_spec(block.needs) is None:
        pytest.skip(f"README.md:{block.line}: needs the Python package {block.needs!r}, not installed here")
    if "skipped_from" in _STATE:
        pytest.skip(f"README.md:{block.line}: follows README.md:{_STATE['skipped_from']}, which needs ../shared/data")
    if "../shared/data" in block.text and not (workdir.parent / "shared" / "data").is_dir():
        _STATE["skipped_from"] = str(block.line)
        pytest.skip(f"README.md:{block.line}: needs the real data at {shared_data_dir()} (set OREOS_SHARED_DATA)")
    bindir = ROOT / ".venv" / "bin"
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}", "COLUMNS": "120"}
    env.pop("OREOS_SHARED_DATA", None)  # the block finds ../shared/data as a reader's shell does
    cmd = ["bash", "-e", "-o", "pipefail", "-c", block.text] if block.lang == "bash" else [sys.executable, "-c", block.text]
    res = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)
    shown = f"{block.text}\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}"
    assert res.returncode == 0, f"README.md:{block.line} ({block.lang}) exited {res.returncode}:\n{shown}"
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    missing = missing_lines(block.expect, res.stdout + "\n" + res.stderr)
    assert not missing, (f"README.md:{block.line}: the README shows lines this block did not print:\n"
                         + "\n".join(missing) + f"\n{shown}")
    unmet = unmet_expectations(block, res.stdout + "\n" + res.stderr, workdir)
    assert not unmet, f"README.md:{block.line} does not show what the README claims: {'; '.join(unmet)}\n{shown}"


def test_output_blocks_are_the_figures_of_the_block_before_them():
    text = ("```bash\noreos localize m s\n```\n\n<!-- readme-test: output -->\n```text\n"
            "│ a.bin │  0.19 │ yes │ ... │\n11 scans: 11 localized; median latency ... ms\n```\n"
            "```text\nnot an output block\n```\n")
    (block,) = readme_blocks(text)
    assert block.expect == ("│ a.bin │  0.19 │ yes │ ... │", "11 scans: 11 localized; median latency ... ms")
    printed = "│ a.bin      │   0.19 │ yes   │ 117.4 │\n11 scans: 11 localized; median latency 98.2 ms\n"
    assert missing_lines(block.expect, printed) == []  # any spacing, any timing
    changed = printed.replace("0.19", "0.21")
    assert missing_lines(block.expect, changed) == ["│ a.bin │  0.19 │ yes │ ... │"]  # a changed figure fails
    assert missing_lines(("max 0.19",), "       max\t0.191025\n") == ["max 0.19"]  # a number is whole
    assert missing_lines(("x 0.19 m",), "x 10.19 m\n") == ["x 0.19 m"]
    assert missing_lines(("max  0.191025",), "       max\t0.191025\n") == []  # tabs are whitespace
    assert missing_lines(("max  0.191025",), "       max\t0.191026\n") == ["max  0.191025"]
    shown = [b for b in BLOCKS if b.expect]
    assert len(shown) >= 3 and all(b.lang == "bash" for b in shown)  # the README's --gt, --rotate and evo blocks
