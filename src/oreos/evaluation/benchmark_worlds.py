"""The benchmark's worlds: which simulated worlds, made how, split into map and queries how.

Every world is made by :func:`oreos.sim.sessions.simulate` with a fixed seed
that no training or validation run uses (training worlds 100-155, validation
200-201, test 300-301, the older evaluation worlds 0-1; the benchmark's own
are 900-902 for the full run, 910-912 for the quick one, 950-953 and 960-963 for the sensor families). A world folder
holds the simulator's ``simulation.json``; the benchmark records it with a
digest of the simulator (:func:`oreos.sim.version.simulator_digest`: its source
and the sensor presets), so a result names the simulator that made its data.

Splits (:func:`revisit_split`, :func:`session_split`): the map is every frame
of a first visit (one session) or of the first session (several), so a map
has thousands of places; the queries are frames of a later visit (at least
``exclude_s`` later, the Scan Context protocol's exclusion of recent frames)
or of a later session that have a map place within the positive radius,
spread evenly up to ``max_queries``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.datasets.sampling import nearest_within
from oreos.errors import ConfigError, DatasetError
from oreos.evaluation.protocols import EvalSplit
from oreos.sim.version import simulator_digest

log = logging.getLogger(__name__)

POSITIVE_RADIUS_M = 3.0
"""A retrieved place within this distance of the query is a true match (OverlapNet / OverlapTransformer use 3 m)."""
EXCLUDE_S = 30.0
"""A single-session query's map places are at least this much older (no match on the frames just driven)."""


@dataclass(frozen=True)
class WorldSpec:
    """One benchmark world: the arguments of :func:`oreos.sim.sessions.simulate` and the split."""

    name: str
    description: str
    trajectory: str
    seed: int
    sessions: int
    every: int
    change: float
    loop_length_m: float = 500.0
    loop_laps: int = 2
    density: float | None = None
    max_frames: int | None = None
    sensor: str = "hdl64"
    """The simulated LiDAR (``oreos benchmark --sensor``: the user's); the models see it through their own
    projection."""

    def simulate_kwargs(self) -> dict[str, Any]:
        from oreos.sim.trajectory import LoopSpec

        return dict(trajectory=self.trajectory, sessions=self.sessions, every=self.every, seed=self.seed,
                    change=self.change, loop_spec=LoopSpec(length_m=self.loop_length_m, laps=self.loop_laps),
                    density=self.density, max_frames=self.max_frames, sensor=self.sensor)


def queries_turned(spec: WorldSpec) -> bool:
    """Whether a world's queries are turned to random headings: only where its sensor sees all around (a limited
    field of view turned is no scan that sensor could make; its queries keep the heading they were driven at)."""
    from oreos.sensors.lookup import get_sensor

    return bool(get_sensor(spec.sensor).full_circle)


@dataclass(frozen=True)
class ModeSpec:
    """A benchmark run: its worlds and how many queries of each are evaluated."""

    name: str
    worlds: tuple[WorldSpec, ...]
    max_queries: int
    localize_queries: int
    """Queries per world and condition run through the whole localizer (ICP verification)."""
    localize_conditions: tuple[str, ...]
    pose_queries: int = 0
    """Queries per world and condition in the pose table (the true place given; FPFH + RANSAC among the rows)."""
    pose_conditions: tuple[str, ...] = ()
    rerank: int | None = None
    """Places re-ranked by the aligned correlation of ``w`` (None: the localizer's default, ``LocalizerConfig.rerank``)."""


