"""A place map's folder: written whole with its search index and manifest, opened without reading its arrays.

What the folder holds is in :mod:`oreos.map.place_map`; the manifest's schema
and checks in :mod:`oreos.map.manifest`; how an array is opened, read and
verified in :mod:`oreos.map.store`. Here:

- :func:`write_map_folder`: a map's arrays, its index and its manifest,
  written through :func:`oreos.storage.outputs.output_dir` (whole or not at
  all; a path holding anything oreos did not make is refused), each array
  hashed while it is written;
- :func:`open_map_folder`: the fields of a loaded
  :class:`~oreos.map.place_map.PlaceMap` from its checked manifest: the
  arrays opened (headers and file sizes checked) but not read, the sensor
  read back from the manifest, ``verify`` for the full check;
- :func:`check_model_matches`: a model is the one the map was built with.

:meth:`PlaceMap.save <oreos.map.place_map.PlaceMap.save>` and
:meth:`PlaceMap.load <oreos.map.place_map.PlaceMap.load>` call these;
:mod:`oreos.map.ops` writes its composed maps' manifests and indexes the same way.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import MapError, OreosError
from oreos.map.describe import model_identity
from oreos.map.index import INDEX_FILE, DescriptorIndex
from oreos.map.manifest import ARRAY_DTYPES, MANIFEST, check_arrays, write_manifest
from oreos.map.normals import NORMALS_ARRAY, NORMALS_DTYPE, NORMALS_NEIGHBORS, normals_chunks
from oreos.map.spectra import SPECTRA_ARRAY, SPECTRA_DTYPE, has_azimuth, spectra_chunks, spectra_shape
from oreos.map.store import FileGuard, mapped, open_entry, sha256_file, verify_folder, write_array
from oreos.sensors.file import sensor_from_record, sensor_record
from oreos.sensors.presets import SensorPreset

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel

OPTIONAL_ARRAYS = ("session", "place_scan", "w_rfft", "cloud_normals")
"""Arrays a map folder may hold besides :data:`~oreos.map.manifest.ARRAY_DTYPES`'s."""


def save_index(search: DescriptorIndex, folder: Path) -> dict[str, Any]:
    """Save ``search`` into the map folder being written; its manifest entry (with the file's SHA-256)."""
    entry = search.save(folder / INDEX_FILE)
    if entry.get("file"):
        entry["sha256"] = sha256_file(folder / INDEX_FILE)
    return entry


def write_map_folder(path: Path, arrays: dict[str, np.ndarray], search: DescriptorIndex, *, sensor: SensorPreset,
                     model: dict[str, Any], cloud_voxel_m: float, sessions: list[dict[str, Any]],
                     build: dict[str, Any], force: bool = False, model_input: SensorPreset | None = None,
                     normals_neighbors: int | None = None) -> Path:
    """Write a map folder at ``path``: ``arrays`` (name -> array, in the order written), the index and the manifest;
    ``w``'s spectra (:mod:`oreos.map.spectra`) and the clouds' normals (:mod:`oreos.map.normals`, made with
    ``normals_neighbors`` where ``arrays`` holds them) are computed when ``arrays`` lacks them.

    An existing map at ``path`` is replaced (it may be the source of ``arrays``: the new folder is written beside
    it and swapped in); ``force`` replaces another kind of oreos output.
    """
    from oreos.storage.outputs import output_dir

    with output_dir(path, "map", force=force) as tmp:
        entries = {name: write_array(tmp / f"{name}.npy", [arr], arr.dtype, tuple(arr.shape))
                   for name, arr in arrays.items()}
        w = arrays["w"]
        if SPECTRA_ARRAY not in entries and has_azimuth(w.shape):  # a map made before layout 3: add them
            entries[SPECTRA_ARRAY] = write_array(tmp / f"{SPECTRA_ARRAY}.npy", spectra_chunks(w), SPECTRA_DTYPE,
                                                 spectra_shape(w.shape))
        if NORMALS_ARRAY not in entries or normals_neighbors is None:  # a map made before layout 4: add them
            cm = arrays["cloud_cm"]
            entries[NORMALS_ARRAY] = write_array(tmp / f"{NORMALS_ARRAY}.npy",
                                                 normals_chunks(cm, arrays["cloud_offsets"]), NORMALS_DTYPE,
                                                 tuple(cm.shape))
            normals_neighbors = NORMALS_NEIGHBORS
        write_manifest(tmp, num_places=len(arrays["poses"]), sensor=sensor_record(sensor), model=model,
                       cloud_voxel_m=cloud_voxel_m, arrays=entries, sessions=sessions, index=save_index(search, tmp),
                       build=build, model_input=None if model_input is None else sensor_record(model_input),
                       normals_neighbors=normals_neighbors)
    return path


