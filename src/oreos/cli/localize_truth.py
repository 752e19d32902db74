"""The ground truth of a run's scans (``--gt``, ``--pose-topic``) and turned scans (``--rotate``), for
``oreos localize`` and ``oreos poses``.

Where a scan's truth comes from (``T_world_lidar``, in the map's world frame):

- ``--gt auto``: the scan's own dataset: a KITTI sequence's ``../../poses/NN.txt`` turned into the
  LiDAR frame with its ``calib.txt`` (``T = Tr^-1 P Tr``, as ``build-map`` reads it), an NCLT session's
  ground-truth csv, a folder's ``poses.txt``; a bag's from ``--pose-topic``. Never used unless asked for.
- ``--gt FILE``: KITTI (3x4 lines, no time): one line a scan of the run, in order, when the file has
  exactly as many lines as the run has scans (what ``oreos poses --out X.kitti`` writes); otherwise line
  ``N`` is frame ``N`` (the number of a scan file's name, ``000094.bin``; a bag message's index), as in a
  whole sequence's file. TUM (``t x y z qx qy qz qw``): matched by time (interpolated, at most 0.1 s
  from a pose), the scan's time, or, where any scan's time is unknown, its 0-based index in the run (the
  ``t`` that ``--poses-out`` and ``oreos poses`` write then).
- ``--pose-topic TOPIC``: a bag's scans, from that topic of the same bag, matched by header stamp.

Every scan of the run must get a truth, else one error line says which has none, before anything is
localized. The truth of a scan turned by ``--rotate`` turns with it (:mod:`oreos.evaluation.truth`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import ConfigError, DatasetError, OreosError
from oreos.cli.localize_inputs import Query, _unreadable
from oreos.cli.localize_judge import RunJudge, RunTruth

if TYPE_CHECKING:
    from oreos.localization.localizer import Localizer

GT_AUTO = "auto"
MAX_DT_S = 0.1
"""A scan's truth is interpolated between poses at most twice this apart, or taken within it at the ends."""


# --------------------------------------------------------------------------- turning
def turned_query(q: Query, loc: Localizer | None, turn_deg: float) -> Query:
    """``q`` as its sensor turned by ``turn_deg`` sees it: its points and its localization turn with it."""
    from oreos.evaluation.truth import turned_points

    def read() -> np.ndarray:
        return turned_points(q.read(), turn_deg)

    def localize():  # reads as the localizer does: an unreadable scan is a failed row, not an exception
        t0 = time.perf_counter()
        try:
            points = read()
        except OreosError as exc:
            return _unreadable(str(exc), t0)
        except OSError as exc:  # a permission or I/O error the reader did not name
            return _unreadable(f"{q.label}: {exc.strerror or type(exc).__name__}", t0)
        return loc.localize(points)

    return replace(q, localize=localize, read=read)


# --------------------------------------------------------------------------- where the truth comes from
def _kitti_root(path: Path) -> Path | None:
    return path.parent.parent if path.parent.name == "velodyne" else None


def _kitti_poses_file(seq: Path) -> Path:
    return seq.parent.parent / "poses" / f"{seq.name}.txt"


def _frame_number(q: Query, bags: dict[Path, Any]) -> int | None:
    if q.index is not None:
        return int(bags[q.path].frame_ids[q.index]) if q.path in bags else None
    return int(q.path.stem) if q.path is not None and q.path.stem.isdigit() else None


def _own_dataset(path: Path) -> tuple[Path, str]:
    """The dataset a scan file is part of: (its folder, its format)."""
    if path.parent.name == "velodyne":
        return path.parent.parent, "kitti"
    if path.parent.name == "velodyne_sync":
        return path.parent.parent, "nclt"
    return path.parent, "folder"


def _no_own_truth(root: Path, fmt: str) -> str:
    what = {"kitti": f"no {_kitti_poses_file(root)}", "nclt": f"no groundtruth_{root.name}.csv in or beside it",
            "folder": "no poses.txt in it"}[fmt]
    return (f"--gt auto: {root} has no ground truth of its own ({what}); give --gt FILE (KITTI lines or TUM, "
            "T_world_lidar in the map's world frame)")


