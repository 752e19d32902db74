"""The place map: what a localizer needs to know about the places it has seen.

Per place: the 2-D/4x4 pose in the map's world frame (LiDAR frame, z up), the
place descriptor ``v``, the orientation descriptor ``w`` (float16) and a
downsampled point cloud for the metric refinement (voxel grid, centimetre
``int16`` coordinates in the place's sensor frame). Plus the sensor preset,
the model's identity (architecture, weights hash, config) and a format
version.

On disk a map is a folder::

    MAP/manifest.json     format, version, sensor, model identity, arrays + SHA-256, build info
    MAP/poses.npy         (N, 4, 4) float64  T_world_sensor of each place
    MAP/frame_ids.npy     (N,) int64          frame number in the source dataset
    MAP/v.npy             (N, Dv) float32     place descriptors (L2-normalised)
    MAP/w.npy             (N, ...) float16    orientation descriptors
    MAP/cloud_offsets.npy (N + 1,) int64      place i's points are rows offsets[i]:offsets[i+1]
    MAP/cloud_cm.npy      (M, 3) int16        downsampled clouds, centimetres

written through :func:`oreos.atomic.atomic_directory` (a crash mid-write
leaves the old map or none). :meth:`PlaceMap.load` checks the format,
version, every checksum and, given a model, that it is the one the map was
built with; anything else is a :class:`~oreos.errors.MapError` naming the file.

Search over ``v`` (:class:`DescriptorIndex`): exact brute force in numpy,
chosen by measurement over a faiss flat index (batch 1, 2 cores, median:
5,000 x 64: 0.044 vs 0.036 ms; 5,000 x 256: 0.12 vs 0.22 ms; 20,000 x 64:
0.16 vs 0.36 ms; 100,000 x 64: 0.77 vs 2.6 ms; 100,000 x 256: 8.2 vs 12.9 ms),
or an approximate faiss IVF / HNSW index for large maps (``index="ivf"``,
automatic from :data:`AUTO_APPROX_MIN_PLACES` places); see
``benchmarks/bench_localize.py`` for their speed and recall against exact
search at 1,000,000 places.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oreos import __version__
from oreos.atomic import FORMAT_VERSION
from oreos.errors import ConfigError, MapError, OreosError, SensorError
from oreos.io.readers import read_npy_array
from oreos.manifest import ARRAY_DTYPES, MANIFEST, MAP_FORMAT, check_arrays, with_digest
from oreos.manifest import read_manifest as _read_manifest
from oreos.models.base import DescriptorModel
from oreos.projection import normalize_range, project
from oreos.registration import downsample
from oreos.sensor_file import sensor_from_record, sensor_record
from oreos.sensors import SensorPreset, get_sensor

log = logging.getLogger(__name__)

CLOUD_SCALE_M = 0.01
"""Quantisation of stored clouds: 1 cm (int16 covers +-327 m)."""
AUTO_APPROX_MIN_PLACES = 200_000
"""From this many places ``index="auto"`` uses the approximate IVF index."""
ARRAYS: tuple[str, ...] = tuple(ARRAY_DTYPES)


# --------------------------------------------------------------------------- model identity
def model_identity(model: DescriptorModel) -> dict[str, Any]:
    """Who the model is: architecture, weights hash, config, where the weights came from.

    The hash is the SHA-256 of the weights file when the model was loaded by
    :func:`oreos.models.weights.load_weights` (``model.weights_info``), else a
    SHA-256 over the state dict's tensors (an in-memory model).
    """
    config = getattr(model, "config", None)
    if config is None:
        raise ConfigError(f"{type(model).__name__} has no .config; a DescriptorModel needs a ModelConfig")
    info = getattr(model, "weights_info", None)
    if isinstance(info, dict) and info.get("weights_sha256"):
        weights_hash = str(info["weights_sha256"])
        source = info.get("_source") or info.get("weights_file") or "file"
    else:
        h = hashlib.sha256()
        for key, tensor in sorted(model.state_dict().items()):
            h.update(key.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        weights_hash = "state:" + h.hexdigest()
        source = "in-memory"
    return {"arch": config.arch, "weights_sha256": weights_hash, "weights_source": source,
            "config": config.to_dict()}


def same_model(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.get("arch") == b.get("arch") and a.get("weights_sha256") == b.get("weights_sha256")


# --------------------------------------------------------------------------- describing scans
def check_model_sensor(model: DescriptorModel, sensor: SensorPreset) -> None:
    """The sensor's range image must have the size the model was built for."""
    cfg = model.config
    if (sensor.rows, sensor.cols) != (cfg.rows, cfg.cols):
        raise SensorError(
            f"the {cfg.arch!r} model expects {cfg.rows}x{cfg.cols} range images (sensor {cfg.sensor!r}) "
            f"but sensor {sensor.name!r} gives {sensor.rows}x{sensor.cols}"
        )


