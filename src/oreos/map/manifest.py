"""The place map's ``manifest.json``: its schema, its own checksum, writing it, and the checks of its arrays.

:func:`read_manifest` checks, in this order: the folder and the file, the
JSON itself, ``format`` and ``format_version`` (an int, not a bool), the
manifest's own checksum ``manifest_sha256`` (the SHA-256 of its canonical
JSON without that field, see :func:`manifest_digest`), then every field's
type (:class:`Manifest`, strict: no text for numbers, no lists for tables),
that every array file is a bare name inside the map folder, and that the
arrays' shapes and dtypes fit ``num_places`` (at least one).
:func:`check_arrays` refuses NaN/inf poses or descriptors and cloud offsets
that do not index the clouds. Every failure is a
:class:`~oreos.errors.MapError` naming the file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from oreos import __version__
from oreos.storage.atomic import FORMAT_VERSION
from oreos.errors import MapError
from oreos.map.spectra import has_azimuth, spectra_shape
from oreos.storage.validation import FileName, Sha256, read_json, shown, validate

MAP_FORMAT = "oreos-place-map"
MANIFEST = "manifest.json"
DIGEST_FIELD = "manifest_sha256"
ARRAY_DTYPES: dict[str, str] = {"poses": "float64", "frame_ids": "int64", "v": "float32", "w": "float16",
                                "cloud_offsets": "int64", "cloud_cm": "int16"}
"""The map's arrays every map holds and their dtypes, in the order they are written."""
OPTIONAL_DTYPES: dict[str, str] = {"session": "int32", "place_scan": "int64", "w_rfft": "complex64",
                                   "cloud_normals": "int16"}
"""Arrays of layout 2 (:data:`MAP_LAYOUT`): each place's session id, and the scan (row of ``w`` and of the
clouds) each place uses when places share scans (absent: place i uses scan i); of layout 3: the spectra of
``w`` along azimuth for re-ranking (:mod:`oreos.map.spectra`; only a ``w`` with an azimuth axis has them); of layout 4: the clouds'
covariances for ICP, a normal a point (:mod:`oreos.map.normals`)."""
MAP_LAYOUT = 4
"""Layout 1: the six arrays, the index rebuilt at load. Layout 2: sessions, an optional place -> scan table
and a persistent search index (``index.faiss``); layout-1 maps still load (one session, an index in memory).
Layout 3: the spectra of ``w`` (``w_rfft``); maps of layouts 1-2 still load and re-rank without them, computing
them per query as before (``oreos map index MAP`` adds them). Layout 4: the covariances of the clouds
(``cloud_normals``); maps of layouts 1-3 estimate them at query time, as before."""
INDEX_KINDS = ("exact", "ivf", "hnsw")
CLOUD_SCALE_M = 0.01
"""Quantisation of stored clouds: 1 cm (int16 covers +-327 m)."""
WORLD_FRAME = "poses are T_world_sensor of the dataset's LiDAR frame, z up"