def _auto(runs: Sequence[Query], bags: dict[Path, Any], pose_topic: str | None) -> list[np.ndarray | None]:
    from oreos.datasets.bag_reader import is_bag
    from oreos.datasets.factory import open_dataset

    opened: dict[Path, tuple[Any, dict[Path, int]]] = {}
    out: list[np.ndarray | None] = []
    tracks = _topic_truth(runs, bags, pose_topic) if pose_topic else [None] * len(runs)
    for q, from_topic in zip(runs, tracks):
        if q.index is not None or q.path is None or q.path in bags:  # a bag's message: its pose topic
            if q.path is not None and not is_bag(q.path):
                raise ConfigError(f"--gt auto: {q.path} is a Velodyne capture, with no poses of its own; give "
                                  "--gt FILE (TUM, matched by capture time)")
            if pose_topic is None:
                raise ConfigError(f"--gt auto: {q.path} is a bag; its ground truth is a pose topic: give "
                                  "--pose-topic TOPIC, or --gt FILE (TUM, matched by header stamp)")
            out.append(from_topic)
            continue
        root, fmt = _own_dataset(q.path)
        if root not in opened:
            try:
                ds = open_dataset(root, fmt=fmt, min_points=1)
            except DatasetError as exc:
                raise DatasetError(f"--gt auto: {exc}") from None
            if ds.poses is None:
                raise DatasetError(_no_own_truth(root, fmt))
            opened[root] = (ds, {p.resolve(): i for i, p in enumerate(ds.paths)})
        ds, where = opened[root]
        i = where.get(q.path.resolve())
        out.append(None if i is None else np.asarray(ds.poses[i], dtype=np.float64))
    return out


def _topic_truth(runs: Sequence[Query], bags: dict[Path, Any], topic: str) -> list[np.ndarray | None]:
    from oreos.datasets.bag_reader import is_bag, open_bag, read_pose_topic
    from oreos.datasets.pose_tracks import interpolate_poses

    tracks: dict[Path, Any] = {}
    out: list[np.ndarray | None] = []
    for q in runs:
        if q.path is None or q.index is None or not is_bag(q.path):
            out.append(None)
            continue
        if q.path not in tracks:
            reader = open_bag(q.path)
            try:
                tracks[q.path] = read_pose_topic(reader, q.path, topic)
            finally:
                reader.close()
        poses, found = interpolate_poses(tracks[q.path], np.array([q.time_s]), MAX_DT_S)
        out.append(poses[0] if found[0] else None)
    return out


def _kitti_cam0_trap(gt: Path, runs: Sequence[Query]) -> None:
    """Refuse a KITTI sequence's own (cam0-frame) poses file given as ``--gt FILE``: it is not the LiDAR's."""
    for q in runs:
        seq = _kitti_root(q.path) if q.path is not None else None
        if seq is not None and _kitti_poses_file(seq).resolve() == gt.resolve():
            raise ConfigError(f"--gt {gt}: is KITTI's ground truth of the left camera (cam0 frame), not the LiDAR's; "
                              f"--gt auto reads it in the LiDAR frame with {seq / 'calib.txt'}")


def _from_file(gt: Path, runs: Sequence[Query], bags: dict[Path, Any]) -> tuple[list[np.ndarray | None], str]:
    from oreos.datasets.folder import read_poses_file
    from oreos.datasets.pose_tracks import PoseTrack, interpolate_poses

    _kitti_cam0_trap(gt, runs)
    poses, times = read_poses_file(gt)
    if times is not None:
        timed = all(q.time_s is not None for q in runs)
        at = np.array([q.time_s if timed else float(i) for i, q in enumerate(runs)], dtype=np.float64)
        order = np.argsort(times, kind="stable")
        found_poses, found = interpolate_poses(PoseTrack(times[order], poses[order], str(gt)), at, MAX_DT_S)
        how = "TUM, by time" if timed else "TUM, t = the scan's index in the run (not every scan's time is known)"
        return [T if ok else None for T, ok in zip(found_poses, found)], how
    if len(poses) == len(runs):
        return list(poses), "KITTI, a line a scan of the run"
    out: list[np.ndarray | None] = []
    for q in runs:
        frame = _frame_number(q, bags)
        if frame is None:
            raise ConfigError(f"--gt {gt}: {len(poses)} KITTI lines for {len(runs)} scans, so line N is frame N, "
                              f"and {q.label} has no frame number in its name; give one line a scan, or TUM")
        out.append(poses[frame] if frame < len(poses) else None)
    return out, "KITTI, line N = frame N"


