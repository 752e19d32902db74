"""Output folders that never lose a user's data.

Every command that writes a folder (``build-map``, ``simulate``, ``demo``,
``train``, ``evaluate``) goes through this module:

- oreos recognises its own outputs by a marker file, :data:`MARKER`, holding
  the kind, versions and command (outputs of an older oreos, without the
  marker, by their signature file). A path that holds anything else, a file
  oreos did not make, is refused; ``force`` only lets one kind of oreos
  output replace another kind, never a user's files.
- The output is never the working directory or a folder above it, and never
  holds an input (``--out`` equal to the dataset, or above it, is refused).
- A lock file beside the output (``.NAME.oreos-lock``, ``fcntl.flock``)
  refuses a second concurrent writer, naming its PID.
- Temp folders of dead runs (their PID is gone) are removed on the next run.
- Folders appear whole or not at all (:func:`output_dir`, built on
  :func:`oreos.storage.atomic.atomic_directory`).
"""

from __future__ import annotations

import contextlib
import fcntl
import fnmatch
import json
import logging
import os
import re
import shutil
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from oreos import __version__
from oreos.storage.atomic import FORMAT_VERSION, OLD_TAG, TEMP_TAG, atomic_directory, atomic_write_json, fsync_dir, is_within
from oreos.storage.atomic import write_failure
from oreos.errors import OutputError

log = logging.getLogger(__name__)

MARKER = ".oreos-output.json"
"""The file in every output folder oreos writes: kind, format and oreos version, command."""
LOCK_TAG = "oreos-lock"

_ANY = (MARKER, "*.tmp")  # the marker and atomic-write leftovers, in any folder of any kind
_MAP = ("manifest.json", "*.npy", "index.faiss")
_SIM = ("simulation.json", "poses/*.txt", "sequences/*/velodyne/*.bin", "sequences/*/calib.txt",
        "sequences/*/times.txt", "sequences/*/simulation.json")


@dataclass(frozen=True)
class OutputKind:
    """One kind of output folder: the files oreos writes into it and how older outputs are recognised."""

    name: str
    what: str
    files: tuple[str, ...]
    """Glob patterns (relative, ``/``-separated) of every file oreos writes there."""
    signature: str
    """A file that, with every file matching ``files``, marks an output of an oreos without markers."""
    signature_key: tuple[str, str] | None = None
    """(key, value) the signature JSON must hold, if it is JSON."""


def _under(prefix: str, patterns: Iterable[str]) -> tuple[str, ...]:
    return tuple(f"{prefix}/{p}" for p in patterns)


KINDS: dict[str, OutputKind] = {k.name: k for k in (
    OutputKind("map", "place map", _MAP, "manifest.json", ("format", "oreos-place-map")),
    OutputKind("sim", "simulated root", _SIM, "simulation.json", ("kind", "oreos-sim")),
    OutputKind("demo", "demo output", ("demo_results.json", "*.png", *_under("sim", _SIM + _ANY),
                                       *_under("map", _MAP + _ANY)), "demo_results.json"),
    OutputKind("train", "training run", ("config.yaml", "checkpoint.json", "checkpoint*.safetensors", "*.safetensors",
                                         "model.json", "best.json", "log.csv", "curves.png", "validation_split.json",
                                         "cache/*.npy", "cache/*.json"), "checkpoint.json", ("format", "oreos-checkpoint")),
    OutputKind("evaluate", "evaluation output", ("results.md", "results.json", "*.png"), "results.json",
               ("format_version", FORMAT_VERSION)),
    OutputKind("benchmark", "benchmark output", ("results.md", "results.json", "*.png"), "results.json",
               ("kind", "oreos-benchmark")),
    OutputKind("plots", "folder of localization pictures", ("*.png",), MARKER, ("kind", "plots")),
)}


@dataclass(frozen=True)
class OutputState:
    """What a path holds, as far as oreos is concerned."""

    exists: bool
    kind: str | None
    """The kind of oreos output found there (None: none, or empty)."""
    foreign: str | None
    """The first file (relative path) that oreos did not make, if any."""


def _made_by(kind: OutputKind, rel: str) -> bool:
    return any(fnmatch.fnmatchcase(rel, p) for p in kind.files + _ANY)


def _first_foreign(path: Path, kind: OutputKind | None) -> str | None:
    for folder, dirs, files in os.walk(path):
        dirs.sort()
        for name in sorted(files) + [d for d in dirs if os.path.islink(os.path.join(folder, d))]:
            rel = os.path.relpath(os.path.join(folder, name), path).replace(os.sep, "/")
            if kind is None or not _made_by(kind, rel):
                return rel
    return None


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _kind_of(path: Path) -> OutputKind | None:
    marker = _read_json(path / MARKER)
    if isinstance(marker, dict) and marker.get("kind") in KINDS:
        return KINDS[str(marker["kind"])]
    for kind in KINDS.values():
        sig = path / kind.signature
        if not sig.is_file():
            continue
        if kind.signature_key is not None:
            data = _read_json(sig)
            if not isinstance(data, dict) or data.get(kind.signature_key[0]) != kind.signature_key[1]:
                continue
        return kind
    return None


