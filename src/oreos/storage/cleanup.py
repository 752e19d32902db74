"""Removing only what oreos wrote: of an old output, of the temp folders and files that dead runs left.

Nothing here removes a path by a pattern that crosses folders: an old output
loses exactly the paths its :class:`~oreos.storage.layouts.Owned` names, and
temp leftovers are recognised by oreos' exact temp names.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
from pathlib import Path

from oreos.storage.atomic import OLD_TAG, TEMP_TAG, fsync_dir
from oreos.storage.layouts import LAYOUT_KINDS, TEMP_LEFTOVER, Owned, known_layout, walk

log = logging.getLogger(__name__)


def remove_owned(folder: Path, own: Owned) -> list[str]:
    """Remove from ``folder`` exactly the files and folders oreos wrote; returns what is left (relative paths)."""
    entries = list(walk(folder))
    left = [rel for rel, is_dir in entries if not (own.owns_dir(rel) if is_dir else own.owns(rel))]
    for rel, is_dir in entries:
        if not is_dir and rel not in left:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(folder / rel)
    kept = {rel for rel, is_dir in entries if is_dir and rel in left}
    for sub, _dirs, _files in os.walk(folder, topdown=False):
        rel = os.path.relpath(sub, folder).replace(os.sep, "/")
        if rel not in kept and not os.path.islink(sub):
            with contextlib.suppress(OSError):
                os.rmdir(sub)  # only if empty: it held oreos' files only
    return left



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


def _only_oreos_files(folder: Path) -> bool:
    """Whether every path in ``folder`` is named by the known layout of some kind (a partial oreos output)."""
    entries = list(walk(folder))
    for kind in LAYOUT_KINDS:
        own = known_layout(kind, folder)
        if all(own.owns_dir(rel) if is_dir else own.owns(rel) for rel, is_dir in entries):
            return True
    return False


def clean_stale(path: str | Path) -> list[Path]:
    """Remove the temp folders that dead runs left beside ``path``; call it holding the lock.

    Only oreos' own temp names are recognised, exactly: ``.NAME.oreos-tmp-PID-TOKEN``
    and ``.NAME.oreos-old-PID-TOKEN``; those of an oreos without markers
    (``.NAME.old-PID``, ``.NAME.XXXXXXXX.tmp``) only when they hold nothing but
    files an oreos output names. An old folder stranded by a two-rename
    replacement is put back when ``path`` is absent. Returns the folders removed or restored.
    """
    target = Path(path).resolve()
    if not target.parent.is_dir():
        return []
    name = re.escape(target.name)
    ours = re.compile(rf"\.{name}\.({TEMP_TAG}|{OLD_TAG})-(\d+)-[0-9a-f]{{8}}")
    legacy_old = re.compile(rf"\.{name}\.old-(\d+)")
    legacy_tmp = re.compile(rf"\.{name}\.[a-z0-9_]{{8}}\.tmp")  # tempfile.mkdtemp of an oreos without markers
    done = []
    for entry in sorted(target.parent.iterdir()):
        if not entry.is_dir() or entry.is_symlink():
            continue
        m, old = ours.fullmatch(entry.name), legacy_old.fullmatch(entry.name)
        if m is not None:
            is_old, pid, legacy = m.group(1) == OLD_TAG, int(m.group(2)), False
        elif old is not None:
            is_old, pid, legacy = True, int(old.group(1)), True
        elif legacy_tmp.fullmatch(entry.name):
            is_old, pid, legacy = False, -1, True
        else:
            continue
        if pid > 0 and _pid_alive(pid):
            continue
        if is_old and not os.path.lexists(target):
            os.rename(entry, target)
            fsync_dir(target.parent)
            log.warning("%s: put back the folder a killed run left in %s", target, entry.name)
        elif legacy and not _only_oreos_files(entry):
            log.warning("%s: left %s, named like a temp folder of an older oreos: it holds files oreos did not "
                        "make", target, entry.name)
            continue
        else:
            shutil.rmtree(entry, ignore_errors=True)
            log.info("removed %s, left by a run that was stopped", entry)
        done.append(entry)
    return done


def remove_dead_leftovers(root: Path) -> None:
    """Remove the temp files of atomic writes (``.NAME.PID-TOKEN.tmp``) that dead runs left in ``root``."""
    for rel, is_dir in list(walk(root)):
        m = TEMP_LEFTOVER.fullmatch(rel.rpartition("/")[2])
        if not is_dir and m is not None and not _pid_alive(int(m["pid"])):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(root / rel)
            log.info("removed %s, left by a run that was stopped", root / rel)
