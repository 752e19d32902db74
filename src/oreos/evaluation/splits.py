"""The paper's map / query split (:func:`make_split`) and the protocol's numbers (:class:`ProtocolConfig`).

One KITTI-style sequence: map = the first ``map_split_s`` seconds (170 s),
queries = the rest; several sessions: the first is the map, the others are
queries. Queries keep only frames with a map place within
``positive_radius_m`` and are then thinned to at least ``query_spacing_m``
(3 m) apart, in sequence order.

When no frame is left as a query, the error says why with the numbers: how
many frames, which times, and which ``--map-split`` would give queries with a
map place (:func:`suggest_map_split`), or how far apart the sessions lie.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.datasets.sampling import nearest_within, sample_by_distance, split_by_time
from oreos.errors import ConfigError, DatasetError
from oreos.evaluation.demo_protocol import DEMO_PLACE_RADIUS_M, DEMO_POSE_TOL_DEG, DEMO_POSE_TOL_M


@dataclass(frozen=True)
class ProtocolConfig:
    map_split_s: float = 170.0
    query_spacing_m: float = 3.0
    positive_radius_m: float = 1.5
    yaw_tol_deg: float = 2.5
    rotations_deg: tuple[float, ...] = tuple(float(a) for a in range(0, 181, 10))
    max_k: int = 25
    max_queries: int | None = None
    """Keep at most this many queries (evenly spread over the selected ones)."""
    map_spacing_m: float = 0.0
    """Thin the map places to at least this far apart (0: every map frame)."""
    demo_place_radius_m: float = DEMO_PLACE_RADIUS_M
    """``oreos demo``'s place criterion: a top-1 place within this is right (the paper's is 1.5 m). ICP also runs
    for a top-1 place this close, so the demo's pose criterion can be counted on the same queries."""
    demo_pose_tol_m: float = DEMO_POSE_TOL_M
    demo_pose_tol_deg: float = DEMO_POSE_TOL_DEG
    """``oreos demo``'s pose criterion: the pose after ICP within 1 m and 5 deg of the truth."""

    def __post_init__(self) -> None:
        if self.positive_radius_m <= 0 or self.yaw_tol_deg <= 0 or self.query_spacing_m < 0:
            raise ConfigError("positive radius and yaw tolerance must be > 0, query spacing >= 0")
        if self.max_k < 1 or not self.rotations_deg:
            raise ConfigError("max_k must be >= 1 and rotations_deg non-empty")
        if self.max_queries is not None and self.max_queries < 1:
            raise ConfigError(f"max_queries must be >= 1, got {self.max_queries}")
        if self.demo_place_radius_m <= 0 or self.demo_pose_tol_m <= 0 or self.demo_pose_tol_deg <= 0:
            raise ConfigError("the demo's place radius and pose tolerances must be > 0")

    @property
    def icp_radius_m(self) -> float:
        """ICP runs for a top-1 place within this of the query (the wider of the two place criteria)."""
        return max(self.positive_radius_m, self.demo_place_radius_m)


@dataclass
class EvalSplit:
    """Map places and queries drawn from one or more datasets sharing a world frame."""

    name: str
    datasets: list[ScanDataset]
    map_refs: list[tuple[int, int]]
    """(dataset number, frame index) of every map place."""
    query_refs: list[tuple[int, int]]
    map_poses: np.ndarray
    """(M, 4, 4) world poses of the map places."""
    query_poses: np.ndarray
    """(Q, 4, 4) world poses of the queries."""
    candidate_queries: int = 0
    """Query frames before the 1.5 m / 3 m selection (for the report)."""
    selected_queries: int = 0
    """Queries after the 1.5 m / 3 m selection, before ``max_queries`` thinned them."""

    def read(self, ref: tuple[int, int]) -> np.ndarray:
        return self.datasets[ref[0]].read_points(ref[1])


def even_subset(selected: np.ndarray, max_queries: int | None) -> np.ndarray:
    """At most ``max_queries`` of ``selected``, evenly spread (first and last kept)."""
    if max_queries is not None and len(selected) > max_queries:
        selected = selected[np.unique(np.linspace(0, len(selected) - 1, max_queries).round().astype(np.int64))]
    return selected


def select_queries(
    query_xy: np.ndarray,
    map_xy: np.ndarray,
    *,
    spacing_m: float,
    radius_m: float,
    max_queries: int | None = None,
) -> np.ndarray:
    """Indices (into ``query_xy``, in order) of the evaluated queries.

    Keep the candidates with a map place within ``radius_m``, thin them
    greedily in sequence order to at least ``spacing_m`` apart, then keep at
    most ``max_queries`` evenly spread ones.
    """
    if len(query_xy) == 0 or len(map_xy) == 0:
        return np.zeros(0, dtype=np.int64)
    has_match = np.flatnonzero(nearest_within(query_xy, map_xy, radius_m) >= 0)
    kept = sample_by_distance(query_xy, spacing_m, candidates=has_match)
    return even_subset(kept, max_queries)


@dataclass(frozen=True)
class SplitHint:
    """A ``--map-split`` that leaves queries with a map place, and what it gives."""

    split_s: float
    queries: int
    map_places: int


