"""Atomic writes: a crash mid-write leaves the old file or folder (or none), never half of one.

Files are written to a temp sibling, fsynced and renamed over the target.
Folders are built in a temp sibling, every file and folder in it is fsynced,
and it is swapped in with Linux ``renameat2(RENAME_EXCHANGE)``: the path
holds the old folder until the instant it holds the new one, so a reader (or
a kill at any moment) never finds it absent. Where the filesystem cannot
exchange (not Linux, NFS, old kernels) two renames are used and a kill
between them leaves the old folder in ``.NAME.oreos-old-PID-*``, which
:func:`oreos.storage.outputs.clean_stale` puts back on the next run.

Everything is created with the user's umask (mode 0666 / 0777 before the
umask), not the 0600 / 0700 of :mod:`tempfile`.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import logging
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from oreos.errors import OutputError

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
"""Version stamped into every file oreos writes."""

TEMP_TAG = "oreos-tmp"
"""Temp folders are named ``.NAME.oreos-tmp-PID-TOKEN`` beside the output ``NAME``."""
OLD_TAG = "oreos-old"
"""The old folder during a two-rename replacement: ``.NAME.oreos-old-PID-TOKEN``."""

_DEFERRED: set[str] = set()
"""Temp folders being built: files in them are fsynced once, by :func:`fsync_tree` before the swap."""
_RECORDERS: dict[str, Callable[[Path], None]] = {}
"""Folders whose atomic writes are reported before they happen (:func:`recording`), by resolved path."""
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_NO_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV}


def sibling_name(path: Path, tag: str) -> Path:
    """A fresh hidden sibling of ``path`` tagged with this process id: ``.NAME.TAG-PID-TOKEN``."""
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}-{secrets.token_hex(4)}")


def fsync_dir(path: str | Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: str | Path) -> None:
    """fsync every file and folder under ``root`` (bottom-up), ``root`` included."""
    for folder, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            p = os.path.join(folder, name)
            if os.path.islink(p):
                continue
            fd = os.open(p, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(folder)


def _deferred(path: Path) -> bool:
    text = str(path)
    return any(text.startswith(root + os.sep) for root in _DEFERRED)


@contextlib.contextmanager
def recording(root: str | Path, record: Callable[[Path], None]) -> Iterator[None]:
    """Call ``record(path)`` (resolved) before each atomic write of a file under ``root`` starts.

    An output written in place (a training run) lists what it writes this
    way, the list first: a kill at any moment never leaves a file it does not name.
    """
    key = os.path.realpath(root)
    _RECORDERS[key] = record
    try:
        yield
    finally:
        _RECORDERS.pop(key, None)


def _record(path: Path) -> None:
    full = os.path.realpath(path)
    for root, record in list(_RECORDERS.items()):
        if full.startswith(root + os.sep):
            record(Path(full))


_REASONS = {
    errno.EROFS: "the filesystem is read-only",
    errno.EBUSY: "it is in use, a mount point maybe, and cannot be replaced",
    errno.EISDIR: "it is a folder; give a file name",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is exceeded",
}


def write_failure(path: str | Path, exc: OSError, what: str = "write it") -> OutputError:
    """The :class:`OutputError` of an ``OSError`` while writing the output ``path``: one line naming it and
    the reason in words (a read-only filesystem, a mount point, a folder, permissions, a full disk)."""
    reason = _REASONS.get(exc.errno or 0) or exc.strerror or type(exc).__name__
    return OutputError(f"{path}: cannot {what} ({reason})")


def check_writable(folder: str | Path, what: str) -> None:
    """Create and remove a temp file in ``folder``: where nothing can be written (a read-only filesystem,
    no permission) an :class:`OutputError` naming ``what`` now, before the work whose result would be lost."""
    probe = Path(folder) / f".oreos-probe-{os.getpid()}-{secrets.token_hex(4)}.tmp"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        os.unlink(probe)
    except OSError as exc:
        raise write_failure(what, exc) from None


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temp file in the same folder, fsync and a rename; an OSError
    (a read-only filesystem, ``path`` a folder or a mount point) is an :class:`OutputError` naming ``path``,
    and ``path`` keeps what it held."""
    path = Path(path)
    if _RECORDERS:
        _record(path)
    try:
        _write_bytes(path, data)
    except OSError as exc:
        raise write_failure(path, exc) from None


def _write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    sync = not _deferred(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            if sync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
        if sync:
            fsync_dir(path.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_save_npy(path: str | Path, array: Any) -> None:
    """``np.save`` through a temp file and rename."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def exchange(a: str | Path, b: str | Path) -> bool:
    """Swap the paths ``a`` and ``b`` in one atomic step; False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in _NO_EXCHANGE:
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


def swap_in(tmp: Path, path: Path) -> Path | None:
    """Put the finished folder ``tmp`` at ``path``; returns where the old folder there now is (None: none was)."""
    if not os.path.lexists(path):
        os.rename(tmp, path)
        return None
    if exchange(tmp, path):
        return tmp  # tmp now holds the old folder
    log.warning("%s: this filesystem cannot swap folders atomically; replacing with two renames", path)
    old = sibling_name(path, OLD_TAG)
    os.rename(path, old)
    os.rename(tmp, path)
    return old


def make_temp_dir(path: Path) -> Path:
    """A fresh, empty temp sibling folder of ``path`` (umask permissions)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = sibling_name(path, TEMP_TAG)
        try:
            os.mkdir(tmp)  # mode 0777 before the umask
            return tmp
        except FileExistsError:
            continue


@contextlib.contextmanager
def atomic_directory(path: str | Path, discard: Callable[[Path], None] | None = None) -> Iterator[Path]:
    """Build a folder in a temp sibling and swap it into place at the end.

    Yields the temp folder to write into. On success every file and folder is
    fsynced and an existing ``path`` is replaced in one atomic exchange, then
    ``discard(old)`` disposes of the old folder (default: removed whole); on
    an exception the temp folder is removed and ``path`` is left as it was.
    Use :func:`oreos.storage.outputs.output_dir` for a user's ``--out``: it also
    refuses folders oreos did not make, locks out a second writer, and removes
    of the old folder only the files oreos wrote. An OSError of the temp folder
    or the swap (a read-only filesystem, ``path`` a mount point) is an
    :class:`OutputError` naming ``path``.
    """
    path = Path(path)
    try:
        tmp = make_temp_dir(path)
    except OSError as exc:
        raise write_failure(path, exc, "write it (a temp folder beside it)") from None
    _DEFERRED.add(str(tmp))
    try:
        yield tmp
        try:
            fsync_tree(tmp)
            old = swap_in(tmp, path)
        except OSError as exc:  # what the caller wrote into tmp failing is the caller's; this is the swap's
            raise write_failure(path, exc, "put the new folder in its place") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # before the swap: tmp is the new folder
        raise
    finally:
        _DEFERRED.discard(str(tmp))
    fsync_dir(path.parent)
    if old is not None:
        (discard or _remove_tree)(old)


def is_within(child: Path, parent: Path) -> bool:
    """Whether resolved path ``child`` is ``parent`` or lies inside it."""
    return child == parent or parent in child.parents
