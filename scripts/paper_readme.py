"""Write README.md's block of the paper's claims from docs/paper.json (what `make paper-small` wrote).

    python scripts/paper_readme.py          # rewrites the lines between the README's two markers

``tests/test_paper.py`` checks that the block equals what this writes.
"""

from __future__ import annotations

import json
from pathlib import Path

from oreos.evaluation.pages import write_between_markers
from oreos.evaluation.paper_page import README_BEGIN, README_END, readme_lines

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    result = json.loads((ROOT / "docs" / "paper.json").read_text(encoding="utf-8"))
    write_between_markers(ROOT / "README.md", README_BEGIN, README_END, "\n".join(readme_lines(result)))


if __name__ == "__main__":
    main()
