"""Building a place map: a dataset's chosen frames described into the map's arrays, and the build record.

:meth:`PlaceMap.build <oreos.map.place_map.PlaceMap.build>` runs all of it in
this process (:func:`describe_dataset`). The Ray build
(:mod:`oreos.distributed.ray_build`) describes the scans on a cluster and
shares the rest, so that both make the same map and the same record:

- :func:`plan_build`: the checks of the dataset and options, the sensor and
  the positions of the places (:func:`~oreos.map.describe.select_frames`);
- :func:`describe_scan`: one scan's network input, made by the model's own
  projection (:func:`~oreos.map.describe.model_input_sensor`), and how it fits
  the map's sensor, the user's LiDAR (the reference of the localizer's checks);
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
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos import __version__
from oreos.errors import ConfigError, MapError
from oreos.map.describe import (
    describe_images,
    median_fit,
    model_identity,
    model_input_sensor,
    scan_fit,
    scan_to_input,
    select_frames,
)
from oreos.map.frames import world_frame
from oreos.map.manifest import CLOUD_SCALE_M
from oreos.map.spectra import has_azimuth, w_spectra
from oreos.registration import downsample
from oreos.sensors.lookup import get_sensor
from oreos.sensors.presets import SensorPreset
from oreos.sensors.projection import project

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel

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

    ``sensor``, the LiDAR of the scans (any preset or sensor file), defaults to the dataset's, then the model's;
    the model reads the scans through its own projection (:func:`describe_scan`). ``name`` is what a dataset
    without a ``name`` is called in the messages (default: the dataset itself).
    """
    if getattr(dataset, "poses", None) is None:
        called = getattr(dataset, "name", dataset if name is None else name)
        raise MapError(f"dataset {called!r} has no poses; a map needs the pose of every place")
    if cloud_voxel_m <= 0:
        raise ConfigError(f"cloud_voxel_m must be > 0, got {cloud_voxel_m}")
    preset = get_sensor(sensor or getattr(dataset, "sensor", None) or model.config.sensor)
    model_input_sensor(model, preset)  # a model whose own projection is unknown here: one error, before any work
    positions = select_frames(dataset, frames, every_m)
    if len(positions) == 0:
        raise MapError(f"dataset {dataset.name!r} yields no places")
    return preset, positions


def place_cloud_cm(points: np.ndarray, cloud_voxel_m: float, cloud_max_range_m: float) -> np.ndarray:
    """The ``(n, 3)`` int16 cloud (centimetres, :data:`~oreos.map.manifest.CLOUD_SCALE_M`) a place keeps for ICP."""
    cloud = downsample(points, cloud_voxel_m, max_range_m=cloud_max_range_m)
    return np.round(cloud / CLOUD_SCALE_M).astype(np.int16)


def describe_scan(points: np.ndarray, sensor: SensorPreset, model_input: SensorPreset,
                  max_range_m: float) -> tuple[np.ndarray, tuple[float, ...]]:
    """One scan's network input (through ``model_input``, the model's projection) and its
    :func:`~oreos.map.describe.scan_fit` to ``sensor``, the map's sensor (one projection when they are one)."""
    image = scan_to_input(points, model_input, max_range_m)
    own = image if model_input == sensor else project(points, sensor)
    return image, scan_fit(points, own, sensor)


def describe_dataset(dataset: Any, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray, *,
                     cloud_voxel_m: float, cloud_max_range_m: float, batch_size: int = 16,
                     on_progress: Callable[[int, int], None] | None = None,
                     model_input: SensorPreset | None = None) -> Described:
    """Read, project and describe the scans at ``positions`` in batches of ``batch_size`` (``model`` in eval
    mode); ``on_progress(done, total)`` after each batch. ``model_input``: the projection the model reads
    (default :func:`~oreos.map.describe.model_input_sensor`)."""
    max_range = float(model.config.max_range_m)
    model_input = model_input or model_input_sensor(model, preset)
    vs: list[np.ndarray] = []
    ws: list[np.ndarray] = []
    clouds: list[np.ndarray] = []
    batch: list[np.ndarray] = []
    fits: list[tuple[float, ...]] = []

    def flush() -> None:
        if batch:
            v, w = describe_images(model, np.stack(batch))
            vs.append(v)
            ws.append(w.astype(np.float16))
            batch.clear()

    for done, pos in enumerate(positions, 1):
        points = dataset.read_points(int(pos))
        image, fit = describe_scan(points, preset, model_input, max_range)
        batch.append(image)
        fits.append(fit)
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
        "world_frame": world_frame(dataset),  # what the poses are relative to (oreos.map.frames): merges check it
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
                     info: dict[str, Any], model_input: SensorPreset | None = None) -> dict[str, Any]:
    """The fields of the :class:`~oreos.map.place_map.PlaceMap` of the described places (one session)."""
    offsets = np.zeros(len(clouds) + 1, np.int64)
    offsets[1:] = np.cumsum([len(c) for c in clouds])
    w = np.asarray(w)
    return dict(
        sensor=preset,
        model_input=model_input or model_input_sensor(model, preset),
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
