"""What the PCD and PLY readers share: header numbers, point records to ``x y z intensity``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from oreos.errors import ScanReadError

INTENSITY_NAMES = ("intensity", "reflectance", "i", "remission", "scalar_intensity")
"""Field names taken as the intensity channel, first match wins."""


def header_count(path: Path, kind: str, what: str, text: str, limit: int) -> int:
    """A non-negative whole number from a header, at most ``limit`` (the file's size in bytes: a point or a
    value of a point takes a byte at least), or a :class:`ScanReadError` naming it."""
    try:
        value = int(text)
    except ValueError:
        raise ScanReadError(f"{path}: {kind} header: {what} {text[:40]!r} is not a whole number") from None
    if value < 0:
        raise ScanReadError(f"{path}: {kind} header: {what} is negative ({value})")
    if value > limit:
        raise ScanReadError(f"{path}: {kind} header: {what} {_short(value)} is more than a file of {limit} bytes "
                            "can hold: a corrupt header")
    return value


def _short(value: int) -> str:
    """A huge number as ``1e+26`` (its 27 digits say nothing more)."""
    return str(value) if value < 10**12 else f"{float(value):.3g}"


def check_unique(path: Path, kind: str, names: list[str], ignore: tuple[str, ...] = ()) -> None:
    """Refuse a header that names a field twice (``ignore``: padding names that may repeat)."""
    seen: set[str] = set()
    for name in names:
        if name in seen and name not in ignore:
            raise ScanReadError(f"{path}: {kind} header names the field {name!r} twice")
        seen.add(name)


def check_body_size(path: Path, kind: str, n_points: int, record_bytes: int, available: int) -> None:
    """Refuse binary data shorter than the header's point count says (before reading it)."""
    need = n_points * record_bytes
    if available < need:
        raise ScanReadError(
            f"{path}: {kind} binary data is truncated ({available} bytes, {need} needed for {n_points} points)"
        )


def xyzi(path: Path, columns: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """``(N, 4)`` float32 from named columns: ``x y z`` required, intensity optional."""
    for axis in "xyz":
        if axis not in columns:
            raise ScanReadError(f"{path}: {kind} has no {axis!r} field (fields: {' '.join(columns)})")
    inten = next((columns[n] for n in INTENSITY_NAMES if n in columns), None)
    return points_xyzi(np.stack([columns["x"], columns["y"], columns["z"]], axis=1), inten)


def points_xyzi(xyz: np.ndarray, intensity: np.ndarray | None) -> np.ndarray:
    """``(N, 4)`` float32 from ``(N, 3)`` coordinates and an optional ``(N,)`` intensity (else 0)."""
    out = np.zeros((len(xyz), 4), dtype=np.float32)
    with np.errstate(over="ignore", invalid="ignore"):
        out[:, :3] = xyz
        if intensity is not None:
            out[:, 3] = intensity
    return out
