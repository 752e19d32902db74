"""Write ``docs/result.schema.json``, the JSON Schema of a localization result line, from its pydantic model.

    python scripts/result_schema.py            # (re)write docs/result.schema.json
    python scripts/result_schema.py --check    # exit 1 if the committed file is not what the model gives

The model is :class:`oreos.localization.result_line.ResultLine`: the one description of the JSON of
``oreos localize --json`` and of ``POST /localize`` (``tests/test_result_schema.py`` runs the check).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCHEMA_FILE = ROOT / "docs" / "result.schema.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 if the file is out of date")
    args = parser.parse_args(argv)
    from oreos.localization.result_line import result_schema_text

    text = result_schema_text()
    if args.check:
        if not SCHEMA_FILE.is_file() or SCHEMA_FILE.read_text() != text:
            print(f"{SCHEMA_FILE.relative_to(ROOT)} is out of date: run python scripts/result_schema.py", file=sys.stderr)
            return 1
        return 0
    SCHEMA_FILE.write_text(text)
    print(f"wrote {SCHEMA_FILE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
