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
SKIP = re.compile(r"<!--\s*readme-test:\s*skip:\s*(.+?)\s*-->")
NEEDS = re.compile(r"<!--\s*readme-test:\s*needs:\s*([\w.]+)\s*-->")
OUTPUT = re.compile(r"<!--\s*readme-test:\s*output\s*-->")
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


def readme_blocks(text: str) -> list[Block]:
    """The fenced ``bash`` and ``python`` blocks, with the skip reason of a marker on the line before the fence."""
    lines = text.splitlines()
    blocks: list[Block] = []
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
        before = lines[start - 1] if start > 0 else ""
        marker, needs = SKIP.search(before), NEEDS.search(before)
        if lang in ("bash", "python"):
            blocks.append(Block(start + 1, lang, "\n".join(lines[start + 1 : j]) + "\n",
                                marker.group(1) if marker else None, needs.group(1) if needs else None))
        elif OUTPUT.search(before) and blocks:
            shown = tuple(ln for ln in lines[start + 1 : j] if ln.strip())
            blocks[-1] = replace(blocks[-1], expect=blocks[-1].expect + shown)
        i = j + 1
    return blocks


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
    assert res.returncode == 0, (f"README.md:{block.line} ({block.lang}) exited {res.returncode}:\n{block.text}\n"
                                 f"--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}")
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    missing = missing_lines(block.expect, res.stdout + "\n" + res.stderr)
    assert not missing, (f"README.md:{block.line}: the README shows lines this block did not print:\n"
                         + "\n".join(missing) + f"\n--- stdout\n{res.stdout[-3000:]}\n--- stderr\n{res.stderr[-3000:]}")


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