def suggest_map_split(times_s: np.ndarray, xy: np.ndarray, config: ProtocolConfig,
                      max_tries: int = 100) -> SplitHint | None:
    """The split (seconds from the first frame) giving the most queries, ties to the longest map; None if none does.

    The candidates are the midpoints between consecutive distinct frame times (at most ``max_tries``,
    evenly spread over them).
    """
    t = np.asarray(times_s, dtype=np.float64)
    rel = t - t.min() if len(t) else t
    distinct = np.unique(rel)
    if len(distinct) < 2:
        return None
    pick = np.unique(np.linspace(0, len(distinct) - 2, min(max_tries, len(distinct) - 1)).round().astype(np.int64))
    best: SplitHint | None = None
    for lo, hi in zip(distinct[pick], distinct[pick + 1]):
        cut = _short_between(float(lo), float(hi))
        m, q = rel < cut, rel >= cut
        n = len(select_queries(xy[q], xy[m], spacing_m=config.query_spacing_m, radius_m=config.positive_radius_m))
        if n > 0 and (best is None or n >= best.queries):
            best = SplitHint(float(cut), n, int(m.sum()))
    return best


def _short_between(lo: float, hi: float) -> float:
    """The shortest decimal in ``(lo, hi]`` near their midpoint (a split a user can type: frames before it are map)."""
    mid = 0.5 * (lo + hi)
    for digits in range(0, 7):
        v = round(mid, digits)
        if lo < v <= hi:
            return v
    return hi


def _no_query_message(name: str, datasets: Sequence[ScanDataset], config: ProtocolConfig,
                      cand_poses: np.ndarray, map_poses: np.ndarray) -> str:
    head = f"{name!r}: no query has a map place within {config.positive_radius_m:g} m"
    if len(datasets) == 1:
        ds = datasets[0]
        rel = np.asarray(ds.times_s, dtype=np.float64) - float(np.min(ds.times_s))
        n_map = int((rel < config.map_split_s).sum())
        what = (f"{len(ds)} frames at {rel.min():.1f}-{rel.max():.1f} s, {n_map} of them in the first "
                f"--map-split {config.map_split_s:g} s (the map) and {len(ds) - n_map} left as queries")
        hint = suggest_map_split(ds.times_s, ds.poses[:, :2, 3], config)
        if hint is None:
            fix = (f"no --map-split gives a query within {config.positive_radius_m:g} m of an earlier frame: "
                   "these frames never revisit a place (a revisit sequence such as the whole KITTI 00 is needed, "
                   "e.g. oreos simulate --trajectory kitti00)")
        else:
            fix = (f"--map-split {hint.split_s:g} gives {hint.queries} "
                   f"quer{'y' if hint.queries == 1 else 'ies'} with a map place ({hint.map_places} map frames), "
                   "the most any split gives")
        return f"{head}: {what}; {fix}"
    gap = ""
    if len(cand_poses) and len(map_poses):
        d2 = ((cand_poses[:, None, :2, 3] - map_poses[None, :, :2, 3]) ** 2).sum(axis=2)
        gap = f"; the closest query frame lies {float(np.sqrt(d2.min())):.1f} m from a map place (one world frame?)"
    return (f"{head} ({len(cand_poses)} candidate query frames in sessions 2..{len(datasets)}, "
            f"{len(map_poses)} map places in the first session{gap})")


def make_split(datasets: Sequence[ScanDataset], config: ProtocolConfig, name: str | None = None) -> EvalSplit:
    """The map / query split of the paper for one sequence or several sessions."""
    if not datasets:
        raise ConfigError("evaluation needs at least one dataset")
    for ds in datasets:
        if ds.poses is None:
            raise DatasetError(f"dataset {ds.name!r} has no ground-truth poses; evaluation needs them")
    if len(datasets) == 1:
        ds = datasets[0]
        if ds.times_s is None:
            raise DatasetError(f"dataset {ds.name!r} has no timestamps; cannot split the first {config.map_split_s} s off as the map")
        map_idx, query_idx = split_by_time(ds.times_s, config.map_split_s)
        map_refs = [(0, int(i)) for i in map_idx]
        cand_refs = [(0, int(i)) for i in query_idx]
    else:
        map_refs = [(0, i) for i in range(len(datasets[0]))]
        cand_refs = [(d, i) for d in range(1, len(datasets)) for i in range(len(datasets[d]))]
    if not map_refs:
        raise DatasetError(f"{datasets[0].name!r}: no map frames")
    map_poses = np.stack([datasets[d].poses[i] for d, i in map_refs])
    if config.map_spacing_m > 0:
        keep = sample_by_distance(map_poses[:, :2, 3], config.map_spacing_m)
        map_refs = [map_refs[i] for i in keep]
        map_poses = map_poses[keep]
    cand_poses = (np.stack([datasets[d].poses[i] for d, i in cand_refs]) if cand_refs
                  else np.zeros((0, 4, 4)))
    all_sel = select_queries(
        cand_poses[:, :2, 3], map_poses[:, :2, 3],
        spacing_m=config.query_spacing_m, radius_m=config.positive_radius_m,
    )
    sel = even_subset(all_sel, config.max_queries)
    if len(sel) == 0:
        raise DatasetError(_no_query_message(name or datasets[0].name, datasets, config, cand_poses, map_poses))
    return EvalSplit(
        name=name or "+".join(ds.name for ds in datasets),
        datasets=list(datasets),
        map_refs=map_refs,
        query_refs=[cand_refs[i] for i in sel],
        map_poses=map_poses,
        query_poses=cand_poses[sel],
        candidate_queries=len(cand_refs),
        selected_queries=len(all_sel),
    )
