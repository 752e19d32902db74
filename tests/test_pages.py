"""Generated sections of documentation pages: only the text between the markers changes."""

from __future__ import annotations

import pytest

from oreos.errors import ConfigError
from oreos.evaluation.pages import write_between_markers


def test_only_the_section_between_the_markers_is_replaced(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("intro\n<!-- a -->\nold\n<!-- b -->\nprose after\n")
    write_between_markers(page, "<!-- a -->", "<!-- b -->", "new 1\nnew 2")
    assert page.read_text() == "intro\n<!-- a -->\nnew 1\nnew 2\n<!-- b -->\nprose after\n"
    write_between_markers(page, "<!-- a -->", "<!-- b -->", "new 1\nnew 2")  # the same text: the same page
    assert page.read_text() == "intro\n<!-- a -->\nnew 1\nnew 2\n<!-- b -->\nprose after\n"


def test_a_missing_page_is_made_and_a_page_without_markers_refused(tmp_path):
    write_between_markers(tmp_path / "new.md", "<!-- a -->", "<!-- b -->", "x")
    assert (tmp_path / "new.md").read_text() == "<!-- a -->\nx\n<!-- b -->\n"
    (tmp_path / "other.md").write_text("no markers here\n")
    with pytest.raises(ConfigError, match="no <!-- a --> ... <!-- b --> markers"):
        write_between_markers(tmp_path / "other.md", "<!-- a -->", "<!-- b -->", "x")
    assert (tmp_path / "other.md").read_text() == "no markers here\n"
