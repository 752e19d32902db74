"""The place map: what a localizer needs to know about the places it has seen.

Per place: the 2-D/4x4 pose in the map's world frame (LiDAR frame, z up), the
place descriptor ``v``, the orientation descriptor ``w`` (float16) and a
downsampled point cloud for the metric refinement (voxel grid, centimetre
``int16`` coordinates in the place's sensor frame). Plus the sensor (the
user's LiDAR, preset or sensor file, whose scans the map holds and against
which queries are checked), the model's input projection (the range image the
model reads every scan through: the shipped models' own 64 x 900 HDL-64E
image), the model's identity (architecture, weights hash, config) and a
format version.

On disk a map is a folder::

    MAP/manifest.json     format, layout, sensor, model identity, sessions, index, arrays + SHA-256, build info
    MAP/poses.npy         (N, 4, 4) float64  T_world_sensor of each place
    MAP/frame_ids.npy     (N,) int64          frame number in the source dataset
    MAP/session.npy       (N,) int32          the session each place came from (layout 2)
    MAP/v.npy             (N, Dv) float32     place descriptors (L2-normalised)
    MAP/w.npy             (S, ...) float16    orientation descriptors, one a scan
    MAP/cloud_offsets.npy (S + 1,) int64      scan j's points are rows offsets[j]:offsets[j+1]
    MAP/cloud_cm.npy      (M, 3) int16        downsampled clouds, centimetres
    MAP/place_scan.npy    (N,) int64          optional: the scan of each place (absent: place i is scan i)
    MAP/w_rfft.npy        (S, C, F) complex64 spectra of w along azimuth, for re-ranking (layout 3; w with an
                                              azimuth axis only, F = cols // 2 + 1: :mod:`oreos.map.spectra`)
    MAP/cloud_normals.npy (M, 3) int16        the clouds' covariances for ICP, a normal a point (layout 4:
                                              :mod:`oreos.map.normals`)
    MAP/index.faiss       the search index over v (IVF / HNSW maps; exact search needs none)

written through :func:`oreos.storage.outputs.output_dir` (a crash mid-write leaves
the old map or none), each array hashed while it is written.
:meth:`PlaceMap.load` reads only the manifest and the arrays' headers (a
cheap check: format, layout, the manifest's own checksum, shapes, dtypes and
file sizes) and opens the arrays without reading them (:mod:`oreos.map.store`:
``v`` and the per-place arrays memory-mapped, ``w`` and the clouds read a few
rows at a time); ``verify=True`` (and
``oreos map verify``) also checks every file's SHA-256 and that poses and
descriptors are finite. Anything wrong is a :class:`~oreos.errors.MapError`
naming the file, at load or at the first use of a file changed since.

Search over ``v``: :class:`~oreos.map.index.DescriptorIndex`, saved with the
map and loaded, not rebuilt. Sessions, adding, merging and removing them:
:mod:`oreos.map.ops`.

This module holds the class, :class:`PlaceMap`; describing a dataset into a
map's arrays and the build record are :mod:`oreos.map.build`, writing and
opening the folder :mod:`oreos.map.folder`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import MapError
from oreos.map.build import build_record, describe_dataset, place_map_fields, plan_build
from oreos.map.describe import (  # noqa: F401 (re-exported: the names were first defined here)
    check_model_sensor,
    describe_images,
    image_fill,
    median_fit,
    model_identity,
    parse_frames,
    same_model,
    scan_fit,
    scan_to_input,
    select_frames,
)
from oreos.map.folder import check_model_matches, open_map_folder, write_map_folder  # noqa: F401 (re-exported)
from oreos.map.index import AUTO_APPROX_MIN_PLACES, INDEX_FILE, DescriptorIndex  # noqa: F401 (re-exported)
from oreos.map.manifest import ARRAY_DTYPES, CLOUD_SCALE_M, check_arrays  # noqa: F401 (CLOUD_SCALE_M re-exported)
from oreos.map.manifest import read_manifest as _read_manifest
from oreos.map.normals import NORMALS_ARRAY, decode_cloud
from oreos.map.spectra import spectra_shape
from oreos.map.store import FileGuard, fd_path, one_version
from oreos.sensors.presets import SensorPreset

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel

log = logging.getLogger(__name__)

ARRAYS: tuple[str, ...] = tuple(ARRAY_DTYPES)


# --------------------------------------------------------------------------- the map
@dataclass
class PlaceMap:
    """Places with poses, descriptors and clouds; see the module docstring.

    The arrays are numpy arrays (a map built in memory) or, for a loaded map,
    read-only memory maps (``poses``, ``frame_ids``, ``v``, ``cloud_offsets``,
    ``session``, ``place_scan``) and :class:`~oreos.map.store.Rows` read on
    demand (``w``, ``cloud_cm``; index them like arrays: ``pm.w[idx]``,
    ``np.asarray(pm.w)`` reads it all).
    """

    sensor: SensorPreset
    """The map's sensor: the LiDAR of its scans (queries are checked against it)."""
    model: dict[str, Any]
    """:func:`model_identity` of the model that described the places."""
    poses: Any
    frame_ids: Any
    v: Any
    w: Any
    cloud_offsets: Any
    cloud_cm: Any
    cloud_voxel_m: float = 0.75
    info: dict[str, Any] = field(default_factory=dict)
    """Build provenance (dataset, frames, spacing, timings)."""
    _index: DescriptorIndex | None = field(default=None, repr=False)
    session: Any = None
    """(N,) int32 session id of each place (None: one session, id 0)."""
    sessions: list[dict[str, Any]] = field(default_factory=list)
    """``{"id", "name", "num_places", ...}`` of each session, in the order they were added."""
    place_scan: Any = None
    """(N,) int64 scan (row of ``w`` and of the clouds) of each place; None: place i is scan i."""
    w_rfft: Any = None
    """(S, C, cols // 2 + 1) complex64 spectra of ``w`` (:mod:`oreos.map.spectra`); None: not stored (a map made
    before layout 3, or a ``w`` without an azimuth axis). A map built or saved in memory gets them at save."""
    index_entry: dict[str, Any] | None = None
    """The manifest's ``index`` entry of a loaded map (kind, parameters, file)."""
    path: Path | None = None
    _guards: list[FileGuard] = field(default_factory=list, repr=False)
    model_input: SensorPreset | None = None
    """The projection the model reads the scans through (None: :attr:`sensor`, as maps built before recorded
    the model's own sensor as the map's)."""
    cloud_normals: Any = None
    """(M, 3) int16 normals of the clouds' points, row for row with ``cloud_cm`` (:mod:`oreos.map.normals`):
    their covariances for ICP. None: not stored (a map made before layout 4; a map built in memory gets
    them at save)."""
    normals_neighbors: int | None = None
    """The ``num_neighbors`` the stored normals were made with."""

    def __post_init__(self) -> None:
        n = len(self.poses)
        scans = len(self.w) if self.place_scan is not None else n
        if not (len(self.frame_ids) == len(self.v) == n and len(self.w) == scans and len(self.cloud_offsets) == scans + 1
                and (self.session is None or len(self.session) == n)
                and (self.place_scan is None or len(self.place_scan) == n)
                and (self.w_rfft is None or tuple(self.w_rfft.shape) == spectra_shape(self.w.shape))
                and (self.cloud_normals is None or tuple(self.cloud_normals.shape) == tuple(self.cloud_cm.shape))):
            raise MapError(
                f"inconsistent map: {n} poses, {len(self.frame_ids)} frame ids, {len(self.v)} v, "
                f"{len(self.w)} w, {len(self.cloud_offsets)} cloud offsets"
            )
        if n == 0:
            raise MapError("a map needs at least one place")
        if not self.sessions:
            name = str(self.info.get("dataset_name") or self.info.get("dataset") or "session 0")
            self.sessions = [{"id": 0, "name": name, "num_places": n, "dataset": str(self.info.get("dataset", ""))}]
        if not self._guards:  # built in memory: everything is checked now (a loaded map: by verify)
            check_arrays(self._arrays(), "map")

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def input_sensor(self) -> SensorPreset:
        """The projection that makes the model's input from a scan's points."""
        return self.model_input or self.sensor

    def _arrays(self) -> dict[str, Any]:
        out = {name: getattr(self, name) for name in ARRAYS}
        out["session"] = self.session_ids()
        if self.place_scan is not None:
            out["place_scan"] = self.place_scan
        if self.w_rfft is not None:
            out["w_rfft"] = self.w_rfft
        if self.cloud_normals is not None and self.normals_neighbors is not None:
            out[NORMALS_ARRAY] = self.cloud_normals
        return out

    # ---------------------------------------------------------------- access
    def check_files(self) -> None:
        """MapError if a file of this loaded map changed since the load (truncated, rewritten); microseconds."""
        for guard in self._guards:
            guard.check()

    def scan_of(self, places: Any) -> Any:
        """The scan index (row of ``w`` and of the clouds) of place(s) ``places``."""
        return places if self.place_scan is None else self.place_scan[places]

    def w_of(self, places: np.ndarray) -> np.ndarray:
        """Orientation descriptors of the places ``places`` (read from disk for a loaded map)."""
        return np.asarray(self.w[np.asarray(self.scan_of(np.asarray(places, dtype=np.int64)))])

    def spectra_of(self, places: np.ndarray) -> np.ndarray | None:
        """The stored spectra of ``w`` of the places ``places`` (None: the map stores none)."""
        if self.w_rfft is None:
            return None
        return np.asarray(self.w_rfft[np.asarray(self.scan_of(np.asarray(places, dtype=np.int64)))])

    @property
    def w_places(self) -> Any:
        """``w`` indexable by place (what :func:`oreos.localization.retrieval.rerank` takes as ``w_map``)."""
        return self.w if self.place_scan is None else _ByPlace(self)

    def session_ids(self) -> np.ndarray:
        return np.zeros(len(self), np.int32) if self.session is None else np.asarray(self.session, dtype=np.int32)

    def _cloud_rows(self, i: int) -> tuple[int, int]:
        j = int(self.scan_of(int(i)))
        a, b = (int(x) for x in self.cloud_offsets[j:j + 2])
        if not 0 <= a <= b <= len(self.cloud_cm):
            raise MapError(f"{self.path or 'map'}: cloud_offsets of place {i} ({a}:{b}) lie outside the "
                           f"{len(self.cloud_cm)} cloud points; the map is corrupt, rebuild it")
        return a, b

    def cloud(self, i: int) -> np.ndarray:
        """The (n, 3) float32 downsampled cloud of place ``i`` in its sensor frame."""
        a, b = self._cloud_rows(i)
        return decode_cloud(self.cloud_cm[a:b])

    def normals(self, i: int, num_neighbors: int) -> np.ndarray | None:
        """The stored (n, 3) int16 normals of place ``i``'s cloud (:mod:`oreos.map.normals`), if the map holds
        them made with ``num_neighbors``; else None (its covariances are estimated then)."""
        if self.cloud_normals is None or self.normals_neighbors != num_neighbors:
            return None
        a, b = self._cloud_rows(i)
        return np.asarray(self.cloud_normals[a:b])

    def positions_xy(self) -> np.ndarray:
        return np.asarray(self.poses[:, :2, 3], dtype=np.float64).copy()

    def index(self, kind: str = "auto", **kwargs: Any) -> DescriptorIndex:
        """The kNN index over ``v``: the one saved with the map if it is of ``kind`` (or ``kind`` is auto),
        else built in memory (a new ``kind`` rebuilds it)."""
        if self._index is not None and (kind == "auto" or self._index.kind == kind) and not kwargs:
            return self._index
        entry = self.index_entry
        if (entry is not None and self.path is not None and not kwargs and kind in ("auto", entry["kind"])
                and (entry["kind"] == "exact" or entry.get("file"))):
            ipath = self.path / str(entry.get("file") or INDEX_FILE)
            guard = next((g for g in self._guards if g.path == ipath), None)  # the index file opened at load
            if guard is not None:
                guard.check()
            self._index = DescriptorIndex.open(ipath, self.v, entry, source=fd_path(guard) if guard else None)
        else:
            if self.path is not None and len(self) >= AUTO_APPROX_MIN_PLACES:
                log.info("%s: no saved %s index; building one in memory (`oreos map index` saves it)", self.path, kind)
            self._index = DescriptorIndex(self.v, kind, **kwargs)
        return self._index

    def search(self, v_query: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        return self.index().search(v_query, k)

    def nbytes(self) -> dict[str, int]:
        """Size of the stored arrays (on disk for a loaded map; not the prepared registration targets)."""
        return {name: int(arr.nbytes) for name, arr in self._arrays().items()}

    # ---------------------------------------------------------------- build
    @classmethod
    def build(
        cls,
        dataset: Any,
        model: DescriptorModel,
        *,
        every_m: float | None = 1.0,
        frames: str | Sequence[int] | None = None,
        sensor: str | SensorPreset | None = None,
        cloud_voxel_m: float = 0.75,
        cloud_max_range_m: float = 80.0,
        batch_size: int = 16,
        on_progress: Callable[[int, int], None] | None = None,
        model_input: SensorPreset | None = None,
    ) -> PlaceMap:
        """Describe the chosen frames of a dataset with poses (see :mod:`oreos.map.build`).

        ``frames``: frame numbers (a spec string, see :func:`parse_frames`, or
        a list); ``every_m``: keep a frame only if it is at least this far from
        every place kept before (``None`` or 0 keeps all). ``sensor`` defaults
        to the dataset's, then the model's: the LiDAR of the scans, any preset or sensor file. The model reads
        them through ``model_input``, by default its own projection
        (:func:`~oreos.map.describe.model_input_sensor`; :func:`~oreos.map.describe.sensor_rows_view` is the
        alternative measured in ``docs/cross_sensor.md``). ``on_progress(done, total)`` is called after each batch.
        """
        preset, positions = plan_build(dataset, model, sensor=sensor, frames=frames, every_m=every_m,
                                       cloud_voxel_m=cloud_voxel_m)
        if model_input is not None:
            check_model_sensor(model, model_input)
        model.eval()
        t0 = time.perf_counter()
        described = describe_dataset(dataset, model, preset, positions, cloud_voxel_m=cloud_voxel_m,
                                     cloud_max_range_m=cloud_max_range_m, batch_size=batch_size,
                                     on_progress=on_progress, model_input=model_input)
        elapsed = time.perf_counter() - t0
        info = build_record(dataset, frames=frames, every_m=every_m, cloud_max_range_m=cloud_max_range_m,
                            fits=described.fits, places=len(positions), elapsed_s=elapsed)
        log.info("described %d places in %.1f s (%.1f scans/s)", len(positions), elapsed, len(positions) / max(elapsed, 1e-9))
        return cls(**place_map_fields(dataset, model, preset, positions, v=described.v, w=described.w,
                                      clouds=described.clouds, cloud_voxel_m=cloud_voxel_m, info=info,
                                      model_input=model_input))

    # ---------------------------------------------------------------- save / load
    def save(self, path: str | Path, *, force: bool = False, index: str = "auto") -> Path:
        """Write the map folder whole or not at all, with its search index; an existing map at ``path``
        is replaced (it may be this map's own folder: the new one is written beside it and swapped in).

        ``index``: ``auto`` keeps the index this map has (or exact below
        :data:`~oreos.map.index.AUTO_APPROX_MIN_PLACES` places, else IVF
        trained on the map's descriptors), or ``exact`` / ``ivf`` / ``hnsw``.
        A path holding anything oreos did not make is refused, see
        :mod:`oreos.storage.outputs` (``force``: replace another kind of oreos output).
        """
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise MapError(f"{path}: exists and is not a folder; choose another --out")
        search = self._index
        if search is None and self.index_entry is not None and self.path is not None:
            search = self.index()  # the saved one, opened (not rebuilt)
        if search is not None and (search.kind != index if index != "auto" else
                                   search.kind == "exact" and len(self) >= AUTO_APPROX_MIN_PLACES):
            search = None  # another kind asked for, or an exact index in memory where auto wants IVF
        search = search or DescriptorIndex(self.v, index)
        arrays = self._arrays()
        return write_map_folder(path, arrays, search, sensor=self.sensor, model_input=self.model_input,
                                model=self.model,
                                cloud_voxel_m=self.cloud_voxel_m, sessions=self.sessions,
                                build={k: v for k, v in self.info.items() if k != "path"}, force=force,
                                normals_neighbors=self.normals_neighbors if NORMALS_ARRAY in arrays else None)

    @classmethod
    def read_manifest(cls, path: str | Path) -> dict[str, Any]:
        """The checked manifest of the map folder ``path`` (see :func:`oreos.map.manifest.read_manifest`)."""
        return _read_manifest(path)

    @classmethod
    def load(cls, path: str | Path, model: DescriptorModel | None = None, *, verify: bool = False) -> PlaceMap:
        """Open a map folder without reading its arrays: the manifest is checked (version, its own
        checksum, schema), every array's header against it and its file size (the cheap check), and,
        if given, the model. ``verify``: also the SHA-256 of every file and finite poses and
        descriptors (reads everything; ``oreos map verify``). See :func:`oreos.map.folder.open_map_folder`."""
        path = Path(path)
        return one_version(path, lambda: cls(**open_map_folder(path, cls.read_manifest(path), model, verify=verify)))


class _ByPlace:
    """``w`` of a map whose places share scans, indexable by place."""

    def __init__(self, pm: PlaceMap) -> None:
        self.pm = pm

    def __len__(self) -> int:
        return len(self.pm)

    def __getitem__(self, places: Any) -> np.ndarray:
        return self.pm.w_of(np.asarray(places, dtype=np.int64))