def open_map_folder(path: Path, manifest: dict[str, Any], model: DescriptorModel | None = None, *,
                    verify: bool = False) -> dict[str, Any]:
    """The :class:`~oreos.map.place_map.PlaceMap` fields of the map folder ``path`` whose checked manifest is
    ``manifest``: no array is read (each one's header and file size are checked); ``model``, if given, must be
    the map's; ``verify`` also checks every file's SHA-256 and that poses and descriptors are finite."""
    if model is not None:
        check_model_matches(manifest, model, path)
    rows = {name: open_entry(path, entry) for name, entry in manifest["arrays"].items()
            if name in ARRAY_DTYPES or name in OPTIONAL_ARRAYS}
    guards: list[FileGuard] = list(rows.values())
    index_entry = manifest.get("index")
    if index_entry and index_entry.get("file"):
        ipath = path / index_entry["file"]
        if not ipath.is_file():
            raise MapError(f"{ipath}: missing from the map folder {path}; rebuild it with `oreos map index {path}`")
        guards.append(FileGuard(ipath))
    if verify:
        problems = verify_folder(path, manifest)
        if problems:
            raise MapError(problems[0] + "; rebuild the map")
        check_arrays(rows, str(path))
    sensor = _recorded_sensor(manifest["sensor"], path)
    # maps built before recorded the model's own sensor as the map's: their model input is the map's sensor
    model_input = _recorded_sensor(manifest["model_input"], path) if manifest.get("model_input") else None
    # the bulk, w and the clouds, is read a few rows at a time; the per-place arrays (136 bytes a place)
    # and v are memory-mapped: numpy arrays, their pages read when touched
    arrays: dict[str, Any] = {name: rows[name] if name in ("w", "cloud_cm") else mapped(rows[name])
                              for name in ARRAY_DTYPES}
    # so are w's spectra (re-ranking reads the candidates' rows) and the clouds' normals
    extra = {name: rows[name] if name in ("w_rfft", NORMALS_ARRAY) else mapped(rows[name])
             for name in OPTIONAL_ARRAYS if name in rows}
    neighbors = manifest["cloud"].get("normals_neighbors")
    return dict(sensor=sensor, model_input=model_input, model=manifest["model"],
                cloud_voxel_m=float(manifest["cloud"]["voxel_m"]), info=dict(manifest.get("build", {}), path=str(path)),
                session=extra.get("session"),
                sessions=list(manifest.get("sessions") or []), place_scan=extra.get("place_scan"),
                w_rfft=extra.get("w_rfft"), index_entry=index_entry, path=path, _guards=guards,
                cloud_normals=extra.get(NORMALS_ARRAY) if neighbors is not None else None,
                normals_neighbors=neighbors, **arrays)


def _recorded_sensor(record: dict[str, Any], path: Path) -> SensorPreset:
    """A sensor of the manifest (the map's, or its model input): a preset of the same image size, or rebuilt."""
    try:
        sensor = sensor_from_record(record, path / MANIFEST)
    except OreosError:
        raise MapError(f"{path / MANIFEST}: unknown sensor {record['name']!r}") from None
    if (sensor.rows, sensor.cols) != (record["rows"], record["cols"]):
        raise MapError(f"{path / MANIFEST}: sensor {sensor.name!r} is now {sensor.rows}x{sensor.cols}, "
                       f"the map was built for {record['rows']}x{record['cols']}")
    return sensor


def check_model_matches(manifest: dict[str, Any], model: DescriptorModel, path: Path | str) -> None:
    """MapError unless ``model`` is the model the map was built with."""
    want = manifest["model"]
    have = model_identity(model)
    if want.get("arch") != have["arch"]:
        raise MapError(f"{path}: the map was built with a {want.get('arch')!r} model, the given model is {have['arch']!r}")
    if want.get("weights_sha256") != have["weights_sha256"]:
        raise MapError(
            f"{path}: the map was built with other weights of {have['arch']!r} "
            f"(map {str(want.get('weights_sha256'))[:18]}..., given {have['weights_sha256'][:18]}...; "
            f"map weights source: {want.get('weights_source')}); rebuild the map or pass the same weights"
        )
