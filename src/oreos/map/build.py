"""Building a place map: a dataset's chosen frames described into the map's arrays, and the build record.

:meth:`PlaceMap.build <oreos.map.place_map.PlaceMap.build>` runs all of it in
this process (:func:`describe_dataset`). The Ray build
(:mod:`oreos.distributed.ray_build`) describes the scans on a cluster and
shares the rest, so that both make the same map and the same record:

- :func:`plan_build`: the checks of the dataset and options, the sensor and
  the positions of the places (:func:`~oreos.map.describe.select_frames`);
- :func:`place_cloud_cm`: the cloud a place keeps for ICP (voxel grid, 1 cm
  ``int16``);
- :func:`build_record`: the manifest's ``build`` entry (dataset, frames,
  spacing, how the scans fit the sensor, timings, version, time);
- :func:`place_map_fields`: the map's fields from the described places (with the spectra of ``w`` that
  re-ranking uses, :mod:`oreos.map.spectra`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from oreos import __version__
from oreos.errors import ConfigError, MapError
from oreos.map.describe import (
    check_model_sensor,
    describe_images,
    median_fit,
    model_identity,
    scan_fit,
    scan_to_input,
    select_frames,
)
from oreos.map.manifest import CLOUD_SCALE_M
from oreos.map.spectra import has_azimuth, w_spectra
from oreos.models.base import DescriptorModel
from oreos.registration import downsample
from oreos.sensors.lookup import get_sensor
from oreos.sensors.presets import SensorPreset

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Described:
    """The described places, in place order: descriptors, ICP clouds and how each scan fits the sensor."""

    v: np.ndarray
    """(N, Dv)."""
    w: np.ndarray
    """(N, ...) float16, as the map stores it."""
    clouds: list[np.ndarray]
    """Per place, (n, 3) int16 centimetres (:func:`place_cloud_cm`)."""
    fits: np.ndarray
    """(N, 3) :func:`~oreos.map.describe.scan_fit` of each scan."""


def plan_build(dataset: Any, model: DescriptorModel, *, sensor: str | SensorPreset | None,
               frames: str | Sequence[int] | None, every_m: float | None, cloud_voxel_m: float,
               name: Any = None) -> tuple[SensorPreset, np.ndarray]:
    """``(sensor, positions of the places)`` of a build, after its checks (a MapError or ConfigError).

    ``sensor`` defaults to the dataset's, then the model's, and must fit the model; ``name`` is what a dataset
    without a ``name`` is called in the messages (default: the dataset itself).
    """
    if getattr(dataset, "poses", None) is None:
        called = getattr(dataset, "name", dataset if name is None else name)
        raise MapError(f"dataset {called!r} has no poses; a map needs the pose of every place")
    if cloud_voxel_m <= 0:
        raise ConfigError(f"cloud_voxel_m must be > 0, got {cloud_voxel_m}")
    preset = get_sensor(sensor or getattr(dataset, "sensor", None) or model.config.sensor)
    check_model_sensor(model, preset)
    positions = select_frames(dataset, frames, every_m)
    if len(positions) == 0:
        raise MapError(f"dataset {dataset.name!r} yields no places")
    return preset, positions


def place_cloud_cm(points: np.ndarray, cloud_voxel_m: float, cloud_max_range_m: float) -> np.ndarray:
    """The ``(n, 3)`` int16 cloud (centimetres, :data:`~oreos.map.manifest.CLOUD_SCALE_M`) a place keeps for ICP."""
    cloud = downsample(points, cloud_voxel_m, max_range_m=cloud_max_range_m)
    return np.round(cloud / CLOUD_SCALE_M).astype(np.int16)


def describe_dataset(dataset: Any, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray, *,
                     cloud_voxel_m: float, cloud_max_range_m: float, batch_size: int = 16,
                     on_progress: Callable[[int, int], None] | None = None) -> Described:
    """Read, project and describe the scans at ``positions`` in batches of ``batch_size`` (``model`` in eval
    mode); ``on_progress(done, total)`` after each batch."""
    max_range = float(model.config.max_range_m)
    vs: list[np.ndarray] = []
    ws: list[np.ndarray] = []
    clouds: list[np.ndarray] = []
    batch: list[np.ndarray] = []
    fits: list[tuple[float, float, float]] = []

    def flush() -> None:
        if batch:
            v, w = describe_images(model, np.stack(batch))
            vs.append(v)
            ws.append(w.astype(np.float16))
            batch.clear()

    for done, pos in enumerate(positions, 1):
        points = dataset.read_points(int(pos))
        batch.append(scan_to_input(points, preset, max_range))
        fits.append(scan_fit(points, batch[-1], preset))
        clouds.append(place_cloud_cm(points, cloud_voxel_m, cloud_max_range_m))
        if len(batch) >= batch_size:
            flush()
            if on_progress:
                on_progress(done, len(positions))
    flush()
    if on_progress:
        on_progress(len(positions), len(positions))
    return Described(v=np.concatenate(vs), w=np.concatenate(ws), clouds=clouds, fits=np.asarray(fits, np.float64))


def build_record(dataset: Any, *, frames: str | Sequence[int] | None, every_m: float | None,
                 cloud_max_range_m: float, fits: Any, places: int, elapsed_s: float) -> dict[str, Any]:
    """The manifest's ``build`` entry of a map of ``places`` places described in ``elapsed_s`` seconds.

    ``fits``: each place's :func:`~oreos.map.describe.scan_fit`; their medians are the reference of the
    localizer's sensor checks. The Ray build adds its ``engine`` to it.
    """
    return {
        "dataset": str(getattr(dataset, "root", getattr(dataset, "name", ""))),
        "dataset_name": getattr(dataset, "name", ""),
        "frames": frames if isinstance(frames, str) or frames is None else [int(f) for f in frames],
        "every_m": every_m,
        "cloud_max_range_m": cloud_max_range_m,
        **median_fit(fits),  # how the scans fit the sensor: the reference of the localizer's sensor checks
        "build_s": round(elapsed_s, 3),
        "scans_per_s": round(places / elapsed_s, 2) if elapsed_s > 0 else None,
        "oreos_version": __version__,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def place_map_fields(dataset: Any, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray, *,
                     v: np.ndarray, w: np.ndarray, clouds: Sequence[np.ndarray], cloud_voxel_m: float,
                     info: dict[str, Any]) -> dict[str, Any]:
    """The fields of the :class:`~oreos.map.place_map.PlaceMap` of the described places (one session)."""
    offsets = np.zeros(len(clouds) + 1, np.int64)
    offsets[1:] = np.cumsum([len(c) for c in clouds])
    w = np.asarray(w)
    return dict(
        sensor=preset,
        model=model_identity(model),
        poses=np.asarray(dataset.poses)[positions].astype(np.float64),
        frame_ids=np.asarray(dataset.frame_ids, dtype=np.int64)[positions],
        v=np.asarray(v).astype(np.float32),
        w=w,
        cloud_offsets=offsets,
        cloud_cm=np.concatenate(clouds) if len(clouds) else np.zeros((0, 3), np.int16),
        w_rfft=w_spectra(w) if has_azimuth(w.shape) else None,  # re-ranking's map side of the FFT, done once
        cloud_voxel_m=float(cloud_voxel_m),
        info=info,
        sessions=[{"id": 0, "name": str(getattr(dataset, "name", "") or "session 0"), "num_places": len(positions),
                   "dataset": info["dataset"], "added_utc": info["created_utc"]}],
    )