MODES: dict[str, ModeSpec] = {
    "full": ModeSpec(
        name="full",
        worlds=(
            WorldSpec("kitti00", "the real KITTI 00 drive through a simulated town, one session: revisits of the "
                      "same drive (map: first visits)", "kitti00", 900, 1, 2, 0.0),
            WorldSpec("change", "a 1.2 km loop driven twice each way per session, two sessions with long-term change "
                      "0.5 and their own traffic (map: session 0, queries: session 1)", "loop", 901, 2, 2, 0.5,
                      loop_length_m=1200.0),
            WorldSpec("dense", "a dense town (object density 1.6: trees, parked cars, poles), 1 km loop, two "
                      "sessions with change 0.3", "loop", 902, 2, 2, 0.3, loop_length_m=1000.0, density=1.6),
        ),
        max_queries=400, localize_queries=100, localize_conditions=("clean", "drop30", "sector90", "rings_half",
                                                                     "noise3cm", "crop30"),
        pose_queries=30, pose_conditions=("clean", "rings_half", "crop30"),
    ),
    "quick": ModeSpec(
        name="quick",
        worlds=(
            WorldSpec("kitti00", "the real KITTI 00 drive (every 8th pose) through a simulated town, one session",
                      "kitti00", 910, 1, 8, 0.0),
            WorldSpec("change", "a 400 m loop, two sessions with change 0.5", "loop", 911, 2, 2, 0.5,
                      loop_length_m=400.0),
            WorldSpec("dense", "a dense town (density 1.6), 400 m loop, two sessions with change 0.3", "loop", 912, 2,
                      2, 0.3, loop_length_m=400.0, density=1.6),
        ),
        max_queries=100, localize_queries=20, localize_conditions=("clean", "sector90"),
        pose_queries=5, pose_conditions=("clean",),
    ),
}
"""``full``: maps of 1,000-2,000 places, 400 queries a world. ``quick``: a few hundred places, 100 queries (CI).
``sensors`` / ``sensors-quick``: one world a sensor family (:data:`SENSOR_FAMILIES`)."""

SENSOR_FAMILIES: tuple[tuple[str, str], ...] = (
    ("vlp16", "a 16-beam spinning LiDAR (Velodyne VLP-16, +-15 deg)"),
    ("os1-64", "a 64-beam Ouster OS1-64 (+-16.6 deg, 1024 columns)"),
    ("os0-64", "a wide-field Ouster OS0-64 (+-45 deg, 50 m)"),
    ("avia", "a limited-field Livox Avia (70 deg, non-repetitive rosette)"),
)
"""The sensor families of issue 28's benchmark: a 16-beam, an OS1-64, a wide-field and a limited-field LiDAR.
Each world is the same kind of town as the ``change`` world (two sessions with long-term change), simulated with
that sensor; the models see its scans through their own projection (as ``oreos build-map --sensor`` gives them)."""


def _sensor_mode(name: str, first_seed: int, loop_m: float, max_queries: int, localize_queries: int,
                 localize_conditions: tuple[str, ...]) -> ModeSpec:
    worlds = tuple(WorldSpec(sensor, f"{what}: a {loop_m:.0f} m loop driven twice each way per session, two sessions "
                             "with long-term change 0.3 (map: session 0, queries: session 1)", "loop",
                             first_seed + i, 2, 2, 0.3, loop_length_m=loop_m, sensor=sensor)
                   for i, (sensor, what) in enumerate(SENSOR_FAMILIES))
    return ModeSpec(name=name, worlds=worlds, max_queries=max_queries, localize_queries=localize_queries,
                    localize_conditions=localize_conditions)


MODES["sensors"] = _sensor_mode("sensors", 950, 400.0, 200, 30, ("clean", "sector90"))
MODES["sensors-quick"] = _sensor_mode("sensors-quick", 960, 200.0, 30, 5, ("clean",))


def _world_record(spec: WorldSpec) -> dict[str, Any]:
    rec = asdict(spec)
    if spec.sensor == "hdl64":  # as worlds were recorded before the sensor could be chosen: they are reused
        del rec["sensor"]
    return {"spec": rec, "simulator_sha256": simulator_digest()}


