"""Generated sections of the documentation pages: the text between two marker lines, written whole."""

from __future__ import annotations

from pathlib import Path

from oreos.storage.atomic import atomic_write_text
from oreos.errors import ConfigError


def write_between_markers(page_path: str | Path, begin: str, end: str, text: str) -> None:
    """Replace what lies between the ``begin`` and ``end`` markers of a Markdown page with ``text``.

    A missing page is made of the markers; the rest of a page is left as it is. The page is
    replaced atomically (a reader never sees half of it).
    """
    path = Path(page_path)
    page = path.read_text(encoding="utf-8") if path.exists() else f"{begin}\n{end}\n"
    if begin not in page or end not in page:
        raise ConfigError(f"{path}: no {begin} ... {end} markers to write between")
    head, rest = page.split(begin, 1)
    atomic_write_text(path, head + begin + "\n" + text + "\n" + end + rest.split(end, 1)[1])