def inspect(path: str | Path) -> OutputState:
    """Whether ``path`` exists, which kind of oreos output it is, and a file in it oreos did not make."""
    path = Path(path)
    if not path.is_dir():
        return OutputState(os.path.lexists(path), None, None)
    if not any(path.iterdir()):
        return OutputState(True, None, None)
    kind = _kind_of(path)
    return OutputState(True, kind.name if kind else None, _first_foreign(path, kind))


def check_output(path: str | Path, kind: str, *, force: bool = False, inputs: Iterable[str | Path | None] = (),
                 option: str = "--out") -> Path:
    """Refuse an output path that would lose data (see the module docstring); returns it resolved.

    A missing path, an empty folder or an output of the same ``kind`` is fine
    (it is replaced, or for ``train`` resumed); an oreos output of another
    kind only with ``force``; anything holding a file oreos did not make never.
    """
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
    state = inspect(target)
    if state.kind is None and state.foreign is not None:
        raise OutputError(f"{where}: holds files oreos did not make (e.g. {state.foreign}); choose a new or empty "
                          "folder (--force replaces only outputs oreos made)")
    if state.kind is None:
        return target
    found = KINDS[state.kind].what
    if state.foreign is not None:
        raise OutputError(f"{where}: the {found} there also holds {state.foreign}, which oreos did not make; "
                          "move it away or choose another folder")
    if state.kind != kind and not force:
        raise OutputError(f"{where}: holds an oreos {found}, not a {want.what}; pass --force to replace it "
                          "or choose another folder")
    return target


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


# --------------------------------------------------------------------------- stale temp folders
def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(path: str | Path) -> list[Path]:
    """Remove the temp folders that dead runs left beside ``path``; call it holding the lock.

    An old folder stranded by a two-rename replacement (or by an oreos
    without markers, ``.NAME.old-PID``) is put back when ``path`` is absent. Returns the
    folders removed or restored.
    """
    target = Path(path).resolve()
    if not target.parent.is_dir():
        return []
    name = re.escape(target.name)
    ours = re.compile(rf"\.{name}\.({TEMP_TAG}|{OLD_TAG})-(\d+)-[0-9a-f]+")
    legacy_old = re.compile(rf"\.{name}\.old-(\d+)")
    legacy_tmp = re.compile(rf"\.{name}\.[a-z0-9_]{{8}}\.tmp")  # tempfile.mkdtemp of an oreos without markers
    done = []
    for entry in sorted(target.parent.iterdir()):
        if not entry.is_dir() or entry.is_symlink():
            continue
        m, old = ours.fullmatch(entry.name), legacy_old.fullmatch(entry.name)
        if m is not None:
            is_old, pid = m.group(1) == OLD_TAG, int(m.group(2))
        elif old is not None:
            is_old, pid = True, int(old.group(1))
        elif legacy_tmp.fullmatch(entry.name):
            is_old, pid = False, -1
        else:
            continue
        if pid > 0 and _pid_alive(pid):
            continue
        if is_old and not os.path.lexists(target):
            os.rename(entry, target)
            fsync_dir(target.parent)
            log.warning("%s: put back the folder a killed run left in %s", target, entry.name)
        else:
            shutil.rmtree(entry, ignore_errors=True)
            log.info("removed %s, left by a run that was stopped", entry)
        done.append(entry)
    return done


# --------------------------------------------------------------------------- writing
def marker(kind: str, command: str | None = None) -> dict[str, object]:
    return {"kind": kind, "format_version": FORMAT_VERSION, "oreos_version": __version__,
            "command": command if command is not None else _command_line()}


def _command_line() -> str:
    name = Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"
    return " ".join([name, *sys.argv[1:]])


@contextlib.contextmanager
def output_dir(path: str | Path, kind: str, *, force: bool = False, inputs: Iterable[str | Path | None] = (),
               option: str = "--out") -> Iterator[Path]:
    """Check, lock, clean, then build the output in a temp folder swapped in whole at the end.

    Yields the temp folder (its marker already written). On an exception, a
    Ctrl-C included, the temp folder is removed and ``path`` keeps what it had.
    """
    target = check_output(path, kind, force=force, inputs=inputs, option=option)
    with locked(target, option):
        clean_stale(target)
        check_output(target, kind, force=force, inputs=inputs, option=option)  # it may have changed before the lock
        with atomic_directory(target) as tmp:
            atomic_write_json(tmp / MARKER, marker(kind))
            yield tmp


@contextlib.contextmanager
def claim(path: str | Path, kind: str, *, inputs: Iterable[str | Path | None] = (), option: str = "--out",
          force: bool = False) -> Iterator[Path]:
    """An output written in place (a training run, resumed): checked, locked and marked, not swapped."""
    target = check_output(path, kind, force=force, inputs=inputs, option=option)
    with locked(target, option):
        clean_stale(target)
        state = inspect(target)
        if state.kind is not None and state.kind != kind:  # force: another kind of oreos output is replaced
            with atomic_directory(target):
                pass
        target.mkdir(parents=True, exist_ok=True)
        if not (target / MARKER).is_file():
            atomic_write_json(target / MARKER, marker(kind))
        yield target
