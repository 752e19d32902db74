"""Reading what users hand oreos (JSON files, schema checks) into one-line :class:`~oreos.errors.OreosError`.

:func:`parse_json` turns every way a JSON text can be bad (not UTF-8, not
JSON, nested thousands deep, an integer of thousands of digits, too big) into
the caller's error class with the file's name; :func:`validation_message`
makes a pydantic ``ValidationError`` one line naming the fields.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ValidationError

from oreos.errors import OreosError

MAX_JSON_BYTES = 64 << 20
"""Larger JSON files oreos reads (manifests, sidecars, checkpoints) are refused unread."""
SHA256_PATTERN = r"^[0-9a-f]{64}$"
_BARE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex), read in blocks of 1 MiB (bounded memory whatever its size)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _sha256(value: str) -> str:
    if not re.fullmatch(SHA256_PATTERN, value):
        raise ValueError(f"must be a SHA-256 of 64 lowercase hex digits, got {value[:70]!r}")
    return value


def _bare_name(value: str) -> str:
    if len(value) > 255 or not _BARE_NAME.fullmatch(value):
        raise ValueError(f"must be a bare file name inside its folder, got {value[:70]!r}")
    return value


Sha256 = Annotated[str, AfterValidator(_sha256)]
"""A SHA-256 as 64 lowercase hex digits."""
FileName = Annotated[str, AfterValidator(_bare_name)]
"""A bare file name: no folder part, no ``..``, not hidden, so it stays inside its folder."""


def is_sha256(value: Any) -> bool:
    return isinstance(value, str) and re.fullmatch(SHA256_PATTERN, value) is not None


def parse_json(data: bytes, source: Path | str, error: type[OreosError]) -> Any:
    """The JSON value of ``data`` (the bytes of ``source``), or ``error`` saying what is wrong."""
    if len(data) > MAX_JSON_BYTES:
        raise error(f"{source}: {len(data)} bytes, too large for an oreos JSON file (at most {MAX_JSON_BYTES})")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise error(f"{source}: not a text file (not UTF-8)") from None
    except RecursionError:
        raise error(f"{source}: JSON nested too deep") from None
    except ValueError as exc:  # JSONDecodeError, or an integer of more than 4300 digits
        raise error(f"{source}: not valid JSON ({_one_line(str(exc))})") from None


def read_json(path: Path, error: type[OreosError]) -> Any:
    """:func:`parse_json` of a file, refusing a too large or unreadable one with ``error``."""
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise error(f"{path}: {size} bytes, too large for an oreos JSON file (at most {MAX_JSON_BYTES})")
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    return parse_json(data, path, error)


def validate(schema: type[BaseModel], data: Any, error: type[OreosError], prefix: str) -> None:
    """Check ``data`` against the pydantic ``schema``; ``error("PREFIX: field: what is wrong")`` if it fails."""
    try:
        schema.model_validate(data)
    except ValidationError as exc:
        raise error(f"{prefix}: {validation_message(exc)}") from None


def shown(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (a 5,000-digit number stays one short line)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validation_message(exc: ValidationError, limit: int = 3) -> str:
    """The first ``limit`` errors of a pydantic validation as ``field.path: message; ...``."""
    parts = []
    for e in exc.errors()[:limit]:
        loc = ".".join(str(x) for x in e["loc"])
        if len(loc) > 80:
            loc = loc[:77] + "..."
        msg = re.sub(r" or instance of \w+$", "", e["msg"].removeprefix("Value error, "))
        parts.append(f"{loc}: {_one_line(msg)}" if loc else _one_line(msg))
    more = exc.error_count() - limit
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
