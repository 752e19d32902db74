"""Which paths of an output folder oreos wrote: the list in its marker, or the known layout of its kind.

Every output folder oreos writes now lists, in its marker, the exact relative
path of every file (and empty folder) it wrote: :func:`listed`. An output of
an older oreos, whose marker lists nothing (or which has no marker), is known
by the layout of its kind, :func:`known_layout`: the exact file names the kind
writes, the names its own records give (a map's manifest, a simulated root's
``simulation.json``, a run's ``checkpoint.json``), and, where oreos numbers or
hashes its names, a pattern of one path segment each (``[^/]``): nothing here
matches across a ``/``, so a user's ``mine/s.npy`` is never taken for oreos'.

A path is oreos' (:meth:`Owned.owns`) when it is listed, or named by the
layout, or is the leftover of an atomic write (``.NAME.PID-TOKEN.tmp``, see
:func:`oreos.storage.atomic.atomic_write_bytes`) of a file oreos owns.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

MARKER = ".oreos-output.json"
"""The file in every output folder oreos writes: kind, versions, command, and the files it wrote."""

TEMP_LEFTOVER = re.compile(r"\.(?P<target>[^/]+)\.(?P<pid>\d+)-[0-9a-f]{8}\.tmp")
"""The name of an atomic write's temp file: ``.NAME.PID-TOKEN.tmp`` beside ``NAME``."""

LAYOUT_KINDS = ("map", "sim", "demo", "train", "evaluate", "benchmark", "plots")
"""The kinds of output folder whose layout is known (:func:`known_layout`)."""

_NAME = r"[A-Za-z0-9_.+-]+"
_MAP_FILES = ("manifest.json", "index.faiss", *(f"{a}.npy" for a in (
    "poses", "frame_ids", "v", "w", "cloud_offsets", "cloud_cm", "session", "place_scan")))
_TRAIN_FILES = ("config.yaml", "checkpoint.json", "model.safetensors", "model.json", "best.safetensors", "best.json",
                "log.csv", "curves.png", "validation_split.json")


@dataclass(frozen=True)
class Owned:
    """The paths (relative, ``/``-separated) of one output folder that oreos wrote."""

    files: frozenset[str] = frozenset()
    """Exact paths of files."""
    dirs: frozenset[str] = frozenset()
    """Exact paths of folders (every folder above a file in ``files`` is one too)."""
    patterns: tuple[re.Pattern[str], ...] = ()
    """Older outputs only: full-match patterns of file paths, each segment ``[^/]``."""
    dir_patterns: tuple[re.Pattern[str], ...] = ()
    _parents: frozenset[str] = field(default=frozenset(), repr=False)

    def __post_init__(self) -> None:
        parents = {str(Path(f).parent) for f in self.files} | set(self.dirs)
        closed = set()
        for p in parents:
            while p not in ("", ".") and p not in closed:
                closed.add(p)
                p = str(Path(p).parent)
        object.__setattr__(self, "_parents", frozenset(closed))

    def __add__(self, other: Owned) -> Owned:
        return Owned(self.files | other.files, self.dirs | other.dirs, self.patterns + other.patterns,
                     self.dir_patterns + other.dir_patterns)

    def owns(self, rel: str) -> bool:
        """Whether the file ``rel`` is oreos'."""
        if rel in self.files or any(p.fullmatch(rel) for p in self.patterns):
            return True
        folder, _, name = rel.rpartition("/")
        m = TEMP_LEFTOVER.fullmatch(name)
        return m is not None and self.owns(f"{folder}/{m['target']}" if folder else m["target"])

    def owns_dir(self, rel: str) -> bool:
        """Whether the folder ``rel`` is oreos' (one that holds only oreos' files is, whatever this says)."""
        return rel in self._parents or any(p.fullmatch(rel) for p in self.dir_patterns)


def walk(root: Path) -> Iterable[tuple[str, bool]]:
    """``(relative path, is_dir)`` of every file and of every empty folder under ``root``, sorted, top-down.

    A link (to a folder too) is a file: it is never followed.
    """
    for folder, dirs, files in os.walk(root):
        dirs.sort()
        links = [d for d in dirs if os.path.islink(os.path.join(folder, d))]
        dirs[:] = [d for d in dirs if d not in links]
        rel_folder = os.path.relpath(folder, root).replace(os.sep, "/")
        prefix = "" if rel_folder == "." else rel_folder + "/"
        for name in sorted(files + links):
            yield prefix + name, False
        if prefix and not files and not links and not dirs:
            yield rel_folder, True


