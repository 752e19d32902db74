"""Output folders that never lose a user's data.

Every command that writes a folder (``build-map``, ``map add|remove|merge|index``,
``simulate``, ``demo``, ``train``, ``evaluate``, ``benchmark``, ``localize --plot``)
goes through this module:

- oreos recognises its own outputs by a marker file, :data:`MARKER`, holding
  the kind, versions, command and the exact relative path of every file it
  wrote there (outputs of an older oreos, without the list or the marker, by
  the known layout of their kind, named exactly: :mod:`oreos.storage.layouts`).
  A path that holds anything else, a file or folder oreos did not write, is
  refused, naming it, with or without ``force``: ``force`` only lets one kind of
  oreos output replace another kind, never a user's files.
- Replacing an output removes exactly the paths oreos wrote (checked again
  just before the swap); anything else is never removed.
- The output is never the working directory or a folder above it, and never
  holds an input (``--out`` equal to the dataset, or above it, is refused).
- A lock file beside the output (``.NAME.oreos-lock``, ``fcntl.flock``)
  refuses a second concurrent writer, naming its PID.
- Temp folders of dead runs (their PID is gone), recognised by oreos' exact
  temp names, are removed on the next run.
- Folders appear whole or not at all (:func:`output_dir`, built on
  :func:`oreos.storage.atomic.atomic_directory`).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import secrets
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from oreos import __version__
from oreos.errors import OutputError
from oreos.storage.atomic import FORMAT_VERSION, atomic_directory, atomic_write_json, is_within, recording, write_failure
from oreos.storage.cleanup import clean_stale, remove_dead_leftovers, remove_owned  # clean_stale: part of this API
from oreos.storage.layouts import MARKER, Owned, known_layout, listed, listing, read_json, walk

log = logging.getLogger(__name__)

LOCK_TAG = "oreos-lock"
KEPT_TAG = "oreos-kept"
"""A replaced folder that still held something oreos did not write is kept as ``NAME.oreos-kept-TOKEN``."""


@dataclass(frozen=True)
class OutputKind:
    """One kind of output folder and how an output of an oreos without markers is recognised."""

    name: str
    what: str
    signature: str
    """A file that marks an output of an oreos without markers."""
    signature_key: tuple[str, object] | None = None
    """(key, value) the signature JSON must hold, if it is JSON."""


KINDS: dict[str, OutputKind] = {k.name: k for k in (
    OutputKind("map", "place map", "manifest.json", ("format", "oreos-place-map")),
    OutputKind("sim", "simulated root", "simulation.json", ("kind", "oreos-sim")),
    OutputKind("demo", "demo output", "demo_results.json"),
    OutputKind("train", "training run", "checkpoint.json", ("format", "oreos-checkpoint")),
    OutputKind("evaluate", "evaluation output", "results.json", ("format_version", FORMAT_VERSION)),
    OutputKind("benchmark", "benchmark output", "results.json", ("kind", "oreos-benchmark")),
    OutputKind("plots", "folder of localization pictures", MARKER, ("kind", "plots")),
)}


@dataclass(frozen=True)
class OutputState:
    """What a path holds, as far as oreos is concerned."""

    exists: bool
    kind: str | None
    """The kind of oreos output found there (None: none, or empty)."""
    foreign: str | None
    """The first file or folder (relative path) that oreos did not write, if any."""


def _kind_of(path: Path) -> OutputKind | None:
    mark = read_json(path / MARKER)
    if isinstance(mark, dict) and mark.get("kind") in KINDS:
        return KINDS[str(mark["kind"])]
    for kind in KINDS.values():
        sig = path / kind.signature
        if not sig.is_file():
            continue
        if kind.signature_key is not None:
            data = read_json(sig)
            if not isinstance(data, dict) or data.get(kind.signature_key[0]) != kind.signature_key[1]:
                continue
        return kind
    return None


def owned(path: Path, kind: str) -> Owned:
    """What oreos wrote in the output of ``kind`` at ``path``: its marker's list, else the kind's known layout."""
    mark = read_json(path / MARKER)
    if isinstance(mark, dict) and mark.get("kind") == kind and isinstance(mark.get("files"), list):
        return listed(mark["files"])
    return known_layout(kind, path)


def _first_foreign(path: Path, own: Owned | None) -> str | None:
    for rel, is_dir in walk(path):
        if own is None or not (own.owns_dir(rel) if is_dir else own.owns(rel)):
            return rel
    return None


def _state(path: Path) -> tuple[OutputState, Owned]:
    if not path.is_dir():
        return OutputState(os.path.lexists(path), None, None), Owned()
    if not any(path.iterdir()):
        return OutputState(True, None, None), Owned()
    kind = _kind_of(path)
    own = owned(path, kind.name) if kind else None
    return OutputState(True, kind.name if kind else None, _first_foreign(path, own)), own or Owned()


def inspect(path: str | Path) -> OutputState:
    """Whether ``path`` exists, which kind of oreos output it is, and a path in it oreos did not write."""
    return _state(Path(path))[0]


def check_output(path: str | Path, kind: str, *, force: bool = False, inputs: Iterable[str | Path | None] = (),
                 option: str = "--out") -> Path:
    """Refuse an output path that would lose data (see the module docstring); returns it resolved.

    A missing path, an empty folder or an output of the same ``kind`` is fine
    (it is replaced, or for ``train`` resumed); an oreos output of another
    kind only with ``force``; anything holding a path oreos did not write never.
    """
    return _check(path, kind, force=force, inputs=inputs, option=option)[0]


def _check(path: str | Path, kind: str, *, force: bool, inputs: Iterable[str | Path | None],
           option: str) -> tuple[Path, OutputState, Owned]:
    want = KINDS[kind]
    path = Path(path)
    where = f"{option} {path}"
    if os.path.lexists(path) and not path.is_dir():
        raise OutputError(f"{where}: exists and is not a folder; choose another {option}")
    target = path.resolve()
    if not target.name:
        raise OutputError(f"{where}: is the filesystem root; choose a new folder")
    cwd = Path.cwd().resolve()
    if is_within(cwd, target):
        raise OutputError(f"{where}: is the working directory or holds it; choose a new folder beside or below it")
    for inp in inputs:
        if inp is None:
            continue
        src = Path(inp).resolve()
        if is_within(src, target):
            same = "is" if src == target else "holds"
            raise OutputError(f"{where}: {same} the input {inp}; write the output to a folder outside the input")
    state, own = _state(target)
    if state.kind is None and state.foreign is not None:
        raise OutputError(f"{where}: holds files oreos did not make (e.g. {state.foreign}); choose a new or empty "
                          "folder (--force replaces only outputs oreos made)")
    if state.kind is None:
        return target, state, own
    found = KINDS[state.kind].what
    if state.foreign is not None:
        raise OutputError(f"{where}: the {found} there also holds {state.foreign}, which oreos did not make; "
                          "move it away or choose another folder (no option replaces it)")
    if state.kind != kind and not force:
        raise OutputError(f"{where}: holds an oreos {found}, not a {want.what}; pass --force to replace it "
                          "or choose another folder")
    return target, state, own


def _discard(old: Path, target: Path, own: Owned) -> None:
    """The old output, swapped out: its oreos files removed; anything else kept in a visible ``NAME.oreos-kept-*``."""
    try:
        left = remove_owned(old, own)
    except OSError as exc:
        left = [f"a file that could not be removed ({exc})"]
    if not os.path.lexists(old):
        return
    kept = target.with_name(f"{target.name}.{KEPT_TAG}-{secrets.token_hex(4)}")
    try:
        os.rename(old, kept)  # never left under a temp name: the next run would remove it
    except OSError as exc:
        kept = old
        log.warning("%s: could not rename %s (%s)", target, old, exc)
    log.warning("%s: %s appeared there while oreos wrote it; it was not removed: it is in %s", target,
                left[0] if left else "a file", kept)


# --------------------------------------------------------------------------- lock
_HELD: dict[str, int] = {}


def _lock_path(target: Path) -> Path:
    return target.with_name(f".{target.name}.{LOCK_TAG}")


@contextlib.contextmanager
def locked(path: str | Path, option: str = "--out") -> Iterator[None]:
    """Hold the lock of output ``path`` (re-entrant in one process); a second writer is refused."""
    target = Path(path).resolve()
    lock = _lock_path(target)
    key = str(lock)
    if _HELD.get(key):
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    while True:
        try:
            lock.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:  # a read-only filesystem, no permission: nothing can be written there
            raise write_failure(f"{option} {path}", exc, "write there (its lock file)") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise OutputError(f"{option} {path}: another oreos (PID {other}) is writing it; wait for it to finish "
                              "or choose another folder") from None
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed it between our open and flock: take the new one
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        _HELD[key] = 1
        yield
    finally:
        _HELD.pop(key, None)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)
        os.close(fd)


# --------------------------------------------------------------------------- writing
def marker(kind: str, command: str | None = None, files: Iterable[str] | None = None) -> dict[str, object]:
    """The marker of an output: kind, versions, command and (``files``) every relative path oreos wrote there."""
    out: dict[str, object] = {"kind": kind, "format_version": FORMAT_VERSION, "oreos_version": __version__,
                              "command": command if command is not None else _command_line()}
    if files is not None:
        out["files"] = sorted(files)
    return out


def _command_line() -> str:
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"
    return " ".join([name, *sys.argv[1:]])


@contextlib.contextmanager
def output_dir(path: str | Path, kind: str, *, force: bool = False, inputs: Iterable[str | Path | None] = (),
               option: str = "--out") -> Iterator[Path]:
    """Check, lock, clean, then build the output in a temp folder swapped in whole at the end.

    Yields the temp folder (its marker already written). At the end the
    marker lists every path written there, ``path`` is checked again, the new
    folder swapped in and of the old one exactly what oreos wrote removed. On
    an exception, a Ctrl-C included, the temp folder is removed and ``path``
    keeps what it had.
    """
    target = check_output(path, kind, force=force, inputs=inputs, option=option)
    with locked(target, option):
        clean_stale(target)
        check_output(target, kind, force=force, inputs=inputs, option=option)  # it may have changed before the lock
        old: list[Owned] = []
        with atomic_directory(target, discard=lambda folder: _discard(folder, target, old[0])) as tmp:
            command = _command_line()
            atomic_write_json(tmp / MARKER, marker(kind, command))
            yield tmp
            atomic_write_json(tmp / MARKER, marker(kind, command, listing(tmp)))
            old.append(_check(target, kind, force=force, inputs=inputs, option=option)[2])  # what it holds now


class _Listing:
    """The marker of an output written in place, listing each file before it is written."""

    def __init__(self, root: Path, kind: str) -> None:
        self.root, self.kind, self.command = root, kind, _command_line()
        self.files = set(listing(root))

    def save(self) -> None:
        atomic_write_json(self.root / MARKER, marker(self.kind, self.command, self.files))

    def add(self, path: Path) -> None:
        rel = os.path.relpath(path, os.path.realpath(self.root)).replace(os.sep, "/")
        if rel != MARKER and rel not in self.files:
            self.files.add(rel)
            self.save()

    def prune(self) -> None:
        """Forget the files removed since (the old checkpoints)."""
        present = set(listing(self.root))
        if self.files - present:
            self.files &= present
            self.save()


@contextlib.contextmanager
def claim(path: str | Path, kind: str, *, inputs: Iterable[str | Path | None] = (), option: str = "--out",
          force: bool = False) -> Iterator[Path]:
    """An output written in place (a training run, resumed): checked, locked and marked, not swapped.

    Its marker lists what is there and, while the block runs, every file an
    atomic write puts under it, before the write (:func:`oreos.storage.atomic.recording`).
    """
    target = check_output(path, kind, force=force, inputs=inputs, option=option)
    with locked(target, option):
        clean_stale(target)
        _target, state, own = _check(target, kind, force=force, inputs=inputs, option=option)
        if state.kind is not None and state.kind != kind:  # force: another kind of oreos output is replaced
            with atomic_directory(target, discard=lambda folder: _discard(folder, target, own)):
                pass
        target.mkdir(parents=True, exist_ok=True)
        remove_dead_leftovers(target)
        files = _Listing(target, kind)
        files.save()
        try:
            with recording(target, files.add):
                yield target
        finally:
            files.prune()
