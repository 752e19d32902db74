"""The benchmark's real-frame cases: the scans of ``../shared/data`` as map and queries, with the same damage.

Each case is an :class:`~oreos.evaluation.protocols.EvalSplit` whose queries are repeated at
:data:`REAL_HEADINGS_DEG` (every trial is one query at one heading):

* ``kitti00`` — KITTI 00 (HDL-64E): the map is every other frame, the queries the others with a map frame
  within the positive radius;
* ``kitti08-loop`` — the real reverse loop of KITTI 08: frame 1500 is the query, frame 720 (driven the other
  way) its place, in a map that also holds every KITTI 00 frame as a distractor (moved 10 km away, so that no
  distractor is ever a true match);
* ``mulran-kaist03`` — MulRan KAIST03 (Ouster OS1-64, another sensor than the models learned on): even
  keyframes are the map, odd ones the queries. The learned models see these scans through their own
  HDL-64E projection, as the shipped weights would be used on that sensor.

A case whose files are absent is left out (the page says which ran).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.evaluation.benchmark_worlds import POSITIVE_RADIUS_M
from oreos.evaluation.protocols import EvalSplit

REAL_HEADINGS_DEG: tuple[float, ...] = (0.0, 90.0, 180.0, 270.0)
DISTRACTOR_OFFSET_M = 10_000.0


@dataclass(frozen=True)
class RealCase:
    name: str
    description: str
    split: EvalSplit


def _repeat(split_name: str, datasets: list, map_refs: list[tuple[int, int]], map_poses: np.ndarray,
            query_refs: list[tuple[int, int]], query_poses: np.ndarray, candidates: int) -> EvalSplit:
    reps = len(REAL_HEADINGS_DEG)
    return EvalSplit(name=split_name, datasets=datasets, map_refs=map_refs,
                     query_refs=[r for r in query_refs for _ in range(reps)], map_poses=map_poses,
                     query_poses=np.repeat(query_poses, reps, axis=0), candidate_queries=candidates,
                     selected_queries=len(query_refs))


def alternate_split(name: str, ds) -> EvalSplit:
    """Map: every other frame of ``ds``; queries: the others with a map frame within the positive radius."""
    from oreos.datasets.sampling import nearest_within

    order = np.argsort(ds.frame_ids)
    map_idx, cand = order[0::2], order[1::2]
    xy = ds.poses[:, :2, 3]
    q_idx = cand[nearest_within(xy[cand], xy[map_idx], POSITIVE_RADIUS_M) >= 0]
    return _repeat(name, [ds], [(0, int(i)) for i in map_idx], ds.poses[map_idx], [(0, int(i)) for i in q_idx],
                   ds.poses[q_idx], len(cand))


def kitti08_loop_split(k00, k08) -> EvalSplit | None:
    """Query 08/1500 against 08/720 among every KITTI 00 frame (moved away: distractors only)."""
    ids = {int(f): i for i, f in enumerate(k08.frame_ids)}
    if 720 not in ids or 1500 not in ids:
        return None
    far = np.eye(4)
    far[0, 3] = DISTRACTOR_OFFSET_M
    map_refs = [(0, i) for i in range(len(k00))] + [(1, ids[720])]
    map_poses = np.concatenate([far[None] @ k00.poses, k08.poses[[ids[720]]]])
    return _repeat("real KITTI 08 reverse loop", [k00, k08], map_refs, map_poses, [(1, ids[1500])],
                   k08.poses[[ids[1500]]], 1)


def real_cases(shared: Path) -> list[RealCase]:
    """Every real-frame case whose files are in ``shared`` (``../shared/data``)."""
    from oreos.datasets.factory import open_dataset

    cases = []
    seq00, seq08 = shared / "kitti" / "sequences" / "00", shared / "kitti" / "sequences" / "08"
    k00 = open_dataset(seq00) if seq00.is_dir() else None
    if k00 is not None:
        cases.append(RealCase("kitti00", "KITTI 00 (HDL-64E): map every other frame, queries the others",
                              alternate_split("real KITTI 00", k00)))
    if k00 is not None and seq08.is_dir():
        split = kitti08_loop_split(k00, open_dataset(seq08))
        if split is not None:
            cases.append(RealCase("kitti08-loop", "KITTI 08 (HDL-64E) frame 1500 against frame 720, driven the "
                                  "other way, among every KITTI 00 frame as distractors", split))
    mulran = shared / "mulran" / "KAIST03"
    if (mulran / "Scans").is_dir() and (mulran / "poses.txt").is_file():
        ds = open_dataset(mulran / "Scans", poses_file=mulran / "poses.txt")
        cases.append(RealCase("mulran-kaist03", "MulRan KAIST03 (Ouster OS1-64, seen through the models' HDL-64E "
                              "projection): map even keyframes, queries the odd ones",
                              alternate_split("real MulRan KAIST03", ds)))
    return cases