Count = Annotated[int, Field(ge=0, le=1 << 40)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
_STRICT = ConfigDict(strict=True, extra="allow")


class ArrayEntry(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")
    file: FileName
    sha256: Sha256
    shape: list[Count] = Field(max_length=8)
    dtype: str


class IndexEntry(BaseModel):
    model_config = ConfigDict(strict=True, extra="allow")
    kind: Literal["exact", "ivf", "hnsw"]
    file: FileName | None = None
    sha256: Sha256 | None = None
    size: Count | None = None


class SessionEntry(BaseModel):
    model_config = _STRICT
    id: Annotated[int, Field(ge=0, le=(1 << 31) - 1)]
    name: str
    num_places: Count


class SensorEntry(BaseModel):
    model_config = _STRICT
    name: str
    rows: Annotated[int, Field(ge=1, le=1 << 16)]
    cols: Annotated[int, Field(ge=1, le=1 << 16)]


class ModelEntry(BaseModel):
    model_config = _STRICT
    arch: str
    weights_sha256: Annotated[str, Field(min_length=1)]
    weights_source: str | None = None
    config: dict[str, Any] = Field(default_factory=dict)


class CloudEntry(BaseModel):
    model_config = _STRICT
    voxel_m: Positive
    scale_m: Positive
    normals_neighbors: Annotated[int, Field(ge=3, le=1 << 16)] | None = None


class BuildEntry(BaseModel):
    model_config = _STRICT
    median_image_fill: Annotated[float, Field(ge=0, le=1)] | None = None
    median_outside_fov: Annotated[float, Field(ge=0, le=1)] | None = None
    median_row_share: Annotated[float, Field(ge=0, le=1)] | None = None
    scans_per_s: Finite | None = None


class Manifest(BaseModel):
    """The fields of ``manifest.json`` oreos relies on (others are kept as they are)."""

    model_config = _STRICT
    format: Literal["oreos-place-map"]
    format_version: int
    num_places: Annotated[int, Field(ge=1, le=1 << 40)]
    sensor: SensorEntry
    """The map's sensor: the LiDAR of its scans, against which queries are checked."""
    model_input: SensorEntry | None = None
    """The projection the model reads the scans through (absent in maps built before: the map's sensor)."""
    model: ModelEntry
    cloud: CloudEntry
    arrays: dict[str, ArrayEntry]
    build: BuildEntry = Field(default_factory=BuildEntry)
    layout: Annotated[int, Field(ge=1, le=MAP_LAYOUT)] = 1
    sessions: list[SessionEntry] | None = None
    index: IndexEntry | None = None

    @model_validator(mode="after")
    def _arrays_fit(self) -> Manifest:
        missing = [a for a in ARRAY_DTYPES if a not in self.arrays]
        if missing:
            raise ValueError(f"lists no arrays {missing}")
        n = self.num_places
        shared = "place_scan" in self.arrays
        s_w = self.arrays["w"].shape
        scans = s_w[0] if shared and s_w else n  # places sharing scans: w and the clouds are per scan
        what = "num_scans" if shared else "num_places"
        want = {"poses": "(num_places, 4, 4)", "frame_ids": "(num_places,)", "v": "(num_places, D)",
                "w": f"({what}, ...)", "cloud_offsets": f"({what} + 1,)", "cloud_cm": "(M, 3)",
                "session": "(num_places,)", "place_scan": "(num_places,)",
                "w_rfft": f"({what}, ..., cols // 2 + 1) of w's (..., cols)", "cloud_normals": "cloud_cm's (M, 3)"}
        dtypes = {**ARRAY_DTYPES, **OPTIONAL_DTYPES}
        for name, entry in self.arrays.items():
            if name not in dtypes:
                continue
            s = entry.shape
            fits = {"poses": s == [n, 4, 4], "frame_ids": s == [n], "v": len(s) == 2 and s[0] == n and s[1] >= 1,
                    "w": len(s) >= 2 and s[0] == scans, "cloud_offsets": s == [scans + 1],
                    "cloud_cm": len(s) == 2 and s[1] == 3, "session": s == [n], "place_scan": s == [n],
                    "w_rfft": has_azimuth(s_w) and s == list(spectra_shape(s_w)),
                    "cloud_normals": s == self.arrays["cloud_cm"].shape}[name]
            if not fits:
                raise ValueError(f"array {name!r} has shape {tuple(s)}, a map of {n} places needs {want[name]}")
            if entry.dtype != dtypes[name]:
                raise ValueError(f"array {name!r} has dtype {entry.dtype!r}, a map stores {dtypes[name]}")
        return self


def manifest_digest(manifest: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys, no spaces) of ``manifest`` without its digest field."""
    body = {k: v for k, v in manifest.items() if k != DIGEST_FIELD}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def with_digest(manifest: dict[str, Any]) -> dict[str, Any]:
    """``manifest`` as JSON gives it back (str keys, lists), with its :data:`DIGEST_FIELD` set
    (what :func:`write_manifest` writes)."""
    manifest = json.loads(json.dumps(manifest))
    return {**manifest, DIGEST_FIELD: manifest_digest(manifest)}


def write_manifest(folder: Path, *, num_places: int, sensor: dict[str, Any], model: dict[str, Any],
                   cloud_voxel_m: float, arrays: dict[str, Any], sessions: list[dict[str, Any]],
                   index: dict[str, Any], build: dict[str, Any],
                   model_input: dict[str, Any] | None = None,
                   normals_neighbors: int | None = None) -> dict[str, Any]:
    """Write ``folder/manifest.json`` of a map folder being written (a saved map or a composed one), with its
    digest; ``sensor`` is the sensor's record (``model_input`` the model's input projection's, if not the
    sensor), ``arrays`` and ``index`` the written files' entries; ``normals_neighbors``: the ``num_neighbors`` of
    the stored normals, if any (:mod:`oreos.map.normals`). Returns it."""
    manifest = with_digest({
        "format": MAP_FORMAT,
        "format_version": FORMAT_VERSION,
        "layout": MAP_LAYOUT,
        "oreos_version": __version__,
        "num_places": num_places,
        "sensor": sensor,
        **({} if model_input is None else {"model_input": model_input}),
        "model": model,
        "cloud": {"voxel_m": cloud_voxel_m, "scale_m": CLOUD_SCALE_M, "frame": "place sensor frame",
                  **({} if normals_neighbors is None else {"normals_neighbors": normals_neighbors})},
        "world_frame": WORLD_FRAME,
        "arrays": arrays,
        "sessions": sessions,
        "index": index,
        "build": build,
    })
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return manifest


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The checked manifest of the map folder ``path`` (see the module docstring)."""
    path = Path(path)
    if not path.exists():
        raise MapError(f"{path}: no such map folder")
    if not path.is_dir():
        raise MapError(f"{path}: a map is a folder (made by `oreos build-map`), this is a file")
    mpath = path / MANIFEST
    if not mpath.is_file():
        raise MapError(f"{path}: not a place map (no {MANIFEST} inside)")
    manifest = read_json(mpath, MapError)
    if not isinstance(manifest, dict) or manifest.get("format") != MAP_FORMAT:
        raise MapError(f"{mpath}: not an oreos place map (format is not {MAP_FORMAT!r})")
    version = manifest.get("format_version")
    if type(version) is not int or version != FORMAT_VERSION:
        raise MapError(
            f"{mpath}: map format version {shown(version, 40)}, this oreos {__version__} reads version {FORMAT_VERSION}; "
            "rebuild the map with `oreos build-map`"
        )
    digest = manifest.get(DIGEST_FIELD)
    if digest is None:
        raise MapError(f"{mpath}: has no {DIGEST_FIELD} (written by an older oreos, or by hand); "
                       "rebuild the map with `oreos build-map`")
    if digest != manifest_digest(manifest):
        raise MapError(f"{mpath}: checksum mismatch, the manifest is corrupt or was modified; rebuild the map")
    validate(Manifest, manifest, MapError, str(mpath))
    return manifest


def check_arrays(arrays: dict[str, Any], source: str) -> None:
    """Refuse NaN/inf in poses and descriptors and cloud offsets that do not index the clouds
    (reads every array in full: at build and by ``oreos map verify``, not at every load)."""
    for name in ("poses", "v", "w"):
        arr = np.asarray(arrays[name])
        if arr.size and not np.isfinite(arr).all():
            bad = int((~np.isfinite(arr.reshape(len(arr), -1))).any(axis=1).sum())
            raise MapError(f"{source}: {name} of {bad} of {len(arr)} places hold NaN or inf; "
                           "a map needs finite poses and descriptors")
    offsets, n_points = np.asarray(arrays["cloud_offsets"]), len(arrays["cloud_cm"])
    if len(offsets) and (offsets[0] != 0 or offsets[-1] != n_points or (np.diff(offsets) < 0).any()):
        raise MapError(f"{source}: cloud_offsets do not run from 0 up to the {n_points} cloud points")
    scan = arrays.get("place_scan")
    if scan is not None:
        scan = np.asarray(scan)
        if len(scan) and (scan.min() < 0 or scan.max() >= len(offsets) - 1):
            raise MapError(f"{source}: place_scan refers to scans outside the map's {len(offsets) - 1} scans")