def ensure_world(spec: WorldSpec, root: Path, *, workers: int = 2,
                 progress: Callable[[int, int], None] | None = None) -> tuple[Path, dict[str, Any]]:
    """The folder of ``spec``'s world under ``root``, simulated unless an identical one is there.

    A world is reused only when its ``benchmark_world.json`` records the same
    spec and the same simulator digest; otherwise it is simulated again, the
    record written into the new root with it. A world folder holding anything
    oreos did not write there is refused before anything is touched.
    """
    from oreos.sim.sessions import simulate
    from oreos.storage.outputs import check_output

    path = root / spec.name
    record = _world_record(spec)
    rec_path = path / "benchmark_world.json"
    if rec_path.is_file():
        try:
            have = json.loads(rec_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            have = None
        if have == record:
            log.info("world %s: reusing %s", spec.name, path)
            return path, _read_sim_info(path, record)
    check_output(path, "sim", option="--data")
    log.info("world %s: simulating into %s (seed %d)", spec.name, path, spec.seed)
    simulate(path, workers=workers, progress=progress, records={rec_path.name: record}, **spec.simulate_kwargs())
    return path, _read_sim_info(path, record)


def check_world_folders(mode: str, root: Path) -> None:
    """OutputError unless every world folder of ``mode`` under ``root`` is new, empty or a simulated root
    (before any work: a folder holding a user's files is refused, never emptied)."""
    from oreos.storage.outputs import check_output

    spec = MODES.get(mode)
    for w in spec.worlds if spec is not None else ():
        check_output(Path(root) / w.name, "sim", option="--data")


def _read_sim_info(path: Path, record: dict[str, Any]) -> dict[str, Any]:
    try:
        sim = json.loads((path / "simulation.json").read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: no readable simulation.json ({exc})") from None
    return {**record, "oreos_version": sim.get("oreos_version"), "frames": sim.get("frames"),
            "world": sim.get("world")}


def _even(selected: np.ndarray, max_queries: int | None) -> np.ndarray:
    if max_queries is not None and len(selected) > max_queries:
        selected = selected[np.unique(np.linspace(0, len(selected) - 1, max_queries).round().astype(np.int64))]
    return selected


def revisit_split(ds: ScanDataset, *, radius_m: float = POSITIVE_RADIUS_M, exclude_s: float = EXCLUDE_S,
                  max_queries: int | None = None, name: str | None = None) -> EvalSplit:
    """One drive: queries are frames that revisit a place seen at least ``exclude_s`` before; the map is the rest.

    A frame is a revisit when some frame at least ``exclude_s`` older lies
    within ``radius_m``. Every non-revisit frame is a map place, so each
    query's true matches are in the map.
    """
    if ds.poses is None or ds.times_s is None:
        raise DatasetError(f"dataset {ds.name!r} needs poses and times for a revisit split")
    xy = ds.poses[:, :2, 3]
    t = np.asarray(ds.times_s, dtype=np.float64)
    revisit = np.zeros(len(ds), dtype=bool)
    for i in range(len(ds)):
        older = t <= t[i] - exclude_s
        if older.any():
            d = np.hypot(*(xy[older] - xy[i]).T)
            revisit[i] = bool((d <= radius_m).any())
    map_idx = np.flatnonzero(~revisit)
    cand = np.flatnonzero(revisit)
    has = cand[nearest_within(xy[cand], xy[map_idx], radius_m) >= 0] if len(cand) else cand
    sel = _even(has, max_queries)
    if len(sel) == 0:
        raise DatasetError(f"{ds.name!r}: no revisit within {radius_m} m after {exclude_s} s")
    return EvalSplit(name=name or ds.name, datasets=[ds], map_refs=[(0, int(i)) for i in map_idx],
                     query_refs=[(0, int(i)) for i in sel], map_poses=ds.poses[map_idx],
                     query_poses=ds.poses[sel], candidate_queries=int(revisit.sum()), selected_queries=len(has))


def session_split(datasets: list[ScanDataset], *, radius_m: float = POSITIVE_RADIUS_M,
                  max_queries: int | None = None, name: str | None = None) -> EvalSplit:
    """Several sessions of one world: session 0 is the map, the later sessions' frames with a match are queries."""
    if len(datasets) < 2:
        raise ConfigError("a session split needs at least two sessions")
    for ds in datasets:
        if ds.poses is None:
            raise DatasetError(f"dataset {ds.name!r} has no poses")
    map_ds = datasets[0]
    map_xy = map_ds.poses[:, :2, 3]
    refs = [(d, i) for d in range(1, len(datasets)) for i in range(len(datasets[d]))]
    poses = np.stack([datasets[d].poses[i] for d, i in refs])
    has = np.flatnonzero(nearest_within(poses[:, :2, 3], map_xy, radius_m) >= 0)
    sel = _even(has, max_queries)
    if len(sel) == 0:
        raise DatasetError(f"{name or map_ds.name!r}: no query has a map place within {radius_m} m")
    return EvalSplit(name=name or map_ds.name, datasets=list(datasets), map_refs=[(0, i) for i in range(len(map_ds))],
                     query_refs=[refs[i] for i in sel], map_poses=map_ds.poses, query_poses=poses[sel],
                     candidate_queries=len(refs), selected_queries=len(has))


def world_split(path: Path, *, max_queries: int | None, name: str) -> EvalSplit:
    """The benchmark split of a simulated world folder (one session: revisits; several: sessions)."""
    from oreos.training.data import open_world

    datasets = open_world(path)
    if len(datasets) == 1:
        return revisit_split(datasets[0], max_queries=max_queries, name=name)
    return session_split(datasets, max_queries=max_queries, name=name)