def scan_to_input(points: np.ndarray, sensor: SensorPreset, max_range_m: float) -> np.ndarray:
    """Points -> the normalised (rows, cols) float32 network input."""
    return normalize_range(project(points, sensor), max_range_m)


def image_fill(image: np.ndarray) -> float:
    """Share of the image's pixels that hold a return (the map records its scans' median)."""
    return float((image > 0).mean())


@torch.inference_mode()
def describe_images(model: DescriptorModel, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v, w)`` as float32 numpy arrays for a ``(B, rows, cols)`` batch of inputs."""
    x = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))[:, None]
    v, w = model(x)
    return v.float().numpy(), w.float().numpy()


# --------------------------------------------------------------------------- frame selection
_RANGE = re.compile(r"^(\d+)(?:-(\d+)(?::(\d+))?)?$")


def parse_frames(spec: str) -> list[int]:
    """Frame numbers of a spec like ``"720"``, ``"0-1000"``, ``"0-1000:5"`` or ``"1,5,100-200"``.

    Ranges are inclusive; ``:S`` takes every S-th frame number. The numbers
    are the frames' ids in their dataset (file names), not positions.
    """
    out: list[int] = []
    for part in (p.strip() for p in spec.split(",")):
        m = _RANGE.match(part)
        if not m:
            raise ConfigError(f"--frames {spec!r}: cannot parse {part!r}; use N, A-B or A-B:STEP, comma separated")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3)) if m.group(3) is not None else 1
        if b < a or step < 1:
            raise ConfigError(f"--frames {spec!r}: bad range {part!r} (need A <= B and STEP >= 1)")
        out.extend(range(a, b + 1, step))
    return sorted(set(out))


def select_frames(dataset: Any, frames: str | Sequence[int] | None, every_m: float | None) -> np.ndarray:
    """Positions in ``dataset`` of the map places: the frames asked for, then spaced by ``every_m``."""
    from oreos.datasets.sampling import sample_by_distance

    n = len(dataset)
    if frames is None:
        positions = np.arange(n)
    else:
        wanted = set(parse_frames(frames) if isinstance(frames, str) else (int(f) for f in frames))
        positions = np.asarray([i for i, f in enumerate(dataset.frame_ids) if f in wanted], dtype=np.int64)
        if len(positions) == 0:
            raise ConfigError(
                f"--frames selects none of the {n} frames of {dataset.name} "
                f"(its frame numbers run {min(dataset.frame_ids)}..{max(dataset.frame_ids)})"
            )
    if every_m:
        positions = sample_by_distance(dataset.positions_xy(), float(every_m), candidates=positions)
    return positions


# --------------------------------------------------------------------------- kNN
class DescriptorIndex:
    """k-nearest-neighbour search over place descriptors (L2 distance).

    ``kind``: ``"exact"`` (numpy brute force: ``|v|^2 - 2 v.q``, argpartition),
    ``"hnsw"`` (faiss ``IndexHNSWFlat``, approximate), ``"ivf"`` (faiss
    ``IndexIVFFlat``, approximate), or ``"auto"`` (exact below
    :data:`AUTO_APPROX_MIN_PLACES` places, else IVF). Measured at 1,000,000
    random 128-d descriptors on the loaded 2-core machine: exact 250 ms; IVF
    nlist 1024 nprobe 16 (the default) 1.1 ms, recall@1 0.92 against exact for
    revisit-like queries; nprobe 32: 6 ms, 0.99; HNSW M 16 efSearch 96: 0.5 ms
    but 0.32 (``benchmarks/bench_localize.py``).
    """

    def __init__(self, v: np.ndarray, kind: str = "auto", *, hnsw_m: int = 32, ef_search: int = 64,
                 ef_construction: int = 80, nlist: int | None = None, nprobe: int = 16, num_threads: int = 2) -> None:
        v = np.ascontiguousarray(v, dtype=np.float32)
        if v.ndim != 2:
            raise ConfigError(f"descriptors must be (N, D), got shape {v.shape}")
        if kind == "auto":
            kind = "ivf" if len(v) >= AUTO_APPROX_MIN_PLACES else "exact"
        if kind not in ("exact", "hnsw", "ivf"):
            raise ConfigError(f"index kind {kind!r} unknown; choose exact, hnsw, ivf or auto")
        nlist = nlist or max(1, min(1024, int(4 * np.sqrt(len(v)))))
        if kind == "ivf" and 0 < len(v) < nlist:
            log.info("%d places are too few for an IVF index of %d lists (faiss needs one place a list); "
                     "using exact search, which is as fast at this size", len(v), nlist)
            kind = "exact"
        self.kind = kind
        self.v = v
        self.dim = v.shape[1]
        self._sq = np.einsum("ij,ij->i", v, v)
        self._faiss = None
        if kind != "exact" and len(v):
            import faiss

            faiss.omp_set_num_threads(num_threads)
            if kind == "hnsw":
                index = faiss.IndexHNSWFlat(self.dim, hnsw_m)
                index.hnsw.efConstruction = ef_construction
                index.add(v)
                index.hnsw.efSearch = ef_search
            else:
                quantizer = faiss.IndexFlatL2(self.dim)
                index = faiss.IndexIVFFlat(quantizer, self.dim, nlist)
                train = v if len(v) <= 50 * nlist else v[np.random.default_rng(0).choice(len(v), 50 * nlist, replace=False)]
                index.train(train)
                index.add(v)
                index.nprobe = nprobe
            self._faiss = index

    def __len__(self) -> int:
        return len(self.v)

    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(indices, distances)`` of the ``k`` nearest places, nearest first; (B, k) for (B, D) queries."""
        q = np.asarray(query, dtype=np.float32)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[1] != self.dim:
            raise ConfigError(f"query descriptor has {q.shape[1]} dims, the map's have {self.dim}")
        k = max(1, min(int(k), len(self.v)))
        if len(self.v) == 0:
            idx, dist = np.zeros((len(q), 0), np.int64), np.zeros((len(q), 0), np.float32)
        elif self._faiss is None:
            # einsum, not BLAS, for maps up to 50,000 places: OpenBLAS's thread pool fights torch's
            # OpenMP threads (measured in the localizer: q @ v.T median 20 ms, min 0.1 ms at
            # 5,000 x 128; einsum 0.35 ms, steady); BLAS above, where its threads pay off
            dots = np.einsum("bd,nd->bn", q, self.v) if len(self.v) <= 50_000 else q @ self.v.T
            d2 = self._sq[None, :] - 2.0 * dots + np.einsum("ij,ij->i", q, q)[:, None]
            if k < d2.shape[1]:
                part = np.argpartition(d2, k - 1, axis=1)[:, :k]
            else:
                part = np.broadcast_to(np.arange(d2.shape[1]), d2.shape).copy()
            sub = np.take_along_axis(d2, part, axis=1)
            order = np.argsort(sub, axis=1, kind="stable")
            idx = np.take_along_axis(part, order, axis=1).astype(np.int64)
            dist = np.sqrt(np.maximum(np.take_along_axis(sub, order, axis=1), 0.0)).astype(np.float32)
        else:
            d2, idx = self._faiss.search(np.ascontiguousarray(q), k)
            idx = idx.astype(np.int64)
            dist = np.sqrt(np.maximum(d2, 0.0)).astype(np.float32)
        return (idx[0], dist[0]) if single else (idx, dist)


