"""Text files of numbers (poses, calibrations, times): their lines, or one error naming the file and the line.

Every text format oreos reads (KITTI ``poses/NN.txt``, ``calib.txt`` and
``times.txt``, a folder's ``poses.txt``, TUM files, NCLT ground truth) is
UTF-8 (ASCII being UTF-8); a file that is not, a Latin-1 "é" in a comment
say, is ``FILE: not UTF-8 text at line N``, never a ``UnicodeDecodeError``.
"""

from __future__ import annotations

from pathlib import Path

from oreos.errors import OreosError


def read_text_lines(path: Path, error: type[OreosError], what: str = "file") -> list[str]:
    """The lines of the UTF-8 text file ``path`` (a leading BOM dropped, ``\\r\\n`` endings too),
    numbered from 1 by position in the list. Not UTF-8 or unreadable: ``error`` naming the file
    (and the line)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise error(f"{path}: not UTF-8 text at line {line} (byte 0x{data[exc.start]:02x}); "
                    f"save the {what} as UTF-8") from None
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [line[:-1] if line.endswith("\r") else line for line in lines]
