"""Where a prepared target's memory comes from: glibc's mmap threshold around long-lived allocations."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

TARGET_BYTES_PER_POINT = 300
"""Memory of a prepared VGICP target per cloud point, measured: RSS growth while 1,000 places of a simulated
HDL-64E map (5,900 points each) went through a cache of 120 (226 MB for 199 MB counted at 264 B a point,
prepared inside :func:`long_lived_allocations`; without it RSS kept growing, to 389 MB)."""
_LIBC: list[object] = []
_M_MMAP_THRESHOLD = -3
_SMALL_MMAP_BYTES = 128 * 1024
_LARGE_MMAP_BYTES = 32 * 1024 * 1024  # glibc's own upper bound of its dynamic threshold (64-bit)


def _libc() -> object | None:
    if not _LIBC:
        try:
            import ctypes

            lib = ctypes.CDLL("libc.so.6")
            lib.mallopt  # noqa: B018 - glibc only
            _LIBC.append(lib)
        except (OSError, AttributeError):
            _LIBC.append(None)
    return _LIBC[0]


@contextlib.contextmanager
def long_lived_allocations() -> Iterator[None]:
    """Allocations of 128 KiB and more inside are served by ``mmap`` (glibc ``M_MMAP_THRESHOLD``), so that
    their memory goes back to the system when freed, whenever that is; outside, the threshold is 32 MiB.

    For prepared targets, which live in a cache and die in any order: with glibc's dynamic threshold
    their freed voxel maps fragmented the heap (a 200 MB cache grew RSS by 389 MB over 1,000 places; 226
    MB with small-mmap allocations). Only around them: with the threshold low everywhere the network's
    large, short-lived activations were mmapped too, and describing a scan slowed down (9-17 vs 19-22 ms,
    loaded machine). No-op where glibc is absent."""
    lib = _libc()
    if lib is None:
        yield
        return
    lib.mallopt(_M_MMAP_THRESHOLD, _SMALL_MMAP_BYTES)  # type: ignore[attr-defined]
    try:
        yield
    finally:
        lib.mallopt(_M_MMAP_THRESHOLD, _LARGE_MMAP_BYTES)  # type: ignore[attr-defined]