def listing(root: Path) -> list[str]:
    """What the marker of a finished output folder lists: its files, and its empty folders as ``NAME/``."""
    return [rel + "/" if is_dir else rel for rel, is_dir in walk(root) if rel != MARKER]


def listed(entries: Iterable[str]) -> Owned:
    """The :class:`Owned` of a marker's list (see :func:`listing`)."""
    entries = [e for e in entries if isinstance(e, str)]
    return Owned(frozenset({MARKER, *(e for e in entries if not e.endswith("/"))}),
                 frozenset(e.rstrip("/") for e in entries if e.endswith("/")))


def read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None


def _plain(name: object) -> str | None:
    """``name`` if it is a plain file name (no folder, not hidden), else None."""
    if isinstance(name, str) and re.fullmatch(_NAME, name) and not name.startswith("."):
        return name
    return None


def _compile(prefix: str, patterns: Iterable[str]) -> tuple[re.Pattern[str], ...]:
    return tuple(re.compile(re.escape(prefix) + p) for p in patterns)


def _map(root: Path, prefix: str = "") -> Owned:
    names = set(_MAP_FILES)
    manifest = read_json(root / prefix / "manifest.json")
    if isinstance(manifest, dict):
        entries = list(manifest.get("arrays", {}).values()) if isinstance(manifest.get("arrays"), dict) else []
        entries.append(manifest.get("index"))
        names |= {n for e in entries if isinstance(e, dict) and (n := _plain(e.get("file")))}
    return Owned(frozenset(prefix + n for n in names))


def is_benchmark_record(data: object) -> bool:
    """Whether ``data`` is the record ``oreos benchmark`` keeps in a world's ``benchmark_world.json``."""
    return isinstance(data, dict) and set(data) == {"spec", "simulator_sha256"}


def _sim(root: Path, prefix: str = "") -> Owned:
    files = {prefix + "simulation.json"}
    if is_benchmark_record(read_json(root / prefix / "benchmark_world.json")):
        files.add(prefix + "benchmark_world.json")
    info = read_json(root / prefix / "simulation.json")
    seqs = info.get("sequences") if isinstance(info, dict) else None
    names = [s for s in seqs if isinstance(s, str) and re.fullmatch(r"\d{2,}", s)] if isinstance(seqs, list) else []
    seq = "(" + "|".join(names) + ")" if names else r"\d{2,}"
    return Owned(frozenset(files), frozenset({prefix + "poses", prefix + "sequences"}),
                 _compile(prefix, [rf"poses/{seq}\.txt", rf"sequences/{seq}/velodyne/\d{{6}}\.bin",
                                   rf"sequences/{seq}/(calib\.txt|times\.txt|simulation\.json)"]),
                 _compile(prefix, [rf"sequences/{seq}", rf"sequences/{seq}/velodyne"]))


def _demo(root: Path) -> Owned:
    own = Owned(frozenset({"demo_results.json", "trajectory.png", "recall_vs_heading.png", "sim/" + MARKER,
                           "map/" + MARKER}), frozenset({"sim", "map"}))
    return own + _sim(root, "sim/") + _map(root, "map/")


def _train(root: Path) -> Owned:
    names = set(_TRAIN_FILES)
    meta = read_json(root / "checkpoint.json")
    if isinstance(meta, dict) and (n := _plain(meta.get("tensors_file"))):
        names.add(n)
    return Owned(frozenset(names), frozenset({"cache"}),
                 _compile("", [r"checkpoint(-\d{8}(-[0-9a-f]{12})?)?\.safetensors",
                               r"cache/[A-Za-z0-9_-]{1,40}-[0-9a-f]{16}\.(npy|json)"]))


def _results(pictures: str) -> Owned:
    return Owned(frozenset({"results.md", "results.json"}), patterns=_compile("", [pictures]))


def known_layout(kind: str, root: Path) -> Owned:
    """The paths an output of ``kind`` at ``root`` written by an older oreos (no list in its marker) may hold."""
    if kind == "map":
        own = _map(root)
    elif kind == "sim":
        own = _sim(root)
    elif kind == "demo":
        own = _demo(root)
    elif kind == "train":
        own = _train(root)
    elif kind == "evaluate":
        own = _results(r"[A-Za-z0-9_-]{1,60}_(localization_vs_rotation|recall_at_k|yaw_error_vs_rotation)\.png")
    elif kind == "benchmark":
        own = _results(rf"benchmark_[a-z]+_{_NAME}\.png")
    elif kind == "plots":
        own = Owned(frozenset({"trajectory.png"}), patterns=_compile("", [rf"\d{{4}}_{_NAME}\.png"]))
    else:
        raise KeyError(kind)
    return own + Owned(frozenset({MARKER}))
