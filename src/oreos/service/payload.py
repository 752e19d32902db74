"""A request's scan: its bytes and client-side file name, read by the same readers as ``oreos localize``.

The bytes are written to a private temporary folder (``/dev/shm`` where it
exists) under the file's own base name (``velodyne_sync/NAME.bin`` keeps its
folder, which picks the NCLT reader), read with :func:`oreos.io.readers.read_scan`
and deleted; every message names the client's file name, not the temporary
path, so a bad payload gets the one-line message the CLI prints for that file.
Any failure of the reader on the client's bytes is the client's (400,
:class:`~oreos.service.errors.UnreadableScan`), also one the reader did not
name (a ``ValueError`` of numpy for an ``.npy`` header claiming shape
``(-2, -2)``, an ``OverflowError`` for a PLY of ``10**20`` vertices); only
the scratch folder failing is the service's (500).
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from oreos.errors import OreosError
from oreos.service.errors import BadRequest, ServiceError, UnreadableScan

log = logging.getLogger(__name__)

SCRATCH_PREFIX = "oreos-serve-"
"""Scratch folders are ``oreos-serve-PID-XXXXXXXX`` (whose they are, and a stale one of a killed server tells its pid)."""
EXTENSIONS: tuple[str, ...] = (".bin", ".pcd", ".ply", ".npy")
NCLT_FOLDER = "velodyne_sync"
_MAX_NAME = 255
_BAD_NAME = re.compile(r"[\x00-\x1f\x7f]")


@dataclass(frozen=True)
class ScanPayload:
    """The scan of one request: its file name as the client gave it and its bytes."""

    filename: str
    data: bytes

    def __post_init__(self) -> None:
        safe_name(self.filename)  # a bad name is refused before the payload is queued


def safe_name(filename: str | None) -> PurePosixPath:
    """The relative path the payload is written to: its base name, under ``velodyne_sync/`` if it was in one.

    :class:`~oreos.service.errors.BadRequest` for a missing name, one with control
    characters, or an extension no reader knows (the message lists the supported ones).
    """
    if filename is None or not filename.strip():
        raise BadRequest("no file name: send the scan's name in an X-Filename header (or as the multipart file's "
                         f"filename); its extension picks the reader: {', '.join(EXTENSIONS)}")
    if _BAD_NAME.search(filename) or len(filename) > 4 * _MAX_NAME:
        raise BadRequest(f"file name {filename[:80]!r} holds control characters or is too long")
    parts = [p for p in re.split(r"[\\/]+", filename) if p not in ("", ".", "..")]
    if not parts:
        raise BadRequest(f"file name {filename!r} names no file")
    base = parts[-1][-_MAX_NAME:]
    if PurePosixPath(base).suffix.lower() not in EXTENSIONS:
        raise BadRequest(f"{filename}: unknown scan extension {PurePosixPath(base).suffix or '(none)'!r}; "
                         "supported: .bin (KITTI, or NCLT under velodyne_sync/), .pcd, .ply, .npy")
    nclt = base.lower().endswith(".bin") and NCLT_FOLDER in parts[:-1]
    return PurePosixPath(NCLT_FOLDER, base) if nclt else PurePosixPath(base)


def scratch_root() -> str | None:
    """Where payloads are written: ``/dev/shm`` (memory) when writable, else the system's temp folder."""
    shm = "/dev/shm"
    return shm if os.path.isdir(shm) and os.access(shm, os.W_OK) else None


class ScratchDir:
    """One worker's private temporary folder (removed by :meth:`close`)."""

    def __init__(self) -> None:
        self.path = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{os.getpid()}-", dir=scratch_root()))

    def read(self, payload: ScanPayload) -> np.ndarray:
        """The points of ``payload`` as :func:`~oreos.io.readers.read_scan` reads them from a file of its name.

        :class:`~oreos.service.errors.UnreadableScan` with the reader's message (naming
        ``payload.filename``) when the bytes are no scan.
        """
        path = self.write(payload)
        try:
            return read_written(path, payload.filename)
        finally:
            path.unlink(missing_ok=True)

    def write(self, payload: ScanPayload) -> Path:
        """Write the payload's bytes under its safe name in this folder (the caller removes the file)."""
        path = self.path / safe_name(payload.filename)
        try:
            path.parent.mkdir(exist_ok=True)
            path.write_bytes(payload.data)
        except OSError as exc:  # the scratch folder itself: not the client's fault
            raise ServiceError(f"cannot write the scan to {self.path}: {exc.strerror or exc}") from None
        return path

    def close(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def read_written(path: Path, filename: str) -> np.ndarray:
    """The points of a payload written by :meth:`ScratchDir.write` (also in another process: ``--processes``
    hands a worker the file, not the bytes); the reader's message names the client's ``filename``."""
    from oreos.io.readers import read_scan

    try:
        return read_scan(path, min_points=1)
    except OreosError as exc:
        raise UnreadableScan(str(exc).replace(str(path), filename)) from None
    except OSError as exc:
        raise ServiceError(f"cannot read the scan back from {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001 - the reader failed on the client's bytes: the client's error
        why = " ".join(f"{type(exc).__name__}: {exc}".replace(str(path), filename).split())[:300]
        log.warning("the reader failed on %s without naming the problem (%s)", filename, why)
        raise UnreadableScan(f"{filename}: not a readable {PurePosixPath(filename).suffix or 'scan'} file "
                             f"({why})") from None
