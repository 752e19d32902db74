"""A uint16 range-image cache of a dataset, so that epochs do not re-project scans.

A cache file ``<name>-<key>.npy`` holds the ``(N, rows, cols)`` uint16 images
(:func:`oreos.sensors.projection.to_uint16`, 0 = empty, 65535 = max range) of every
scan; the ``.json`` beside it records the format version, the sensor, and the
scans it was made from. The key hashes the scan paths, their sizes and
modification times and the sensor preset: a changed dataset gets a new cache.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.storage.atomic import FORMAT_VERSION, atomic_save_npy, atomic_write_json
from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError
from oreos.sensors.projection import from_uint16, project, to_uint16
from oreos.sensors.presets import SensorPreset
from oreos.sensors.lookup import get_sensor

log = logging.getLogger(__name__)

CACHE_FORMAT = "oreos-range-cache"


@dataclass
class CachedSequence:
    """A dataset's range images (uint16) with its poses."""

    name: str
    images_u16: np.ndarray
    """(N, rows, cols) uint16."""
    poses: np.ndarray
    """(N, 4, 4) float64."""
    frame_ids: list[int]
    times_s: np.ndarray | None

    def __len__(self) -> int:
        return len(self.images_u16)

    def normalized(self, index: int | np.ndarray) -> np.ndarray:
        """Network input of scan(s) ``index`` in [0, 1] (= :func:`oreos.sensors.projection.normalize_range`)."""
        return from_uint16(np.asarray(self.images_u16[index]))


def cache_key(dataset: ScanDataset, sensor: SensorPreset) -> str:
    """A hash of the dataset's scan files (path, size, mtime) and the sensor preset."""
    h = hashlib.sha256()
    h.update(json.dumps([sensor.name, sensor.rows, sensor.cols, sensor.fov_up_deg, sensor.fov_down_deg,
                         sensor.max_range_m, sensor.min_range_m, FORMAT_VERSION]).encode())
    for p in dataset.paths:
        p = Path(p)
        try:
            st = p.stat()
            h.update(f"{p.resolve()}|{st.st_size}|{st.st_mtime_ns}\n".encode())
        except OSError:
            h.update(f"{p}|missing\n".encode())
    return h.hexdigest()[:16]


def project_u16(points: np.ndarray, sensor: SensorPreset) -> np.ndarray:
    """One scan to its cached form: projected and quantised to uint16."""
    return to_uint16(project(points, sensor), sensor.max_range_m)


def cache_dataset(
    dataset: ScanDataset,
    sensor: SensorPreset | str,
    cache_dir: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CachedSequence:
    """Project every scan of ``dataset`` once (or reuse ``cache_dir``'s cache of it).

    Requires poses. ``progress(done, total)`` is called after each scan.
    """
    sensor = get_sensor(sensor)
    if dataset.poses is None:
        raise DatasetError(f"dataset {dataset.name!r} has no poses; training and validation need ground truth")
    if len(dataset) == 0:
        raise DatasetError(f"dataset {dataset.name!r} holds no scans")
    poses = np.asarray(dataset.poses, dtype=np.float64)
    times = None if dataset.times_s is None else np.asarray(dataset.times_s, dtype=np.float64)
    npy_path = json_path = None
    if cache_dir is not None:
        key = cache_key(dataset, sensor)
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(dataset.name))[:40]
        npy_path = Path(cache_dir) / f"{safe}-{key}.npy"
        json_path = npy_path.with_suffix(".json")
        if npy_path.is_file() and json_path.is_file():
            try:
                images = np.load(npy_path, mmap_mode="r", allow_pickle=False)
                meta = json.loads(json_path.read_text())
                if images.shape == (len(dataset), sensor.rows, sensor.cols) and images.dtype == np.uint16 \
                        and meta.get("format") == CACHE_FORMAT:
                    log.info("using cached range images %s", npy_path)
                    return CachedSequence(dataset.name, images, poses, list(dataset.frame_ids), times)
            except (OSError, ValueError) as exc:
                log.warning("ignoring unreadable cache %s (%s)", npy_path, exc)
    images = np.empty((len(dataset), sensor.rows, sensor.cols), dtype=np.uint16)
    for i in range(len(dataset)):
        images[i] = project_u16(dataset.read_points(i), sensor)
        if progress is not None:
            progress(i + 1, len(dataset))
    if npy_path is not None and json_path is not None:
        atomic_save_npy(npy_path, images)
        atomic_write_json(json_path, {
            "format": CACHE_FORMAT, "format_version": FORMAT_VERSION, "dataset": str(dataset.name),
            "sensor": sensor.name, "frames": len(dataset), "first": str(dataset.paths[0]),
            "last": str(dataset.paths[-1]),
        })
    return CachedSequence(dataset.name, images, poses, list(dataset.frame_ids), times)
