"""The place map on disk: arrays opened without reading them, read a few rows at a time, checked cheaply.

A map folder holds one ``.npy`` file an array (see :mod:`oreos.map.place_map`). At
load nothing is read but the manifest and each file's ``.npy`` header: the
header must declare the shape and dtype the manifest lists and the file must
be exactly as long as that (a cheap check, microseconds, instead of hashing
gigabytes). Then:

- ``v`` and the small per-place arrays (poses, frame ids, sessions: 136
  bytes a place) are memory-mapped (from the file opened at load): exact
  search reads ``v`` all anyway, and the kernel's page cache holds it, not
  the process's heap;
- the bulk, ``w`` and the clouds, is a :class:`Rows`: rows read on demand
  with ``os.pread`` (the orientation descriptors of the re-ranked
  candidates, the clouds of the few verified ones), so a query costs a few
  hundred kilobytes of reads and none of it stays mapped into the process.

Every file is opened once, by name, and only used through that handle (read,
mapped, its index handed to faiss as ``/proc/self/fd/N``), and a load is
done again when the folder was swapped for a new version meanwhile
(:func:`one_version`): a map loaded while ``oreos map add`` rewrites it is the
old version or the new one, never a mix of both.

A file truncated or replaced after the load is caught at its first use: every
read checks the file's size (``fstat``, about a microsecond) and a short read
is refused, so a damaged map is a :class:`~oreos.errors.MapError`, never a
``SIGBUS`` or a pose made of garbage. The full SHA-256 of every file is
computed when the map is written (:class:`NpyWriter` hashes while it writes)
and checked by :func:`verify_folder` (``oreos map verify``).
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from oreos.errors import MapError, OreosError

T = TypeVar("T")

CHUNK_BYTES = 64 << 20
"""Arrays are copied and hashed in chunks of this size (bounded memory whatever the map's size)."""


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def npy_header(path: Path, fd: int | None = None) -> tuple[tuple[int, ...], np.dtype, int]:
    """``(shape, dtype, data offset)`` of a C-order ``.npy`` file (read through ``fd`` where given: the
    file opened, not whatever the path holds by now); its size must be exactly that."""
    from oreos.io.readers import read_npy_header

    try:
        with (os.fdopen(os.dup(fd), "rb") if fd is not None else open(path, "rb")) as fh:
            fh.seek(0)
            shape, fortran, dtype = read_npy_header(fh, path, MapError)
            offset = fh.tell()
            size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise MapError(f"{path}: cannot read the array ({exc.strerror or exc})") from None
    if fortran:
        raise MapError(f"{path}: not an array oreos writes (Fortran order)")
    declared = math.prod(shape) * dtype.itemsize
    if offset + declared != size:
        raise MapError(f"{path}: its header declares a {' x '.join(map(str, shape))} {dtype} array "
                       f"({_mib(declared)}) but the file holds {_mib(size - offset)} of data: truncated or corrupt; "
                       "rebuild the map")
    return tuple(int(s) for s in shape), dtype, offset


def _mib(n: int) -> str:
    from oreos.io.readers import _size

    return _size(n)


def open_entry(folder: Path, entry: dict[str, Any]) -> Rows:
    """One array of a map folder after the cheap check (header vs manifest, size vs header). The file is
    opened once: its header, its size and every later read or mapping are of that one file."""
    path = folder / entry["file"]
    if not path.is_file():
        raise MapError(f"{path}: missing from the map folder {folder}")
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        raise MapError(f"{path}: cannot read the array ({exc.strerror or exc})") from None
    try:
        shape, dtype, offset = npy_header(path, fd)
        if list(shape) != list(entry["shape"]) or str(dtype) != entry["dtype"]:
            raise MapError(f"{path}: shape {shape} {dtype}, manifest says {tuple(entry['shape'])} {entry['dtype']}")
        return Rows(path, shape, dtype, offset, fd=fd)
    except BaseException:
        os.close(fd)
        raise


def mapped(rows: Rows) -> np.ndarray:
    """The array of ``rows`` memory-mapped read-only from the file ``rows`` opened (never mapped again by
    path, where a rewrite of the map may have put another version); call ``rows.check()`` before each use."""
    if math.prod(rows.shape) == 0:
        return np.zeros(rows.shape, rows.dtype)
    rows.check()
    assert rows.fd is not None
    with os.fdopen(os.dup(rows.fd), "rb") as fh:  # the mapping keeps its own handle
        return np.memmap(fh, dtype=rows.dtype, mode="r", offset=rows.offset, shape=rows.shape)


def fd_path(guard: FileGuard) -> str:
    """A path that opens the very file ``guard`` opened (``/proc/self/fd/N`` on Linux; else its path), for
    a library that opens files by name (faiss)."""
    if guard.fd is not None and os.path.isdir("/proc/self/fd"):
        return f"/proc/self/fd/{guard.fd}"
    return str(guard.path)


LOAD_TRIES = 20
"""How often :func:`one_version` loads a map again that was rewritten while it was being loaded."""


def one_version(path: Path, load: Callable[[], T]) -> T:
    """``load()`` of the map folder ``path`` with every file of one version of it.

    ``oreos map add`` / ``map remove`` / ``map index`` and a save over a map build the new version in a
    new folder and swap it in (:func:`oreos.storage.atomic.atomic_directory`); the old folder is then
    removed, and never comes back. So the folder is held open (its inode cannot be reused) and, if
    ``path`` names another folder after ``load()`` than before it, a swap happened while the files
    were being opened one by one, and the load (or its error, a mix of two versions) is thrown away
    and done again, up to :data:`LOAD_TRIES` times.
    """
    for _ in range(LOAD_TRIES):
        try:
            dir_fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
        except OSError:
            return load()  # no folder there (or not one): the load says so
        try:
            try:
                result = load()
            except OreosError:
                if _same_folder(path, dir_fd):
                    raise
                continue
            if _same_folder(path, dir_fd):
                return result
        finally:
            os.close(dir_fd)
    raise MapError(f"{path}: rewritten {LOAD_TRIES} times while it was being loaded; load it again when "
                   "`oreos map add` / `map remove` are done")


def _same_folder(path: Path, dir_fd: int) -> bool:
    try:
        now, then = os.stat(path), os.fstat(dir_fd)
    except OSError:
        return False
    return (now.st_dev, now.st_ino) == (then.st_dev, then.st_ino)


class FileGuard:
    """The size and modification time of a file at load; :meth:`check` refuses it once they changed."""

    def __init__(self, path: Path, fd: int | None = None) -> None:
        self.path = Path(path)
        self.fd: int | None = os.open(self.path, os.O_RDONLY) if fd is None else fd
        st = os.fstat(self.fd)
        self.file_bytes, self._mtime_ns = st.st_size, st.st_mtime_ns

    def check(self) -> None:
        if self.fd is None:
            raise MapError(f"{self.path}: the map was closed")
        st = os.fstat(self.fd)
        if st.st_size != self.file_bytes or st.st_mtime_ns != self._mtime_ns:
            raise MapError(f"{self.path}: changed since the map was loaded ({st.st_size} bytes, expected "
                           f"{self.file_bytes}): truncated or rewritten; check it with `oreos map verify` or rebuild the map")

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass


class Rows(FileGuard):
    """Rows of one ``.npy`` array read on demand with ``os.pread``; never mapped, never read whole
    unless asked (``np.asarray(rows)``). Indexing gives numpy arrays: ``rows[i]``, ``rows[a:b]``,
    ``rows[index_array]``."""

    def __init__(self, path: Path, shape: tuple[int, ...], dtype: np.dtype, offset: int, fd: int | None = None) -> None:
        self.path = Path(path)
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)
        self.offset = int(offset)
        self.row_bytes = int(math.prod(self.shape[1:]) * self.dtype.itemsize)
        super().__init__(path, fd)
        if self.file_bytes != self.offset + self.shape[0] * self.row_bytes:
            raise MapError(f"{self.path}: {self.file_bytes} bytes, its header needs {self.offset + self.nbytes}; "
                           "truncated or corrupt; rebuild the map")

    # ------------------------------------------------------------ numpy-like
    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def nbytes(self) -> int:
        return self.shape[0] * self.row_bytes

    def __len__(self) -> int:
        return self.shape[0]

    def __repr__(self) -> str:
        return f"Rows({self.path.name}, shape={self.shape}, dtype={self.dtype})"

    def __getattr__(self, name: str) -> Any:
        """Any other ndarray attribute (``tolist``, ``min``, ``astype``...) on the whole array, read in full."""
        if name.startswith("_") or name in ("fd", "path", "shape", "dtype", "offset", "row_bytes", "file_bytes"):
            raise AttributeError(name)
        return getattr(self.read(0, len(self)), name)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        arr = self.read(0, len(self))
        return arr if dtype is None else arr.astype(dtype)

    def __getitem__(self, key: Any) -> np.ndarray:
        if isinstance(key, tuple):  # rows first, then the rest of the key on what was read
            rows = self[key[0]]
            rest = key[1:]
            return rows[rest] if isinstance(key[0], (int, np.integer)) else rows[(slice(None), *rest)]
        if isinstance(key, (int, np.integer)):
            i = int(key) + (len(self) if int(key) < 0 else 0)
            if not 0 <= i < len(self):
                raise IndexError(f"row {int(key)} of {len(self)}")
            return self.read(i, i + 1)[0]
        if isinstance(key, slice):
            a, b, step = key.indices(len(self))
            out = self.read(a, max(a, b))
            return out if step == 1 else out[::step]
        return self.take(np.asarray(key))

    # ------------------------------------------------------------ reading
    def read(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` (contiguous) as a new array."""
        self.check()
        n = max(0, stop - start)
        want = n * self.row_bytes
        buf = bytearray(want)
        view, got = memoryview(buf), 0
        assert self.fd is not None
        while got < want:
            k = os.preadv(self.fd, [view[got:]], self.offset + start * self.row_bytes + got)
            if k <= 0:
                raise MapError(f"{self.path}: ends before row {start + got // max(self.row_bytes, 1)} of "
                               f"{len(self)}: truncated after the map was loaded; rebuild the map")
            got += k
        return np.frombuffer(buf, dtype=self.dtype).reshape((n, *self.shape[1:]))

    def take(self, index: np.ndarray) -> np.ndarray:
        """Rows at ``index`` (any order, repeats allowed), read in runs of consecutive rows."""
        index = index.astype(np.int64).ravel()
        if len(index) == 0:
            return np.zeros((0, *self.shape[1:]), self.dtype)
        if index.min() < 0 or index.max() >= len(self):
            raise IndexError(f"row index out of range for {len(self)} rows of {self.path.name}")
        uniq, inverse = np.unique(index, return_inverse=True)
        breaks = np.flatnonzero(np.diff(uniq) != 1) + 1
        parts = [self.read(int(run[0]), int(run[-1]) + 1) for run in np.split(uniq, breaks)]
        return np.concatenate(parts)[inverse]

    def chunks(self, rows_per_chunk: int | None = None) -> Iterator[np.ndarray]:
        step = rows_per_chunk or max(1, CHUNK_BYTES // max(self.row_bytes, 1))
        for a in range(0, len(self), step):
            yield self.read(a, min(len(self), a + step))


def chunks_of(arr: Any, rows_per_chunk: int | None = None) -> Iterator[np.ndarray]:
    """An array (in memory, memory-mapped or :class:`Rows`) in chunks of rows of at most :data:`CHUNK_BYTES`."""
    if isinstance(arr, Rows):
        yield from arr.chunks(rows_per_chunk)
        return
    arr = np.asarray(arr) if not isinstance(arr, np.ndarray) else arr
    row = max(1, int(math.prod(arr.shape[1:]) * arr.dtype.itemsize))
    step = rows_per_chunk or max(1, CHUNK_BYTES // row)
    for a in range(0, len(arr), step):
        yield np.ascontiguousarray(arr[a:a + step])


class NpyWriter:
    """Write a C-order ``.npy`` file chunk by chunk, hashing while writing (the manifest's SHA-256)."""

    def __init__(self, path: Path, dtype: Any, shape: tuple[int, ...]) -> None:
        self.path, self.dtype, self.shape = Path(path), np.dtype(dtype), tuple(int(s) for s in shape)
        self.rows_written = 0
        self._fh = open(self.path, "wb")
        self._hash = hashlib.sha256()
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        import io

        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, header) if _fits_v1(header) else \
            np.lib.format.write_array_header_2_0(buf, header)
        self._write(buf.getvalue())

    def _write(self, data: bytes | memoryview) -> None:
        self._fh.write(data)
        self._hash.update(data)

    def write(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        if rows.shape[1:] != self.shape[1:]:
            raise MapError(f"{self.path}: rows of shape {rows.shape[1:]}, the array's are {self.shape[1:]}")
        self._write(memoryview(rows).cast("B"))
        self.rows_written += len(rows)

    def close(self) -> dict[str, Any]:
        """Finish the file; returns its manifest entry (file, sha256, shape, dtype)."""
        self._fh.close()
        if self.rows_written != self.shape[0]:
            raise MapError(f"{self.path}: {self.rows_written} rows written, {self.shape[0]} declared")
        return {"file": self.path.name, "sha256": self._hash.hexdigest(), "shape": list(self.shape),
                "dtype": str(self.dtype)}


def _fits_v1(header: dict[str, Any]) -> bool:
    return len(repr(header)) < 65000


def write_array(path: Path, parts: Iterable[Any], dtype: Any, shape: tuple[int, ...]) -> dict[str, Any]:
    """Write the concatenation of ``parts`` (arrays, memory-mapped arrays or :class:`Rows`) as one ``.npy``."""
    writer = NpyWriter(path, dtype, shape)
    try:
        for part in parts:
            for chunk in chunks_of(part):
                writer.write(chunk)
    finally:
        if not writer._fh.closed and writer.rows_written != writer.shape[0]:
            writer._fh.close()
    return writer.close()


def verify_folder(folder: Path, manifest: dict[str, Any]) -> list[str]:
    """Full SHA-256 of every file the manifest lists (arrays and index); the problems found, if any."""
    problems = []
    entries = list(manifest["arrays"].values())
    index = manifest.get("index") or {}
    if index.get("file"):
        entries.append({"file": index["file"], "sha256": index.get("sha256")})
    for entry in entries:
        path = folder / entry["file"]
        if not path.is_file():
            problems.append(f"{path}: missing")
            continue
        if sha256_file(path) != entry["sha256"]:
            problems.append(f"{path}: checksum mismatch, the file is corrupt or was modified")
    return problems
