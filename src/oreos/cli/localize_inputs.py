"""The scans of an ``oreos localize`` run: files, folders of them, and every message or turn of bags and pcaps."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from oreos.localization.result import LocalizationResult
    from oreos.localization.localizer import Localizer


@dataclass(frozen=True)
class Query:
    """One scan of a run: a file, or a message of a bag."""

    name: str
    """Its name in the table (short)."""
    label: str
    """Its name in the JSON and in messages: the file path, or ``BAG:TOPIC#I``."""
    time_s: float | None
    """Its time when known (a bag's header stamp, KITTI ``times.txt``, an NCLT file name), else None."""
    localize: Callable[[], LocalizationResult]
    read: Callable[[], np.ndarray]
    """Its points again (for a picture or a sensor hint); may raise an OreosError."""


def file_time_s(path: Path, cache: dict[Path, Any]) -> float | None:
    """The time of a scan file where its layout tells it: an NCLT ``velodyne_sync/<utime>.bin``, or a KITTI
    ``velodyne/NNNNNN.bin`` with the sequence's ``times.txt`` (read and checked once: a malformed one is a
    DatasetError before any scan is localized); None otherwise."""
    from oreos.datasets.base import frame_number
    from oreos.datasets.kitti import read_times

    frame = frame_number(path.stem)
    if frame is None:
        return None
    if path.parent.name == "velodyne_sync":
        return frame / 1e6
    times_file = path.parent.parent / "times.txt"
    if path.parent.name != "velodyne" or not times_file.is_file():
        return None
    if times_file not in cache:
        cache[times_file] = read_times(times_file)
    times = cache[times_file]
    return float(times[frame]) if frame < len(times) else None


def _unreadable(why: str, t0: float) -> LocalizationResult:
    from oreos.localization.result import LocalizationResult
    from oreos.localization.localizer import UNREADABLE_PREFIX

    return LocalizationResult(False, UNREADABLE_PREFIX + why, status="unreadable",
                              timings_ms={"total": 1e3 * (time.perf_counter() - t0)})


def _message_query(loc: Localizer, bag: Any, i: int) -> Query:
    def run() -> LocalizationResult:
        from oreos.errors import OreosError

        t0 = time.perf_counter()
        try:
            points = bag.read_points(i)
        except OreosError as exc:
            return _unreadable(str(exc), t0)
        return loc.localize(points)

    return Query(f"{bag.root.stem}#{bag.frame_ids[i]}", bag.label(i), float(bag.times_s[i]), run,
                 lambda: bag.read_points(i))


@dataclass(frozen=True)
class Unopened:
    """A bag or pcap of the run that could not be opened (corrupt, no such topic...): one failed row."""

    path: Path
    error: Exception

    def close(self) -> None:
        pass


def open_bags(paths: list[Path], topic: str | None) -> dict[Path, Any]:
    """Every bag among ``paths`` opened on its PointCloud2 topic, and every Velodyne pcap (before any scan is
    localized): each message or turn is a scan. One that cannot be opened is an :class:`Unopened`, a failed
    row like a broken scan file, and the run goes on; if no input is left to localize, its error is the run's."""
    from oreos.datasets.pcap import VelodynePcapDataset, is_pcap
    from oreos.datasets.bag_reader import is_bag
    from oreos.datasets.rosbag import RosbagDataset
    from oreos.errors import ConfigError, OreosError

    bags: dict[Path, Any] = {}
    try:
        for p in paths:
            if p in bags or not (is_bag(p) or is_pcap(p)):
                continue
            try:
                bags[p] = RosbagDataset(p, topic=topic, min_points=1) if is_bag(p) else VelodynePcapDataset(p, min_points=1)
            except OreosError as exc:
                bags[p] = Unopened(p, exc)
    except BaseException:
        for b in bags.values():
            b.close()
        raise
    if topic and not any(is_bag(p) for p in bags):
        raise ConfigError("--topic names the scans' topic in a ROS bag, and no bag is given (.bag, .mcap, a rosbag2 folder)")
    failed = [b for b in bags.values() if isinstance(b, Unopened)]
    if failed and len(failed) == len(bags) and all(p in bags for p in paths):
        raise failed[0].error  # nothing else to localize: the one-line error of the run
    return bags


def _unopened_query(bag: Unopened) -> Query:
    def fail() -> np.ndarray:
        raise bag.error

    return Query(bag.path.name, str(bag.path), None, lambda: _unreadable(str(bag.error), time.perf_counter()), fail)


def queries(loc: Localizer, paths: list[Path], bags: dict[Path, Any]) -> Iterator[Query]:
    """The scans of a run in order: a file is one, a bag is each message of its topic (or one failed row)."""
    cache: dict[Path, Any] = {}
    for p in paths:
        if isinstance(bags.get(p), Unopened):
            yield _unopened_query(bags[p])
        elif p in bags:
            for i in range(len(bags[p])):
                yield _message_query(loc, bags[p], i)
        else:
            yield Query(p.name, str(p), file_time_s(p, cache), lambda p=p: loc.localize_file(p),
                        lambda p=p: read_scan_file(p))


def read_scan_file(path: Path) -> np.ndarray:
    from oreos.io.readers import read_scan

    return read_scan(path, min_points=1)


def expand_folders(paths: list[Path]) -> list[Path]:
    """``paths`` with each folder of scans replaced by its scans in name order (a KITTI sequence's
    ``velodyne/``, an NCLT session's ``velodyne_sync/``, or the scan files of a folder); bags, and folders
    without scans, stay."""
    from oreos.datasets.base import visible
    from oreos.datasets.folder import SCAN_EXTENSIONS
    from oreos.datasets.bag_reader import is_bag

    out: list[Path] = []
    for p in paths:
        if not p.is_dir() or is_bag(p):
            out.append(p)
            continue
        inner = next((p / d for d in ("velodyne", "velodyne_sync") if (p / d).is_dir()), p)
        files = [f for f in visible(inner.iterdir()) if f.suffix.lower() in SCAN_EXTENSIONS and f.is_file()]
        out.extend(files or [p])  # a folder with no scans gets its row: unreadable, "is a folder"
    return out
