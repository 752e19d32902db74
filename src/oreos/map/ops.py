"""Maps that grow: add a session to a map, merge two maps, remove a session, rebuild the index.

None of these describes a scan again (but the new session's): the new map is
composed from the places of existing maps, streamed from their files in
chunks (memory bounded whatever the maps' sizes), written whole or not at all
through :func:`oreos.storage.outputs.output_dir` (the path may be the source map's own
folder: the new folder is built beside it and swapped in atomically), and
every array hashed while it is written. The search index is updated, not
retrained: new places are added to a trained IVF index
(:meth:`~oreos.map.index.DescriptorIndex.extended`), a merged or thinned map
re-fills the first map's trained index (:meth:`~oreos.map.index.DescriptorIndex.rebuilt`). The spectra of
``w`` (:mod:`oreos.map.spectra`) and the clouds' normals (:mod:`oreos.map.normals`) follow their scans; a map made
before them gets them computed, so any of
these operations (``oreos map index MAP`` the cheapest) brings an older map to the current layout.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError, MapError
from oreos.map.describe import same_model
from oreos.map.folder import save_index
from oreos.map.index import DescriptorIndex
from oreos.map.manifest import write_manifest
from oreos.map.place_map import PlaceMap
from oreos.map.normals import NORMALS_ARRAY, NORMALS_DTYPE, NORMALS_NEIGHBORS, normals_chunks
from oreos.map.spectra import SPECTRA_ARRAY, SPECTRA_DTYPE, has_azimuth, spectra_shape, w_spectra
from oreos.map.store import write_array
from oreos.sensors.file import sensor_record

log = logging.getLogger(__name__)

ROWS_PER_CHUNK = 50_000
SPECTRA_ROWS_PER_CHUNK = 2_000
"""Spectra are copied or computed this many scans at a time (oreos-eq: 58 MB)."""


@dataclass(frozen=True)
class Part:
    """Places ``places`` of map ``source``, their session ids mapped through ``session_map``, their poses moved by
    ``transform`` (a 4x4 applied on the left: the source's world in the new map's) where one is given."""

    source: PlaceMap
    places: np.ndarray
    session_map: dict[int, int]
    transform: np.ndarray | None = None

    def poses(self) -> Iterator[np.ndarray]:
        for chunk in _take(self.source.poses, self.places):
            yield chunk if self.transform is None else self.transform @ chunk


def _take(arr: Any, rows: np.ndarray) -> Iterator[np.ndarray]:
    for a in range(0, len(rows), ROWS_PER_CHUNK):
        chunk = rows[a:a + ROWS_PER_CHUNK]
        if len(chunk) and chunk[-1] - chunk[0] == len(chunk) - 1 and (np.diff(chunk) == 1).all():
            yield np.asarray(arr[int(chunk[0]):int(chunk[-1]) + 1])
        else:
            yield np.asarray(arr[chunk])


def _spectra(pm: PlaceMap, scans: np.ndarray) -> Iterator[np.ndarray]:
    """The spectra of ``w`` of ``pm``'s scans ``scans``: its stored ones, or computed (a map of layout 1-2)."""
    step = SPECTRA_ROWS_PER_CHUNK
    for a in range(0, len(scans), step):
        rows = scans[a:a + step]
        yield np.asarray(pm.w_rfft[rows]) if pm.w_rfft is not None else w_spectra(np.asarray(pm.w[rows]))