def read_truth(runs: Sequence[Query], bags: dict[Path, Any], gt: str | None, pose_topic: str | None
               ) -> RunTruth | None:
    """The (unturned) truth of every scan of ``runs``; None when neither ``--gt`` nor ``--pose-topic`` is given.

    Raises an :class:`~oreos.errors.OreosError` (one line) when a source is bad or a scan has no truth.
    """
    if gt is None and pose_topic is None:
        return None
    if gt is not None and gt != GT_AUTO and pose_topic is not None:
        raise ConfigError("--gt FILE and --pose-topic are two sources of ground truth; give one "
                          "(--gt auto --pose-topic TOPIC: each scan's own, a bag's from its topic)")
    if gt is None or gt == GT_AUTO:
        if gt is None:
            _only_bags(runs, bags)
            poses = _topic_truth(runs, bags, pose_topic)
            source = f"topic {pose_topic} of each bag, by header stamp"
        else:
            poses = _auto(runs, bags, pose_topic)
            source = "each scan's own dataset (KITTI poses in the LiDAR frame)" if any(
                q.path is not None and _kitti_root(q.path) for q in runs) else "each scan's own dataset"
    else:
        poses, how = _from_file(Path(gt), runs, bags)
        source = f"{gt} ({how})"
    missing = [i for i, T in enumerate(poses) if T is None]
    if missing:
        q = runs[missing[0]]
        at = f" (t = {q.time_s:.6f} s)" if q.time_s is not None else ""
        where = f"--gt {gt}" if gt is not None else f"--pose-topic {pose_topic}"
        raise DatasetError(f"{where}: no ground truth for {len(missing)} of the {len(runs)} scans; the first is "
                           f"{q.label}{at}")
    stack = np.stack([np.asarray(T, dtype=np.float64) for T in poses]) if poses else np.zeros((0, 4, 4))
    if not np.isfinite(stack).all():
        raise DatasetError(f"{'--gt ' + gt if gt else '--pose-topic ' + str(pose_topic)}: a pose holds NaN or inf")
    return RunTruth(stack, source)


def _only_bags(runs: Sequence[Query], bags: dict[Path, Any]) -> None:
    for q in runs:
        if q.index is None:
            raise ConfigError(f"--pose-topic gives the ground truth of a bag's scans, and {q.label} is no bag's "
                              "message; give --gt auto (each scan's own dataset) or --gt FILE")


def turned(truth: RunTruth, turns_deg: Sequence[float]) -> RunTruth:
    """The truth of the scans as they were turned (``turns_deg[i]`` for scan ``i``)."""
    from oreos.evaluation.truth import turned_truth

    poses = np.stack([turned_truth(T, a) for T, a in zip(truth.poses, turns_deg)]) if len(truth.poses) else truth.poses
    return RunTruth(poses, truth.source)


def judged_runs(loc: Localizer | None, scans: list[Path], bags: dict[Path, Any], gt: str | None,
                pose_topic: str | None, rotate: float | str | None, seed: int, right_m: float | None = None,
                right_deg: float | None = None) -> tuple[list[Query], RunJudge]:
    """The queries of a run, turned by ``rotate`` (degrees or ``"random"``), and their judge: their turns and
    (turned) truth. Every error about the truth is raised here, before anything is localized."""
    from oreos.cli.localize_inputs import queries
    from oreos.evaluation.truth import RIGHT_DEG, RIGHT_M, turn_of_scan

    runs = list(queries(loc, scans, bags))
    truth = read_truth(runs, bags, gt, pose_topic)
    turns = None
    if rotate is not None:
        turns = [turn_of_scan(rotate, i, seed) for i in range(len(runs))]
        runs = [turned_query(q, loc, a) for q, a in zip(runs, turns)]
        truth = turned(truth, turns) if truth is not None else None
    return runs, RunJudge(truth, turns, RIGHT_M if right_m is None else right_m,
                          RIGHT_DEG if right_deg is None else right_deg)