# --------------------------------------------------------------------------- the map
def _sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _sensor_dict(sensor: SensorPreset) -> dict[str, Any]:
    return sensor_record(sensor)  # the whole definition: a map of a sensor file needs no file to load


@dataclass
class PlaceMap:
    """Places with poses, descriptors and clouds; see the module docstring."""

    sensor: SensorPreset
    model: dict[str, Any]
    """:func:`model_identity` of the model that described the places."""
    poses: np.ndarray
    frame_ids: np.ndarray
    v: np.ndarray
    w: np.ndarray
    cloud_offsets: np.ndarray
    cloud_cm: np.ndarray
    cloud_voxel_m: float = 0.75
    info: dict[str, Any] = field(default_factory=dict)
    """Build provenance (dataset, frames, spacing, timings)."""
    _index: DescriptorIndex | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        n = len(self.poses)
        if not (len(self.frame_ids) == len(self.v) == len(self.w) == n and len(self.cloud_offsets) == n + 1):
            raise MapError(
                f"inconsistent map: {n} poses, {len(self.frame_ids)} frame ids, {len(self.v)} v, "
                f"{len(self.w)} w, {len(self.cloud_offsets)} cloud offsets"
            )
        if n == 0:
            raise MapError("a map needs at least one place")
        check_arrays({name: getattr(self, name) for name in ARRAYS}, "map")

    def __len__(self) -> int:
        return len(self.poses)

    # ---------------------------------------------------------------- access
    def cloud(self, i: int) -> np.ndarray:
        """The (n, 3) float32 downsampled cloud of place ``i`` in its sensor frame."""
        a, b = int(self.cloud_offsets[i]), int(self.cloud_offsets[i + 1])
        return self.cloud_cm[a:b].astype(np.float32) * np.float32(CLOUD_SCALE_M)

    def positions_xy(self) -> np.ndarray:
        return self.poses[:, :2, 3].copy()

    def index(self, kind: str = "auto", **kwargs: Any) -> DescriptorIndex:
        """The kNN index over ``v`` (built on first use; a new ``kind`` rebuilds it)."""
        if self._index is None or (kind != "auto" and self._index.kind != kind) or kwargs:
            self._index = DescriptorIndex(self.v, kind, **kwargs)
        return self._index

    def search(self, v_query: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        return self.index().search(v_query, k)

    def nbytes(self) -> dict[str, int]:
        """In-memory size of the stored arrays (not the prepared registration targets)."""
        return {name: int(getattr(self, name).nbytes) for name in ARRAYS}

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
    ) -> PlaceMap:
        """Describe the chosen frames of a dataset with poses.

        ``frames``: frame numbers (a spec string, see :func:`parse_frames`, or
        a list); ``every_m``: keep a frame only if it is at least this far from
        every place kept before (``None`` or 0 keeps all). ``sensor`` defaults
        to the dataset's, then the model's. ``on_progress(done, total)`` is
        called after each batch.
        """
        if getattr(dataset, "poses", None) is None:
            raise MapError(f"dataset {getattr(dataset, 'name', dataset)!r} has no poses; a map needs the pose of every place")
        if cloud_voxel_m <= 0:
            raise ConfigError(f"cloud_voxel_m must be > 0, got {cloud_voxel_m}")
        preset = get_sensor(sensor or getattr(dataset, "sensor", None) or model.config.sensor)
        check_model_sensor(model, preset)
        positions = select_frames(dataset, frames, every_m)
        if len(positions) == 0:
            raise MapError(f"dataset {dataset.name!r} yields no places")
        model.eval()
        max_range = float(model.config.max_range_m)
        t0 = time.perf_counter()
        vs: list[np.ndarray] = []
        ws: list[np.ndarray] = []
        clouds: list[np.ndarray] = []
        batch: list[np.ndarray] = []
        fills: list[float] = []

        def flush() -> None:
            if batch:
                v, w = describe_images(model, np.stack(batch))
                vs.append(v)
                ws.append(w.astype(np.float16))
                batch.clear()

        for done, pos in enumerate(positions, 1):
            points = dataset.read_points(int(pos))
            batch.append(scan_to_input(points, preset, max_range))
            fills.append(image_fill(batch[-1]))
            cloud = downsample(points, cloud_voxel_m, max_range_m=cloud_max_range_m)
            clouds.append(np.round(cloud / CLOUD_SCALE_M).astype(np.int16))
            if len(batch) >= batch_size:
                flush()
                if on_progress:
                    on_progress(done, len(positions))
        flush()
        if on_progress:
            on_progress(len(positions), len(positions))
        elapsed = time.perf_counter() - t0
        offsets = np.zeros(len(clouds) + 1, np.int64)
        offsets[1:] = np.cumsum([len(c) for c in clouds])
        info = {
            "dataset": str(getattr(dataset, "root", getattr(dataset, "name", ""))),
            "dataset_name": getattr(dataset, "name", ""),
            "frames": frames if isinstance(frames, str) or frames is None else [int(f) for f in frames],
            "every_m": every_m,
            "cloud_max_range_m": cloud_max_range_m,
            "median_image_fill": round(float(np.median(fills)), 4),
            "build_s": round(elapsed, 3),
            "scans_per_s": round(len(positions) / elapsed, 2) if elapsed > 0 else None,
            "oreos_version": __version__,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        log.info("described %d places in %.1f s (%.1f scans/s)", len(positions), elapsed, len(positions) / max(elapsed, 1e-9))
        return cls(
            sensor=preset,
            model=model_identity(model),
            poses=np.asarray(dataset.poses)[positions].astype(np.float64),
            frame_ids=np.asarray(dataset.frame_ids, dtype=np.int64)[positions],
            v=np.concatenate(vs).astype(np.float32),
            w=np.concatenate(ws),
            cloud_offsets=offsets,
            cloud_cm=np.concatenate(clouds) if clouds else np.zeros((0, 3), np.int16),
            cloud_voxel_m=float(cloud_voxel_m),
            info=info,
        )

    # ---------------------------------------------------------------- save / load
    def save(self, path: str | Path, *, force: bool = False) -> Path:
        """Write the map folder whole or not at all; an existing map at ``path`` is replaced.

        A path holding anything oreos did not make is refused, see :mod:`oreos.outputs`
        (``force``: replace another kind of oreos output).
        """
        from oreos.outputs import output_dir

        path = Path(path)
        if path.exists() and not path.is_dir():
            raise MapError(f"{path}: exists and is not a folder; choose another --out")
        with output_dir(path, "map", force=force) as tmp:
            arrays: dict[str, Any] = {}
            for name in ARRAYS:
                arr = np.ascontiguousarray(getattr(self, name))
                fname = f"{name}.npy"
                np.save(tmp / fname, arr, allow_pickle=False)
                arrays[name] = {"file": fname, "sha256": _sha256_file(tmp / fname),
                                "shape": list(arr.shape), "dtype": str(arr.dtype)}
            manifest = {
                "format": MAP_FORMAT,
                "format_version": FORMAT_VERSION,
                "oreos_version": __version__,
                "num_places": len(self),
                "sensor": _sensor_dict(self.sensor),
                "model": self.model,
                "cloud": {"voxel_m": self.cloud_voxel_m, "scale_m": CLOUD_SCALE_M, "frame": "place sensor frame"},
                "world_frame": "poses are T_world_sensor of the dataset's LiDAR frame, z up",
                "arrays": arrays,
                "build": self.info,
            }
            (tmp / MANIFEST).write_text(json.dumps(with_digest(manifest), indent=2, sort_keys=True) + "\n",
                                        encoding="utf-8")
        return path

    @classmethod
    def read_manifest(cls, path: str | Path) -> dict[str, Any]:
        """The checked manifest of the map folder ``path`` (see :func:`oreos.manifest.read_manifest`)."""
        return _read_manifest(path)

    @classmethod
    def load(cls, path: str | Path, model: DescriptorModel | None = None, *, verify: bool = True) -> PlaceMap:
        """Read a map folder, checking version, checksums (``verify``: of the arrays; the manifest's is
        always checked) and, if given, the model; NaN/inf poses or descriptors are refused."""
        path = Path(path)
        manifest = cls.read_manifest(path)
        if model is not None:
            check_model_matches(manifest, model, path)
        arrays = {name: _load_array(path, manifest["arrays"][name], verify) for name in ARRAYS}
        check_arrays(arrays, str(path))
        sensor_info = manifest["sensor"]
        try:
            sensor = sensor_from_record(sensor_info, path / MANIFEST)
        except OreosError:
            raise MapError(f"{path / MANIFEST}: unknown sensor {sensor_info['name']!r}") from None
        if (sensor.rows, sensor.cols) != (sensor_info["rows"], sensor_info["cols"]):
            raise MapError(f"{path / MANIFEST}: sensor {sensor.name!r} is now {sensor.rows}x{sensor.cols}, "
                           f"the map was built for {sensor_info['rows']}x{sensor_info['cols']}")
        return cls(sensor=sensor, model=manifest["model"], cloud_voxel_m=float(manifest["cloud"]["voxel_m"]),
                   info=dict(manifest.get("build", {}), path=str(path)), **arrays)


def _load_array(path: Path, entry: dict[str, Any], verify: bool) -> np.ndarray:
    """One array of a map folder, checked against its manifest entry (a bare file name, see
    :data:`oreos.validation.FileName`, so it cannot point outside the folder)."""
    fpath = path / entry["file"]
    if not fpath.is_file():
        raise MapError(f"{fpath}: missing from the map folder {path}")
    try:
        if verify and _sha256_file(fpath) != entry["sha256"]:
            raise MapError(f"{fpath}: checksum mismatch, the file is corrupt or was modified; rebuild the map")
        arr = read_npy_array(fpath, MapError)
    except OSError as exc:
        raise MapError(f"{fpath}: cannot read the array ({exc.strerror or exc})") from None
    if list(arr.shape) != entry["shape"] or str(arr.dtype) != entry["dtype"]:
        raise MapError(f"{fpath}: shape {arr.shape} {arr.dtype}, manifest says {tuple(entry['shape'])} {entry['dtype']}")
    return arr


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