def _runs(scans: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``(first, last + 1)`` of consecutive scan indices."""
    if len(scans) == 0:
        return []
    breaks = np.flatnonzero(np.diff(scans) != 1) + 1
    return [(int(r[0]), int(r[-1]) + 1) for r in np.split(scans, breaks)]


def compose(path: Path | str, parts: Sequence[Part], sessions: list[dict[str, Any]], *,
            index: Callable[[np.ndarray], DescriptorIndex], info: dict[str, Any], force: bool = False) -> Path:
    """Write the map made of ``parts`` (in order) to ``path``; ``index(v)`` gives its search index."""
    from oreos.storage.outputs import output_dir

    first = parts[0].source
    for p in parts[1:]:
        check_compatible(first, p.source)
    n = sum(len(p.places) for p in parts)
    if n == 0:
        raise MapError("the new map would hold no places; a map needs at least one")
    scans, place_scan, offsets = [], [], [np.zeros(1, np.int64)]
    scan_base = 0
    for p in parts:
        s_of = np.asarray(p.source.scan_of(p.places), dtype=np.int64)
        uniq = np.unique(s_of)
        scans.append(uniq)
        place_scan.append(scan_base + np.searchsorted(uniq, s_of))
        off = np.asarray(p.source.cloud_offsets)
        offsets.append(offsets[-1][-1] + np.cumsum(off[uniq + 1] - off[uniq]))
        scan_base += len(uniq)
    all_place_scan = np.concatenate(place_scan)
    identity = bool((all_place_scan == np.arange(n)).all())
    cloud_offsets = np.concatenate(offsets)
    w_shape = tuple(first.w.shape[1:])
    session_parts = [np.vectorize(lambda s, m=p.session_map: m[int(s)], otypes=[np.int32])(
        np.asarray(p.source.session_ids()[p.places])) if len(p.places) else np.zeros(0, np.int32) for p in parts]

    def clouds(p: Part, uniq: np.ndarray, normals: bool = False) -> Iterator[np.ndarray]:
        """The clouds of scans ``uniq`` of ``p`` (``normals``: their normals, stored or computed)."""
        off = np.asarray(p.source.cloud_offsets)
        rows = p.source.cloud_normals if normals else p.source.cloud_cm
        if normals and (rows is None or p.source.normals_neighbors != NORMALS_NEIGHBORS):
            yield from normals_chunks(p.source.cloud_cm, off, uniq)  # a map made before layout 4
            return
        for a, b in _runs(uniq):
            lo, hi = int(off[a]), int(off[b])
            for c in range(lo, hi, 8 * ROWS_PER_CHUNK):
                yield np.asarray(rows[c:min(hi, c + 8 * ROWS_PER_CHUNK)])

    with output_dir(path, "map", force=force) as tmp:
        arrays = {
            "poses": write_array(tmp / "poses.npy", [c for p in parts for c in p.poses()], np.float64, (n, 4, 4)),
            "frame_ids": write_array(tmp / "frame_ids.npy",
                                     [c for p in parts for c in _take(p.source.frame_ids, p.places)], np.int64, (n,)),
            "v": write_array(tmp / "v.npy", [c for p in parts for c in _take(p.source.v, p.places)], np.float32,
                             (n, first.v.shape[1])),
            "w": write_array(tmp / "w.npy", [c for p, u in zip(parts, scans) for c in _take(p.source.w, u)],
                             np.float16, (scan_base, *w_shape)),
            "cloud_offsets": write_array(tmp / "cloud_offsets.npy", [cloud_offsets], np.int64, (scan_base + 1,)),
            "cloud_cm": write_array(tmp / "cloud_cm.npy", [c for p, u in zip(parts, scans) for c in clouds(p, u)],
                                    np.int16, (int(cloud_offsets[-1]), 3)),
            "session": write_array(tmp / "session.npy", session_parts, np.int32, (n,)),
        }
        if not identity:
            arrays["place_scan"] = write_array(tmp / "place_scan.npy", [all_place_scan], np.int64, (n,))
        if has_azimuth((scan_base, *w_shape)):  # w's spectra: copied where a part has them, else computed
            arrays[SPECTRA_ARRAY] = write_array(
                tmp / f"{SPECTRA_ARRAY}.npy", [c for p, u in zip(parts, scans) for c in _spectra(p.source, u)],
                SPECTRA_DTYPE, spectra_shape((scan_base, *w_shape)))
        arrays[NORMALS_ARRAY] = write_array(  # the clouds' covariances: copied where a part has them, else computed
            tmp / f"{NORMALS_ARRAY}.npy", [c for p, u in zip(parts, scans) for c in clouds(p, u, normals=True)],
            NORMALS_DTYPE, (int(cloud_offsets[-1]), 3))
        entry = save_index(index(np.load(tmp / "v.npy", mmap_mode="r")), tmp)
        counts = np.bincount(np.concatenate(session_parts), minlength=max(s["id"] for s in sessions) + 1)
        sessions = [{**s, "num_places": int(counts[s["id"]])} for s in sessions if counts[s["id"]] > 0]
        write_manifest(tmp, num_places=n, sensor=sensor_record(first.sensor), model=first.model,
                       cloud_voxel_m=first.cloud_voxel_m, arrays=arrays, sessions=sessions, index=entry, build=info,
                       model_input=sensor_record(first.input_sensor), normals_neighbors=NORMALS_NEIGHBORS)
    return Path(path)


def check_compatible(a: PlaceMap, b: PlaceMap) -> None:
    """MapError unless places of ``b`` can join ``a``: same model, sensor, cloud voxel and descriptor shapes."""
    where = f"{b.path or 'the second map'}"
    if not same_model(a.model, b.model):
        raise MapError(f"{where}: built with another model ({b.model.get('arch')} "
                       f"{str(b.model.get('weights_sha256'))[:18]}...) than {a.path or 'the map'}; maps of different "
                       "models cannot be merged (their descriptors are not comparable)")
    if sensor_record(a.sensor) != sensor_record(b.sensor):
        raise MapError(f"{where}: sensor {b.sensor.name!r}, the map's is {a.sensor.name!r}")
    if sensor_record(a.input_sensor) != sensor_record(b.input_sensor):
        raise MapError(f"{where}: the model reads its scans through {b.input_sensor.name!r}, the map's through "
                       f"{a.input_sensor.name!r}")
    if a.cloud_voxel_m != b.cloud_voxel_m or a.v.shape[1:] != b.v.shape[1:] or a.w.shape[1:] != b.w.shape[1:]:
        raise MapError(f"{where}: other cloud voxel or descriptor shapes than {a.path or 'the map'}")


def _whole(pm: PlaceMap, offset: int = 0, transform: np.ndarray | None = None) -> Part:
    return Part(pm, np.arange(len(pm), dtype=np.int64), {int(s["id"]): int(s["id"]) + offset for s in pm.sessions},
                transform)


def _info(base: PlaceMap, what: str) -> dict[str, Any]:
    info = {k: v for k, v in base.info.items() if k != "path"}
    history = list(info.get("history", []))
    history.append({"what": what, "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    return {**info, "history": history}


def add_session(map_dir: Path | str, new: PlaceMap, *, name: str | None = None) -> Path:
    """Add the places of ``new`` (built with the map's model, e.g. by :meth:`PlaceMap.build`) to the map at
    ``map_dir`` as a new session; the old places are copied, not described again; the index is extended."""
    base = PlaceMap.load(map_dir)
    check_compatible(base, new)
    sid = max(int(s["id"]) for s in base.sessions) + 1
    session = {**new.sessions[0], "id": sid, "name": name or new.sessions[0]["name"],
               "added_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    n_old = len(base)
    old_index = base.index()
    return compose(map_dir, [_whole(base), Part(new, np.arange(len(new)), {0: sid})], [*base.sessions, session],
                   index=lambda v: old_index.extended(v, n_old), info=_info(base, f"added session {sid} ({session['name']})"))


def merge_maps(a_dir: Path | str, b_dir: Path | str, out: Path | str, *, force: bool = False,
               same_frame: bool = False, transform: np.ndarray | None = None) -> Path:
    """A new map at ``out`` holding the places of both maps (``b``'s sessions renumbered after ``a``'s), in
    ``a``'s world frame; ``a``'s trained index is refilled with all places.

    The maps must record one world frame (:mod:`oreos.map.frames`), or ``same_frame`` says they are one, or
    ``transform`` (4x4, ``b``'s world in ``a``'s) moves ``b``'s poses into ``a``'s frame.
    """
    from oreos.map.frames import check_same_frame

    if same_frame and transform is not None:
        raise ConfigError("give --same-frame (the maps share a world frame) or --transform (B's world in A's), not both")
    a, b = PlaceMap.load(a_dir), PlaceMap.load(b_dir)
    check_compatible(a, b)  # another model or sensor is told first: no flag makes those mergeable
    if not same_frame and transform is None:
        check_same_frame(a.info, b.info, a_dir, b_dir)
    offset = max(int(s["id"]) for s in a.sessions) + 1
    b_sessions = [{**s, "id": int(s["id"]) + offset} for s in b.sessions]
    a_index = a.index()
    what = f"merged with {b_dir}" + ("" if transform is None else
                                     f", its poses moved by {np.round(transform, 9).tolist()}")
    return compose(out, [_whole(a), _whole(b, offset, transform)], [*a.sessions, *b_sessions],
                   index=a_index.rebuilt, info=_info(a, what), force=force)


def remove_session(map_dir: Path | str, session_id: int) -> Path:
    """The map without the places of session ``session_id`` (written over it, atomically)."""
    base = PlaceMap.load(map_dir)
    ids = {int(s["id"]) for s in base.sessions}
    if session_id not in ids:
        raise MapError(f"{map_dir}: has no session {session_id} (sessions: {', '.join(map(str, sorted(ids)))})")
    if len(ids) == 1:
        raise MapError(f"{map_dir}: session {session_id} is its only one; a map needs at least one place")
    keep = np.flatnonzero(base.session_ids() != session_id)
    base_index = base.index()
    part = Part(base, keep, {i: i for i in ids})
    return compose(map_dir, [part], [s for s in base.sessions if int(s["id"]) != session_id],
                   index=base_index.rebuilt, info=_info(base, f"removed session {session_id}"))


def reindex(map_dir: Path | str, kind: str = "auto", **kwargs: Any) -> Path:
    """Rebuild the map's search index (``exact``, ``ivf`` trained on its descriptors, ``hnsw``) and save it."""
    base = PlaceMap.load(map_dir)
    return compose(map_dir, [_whole(base)], list(base.sessions), index=lambda v: DescriptorIndex(v, kind, **kwargs),
                   info=_info(base, f"index rebuilt ({kind})"))
