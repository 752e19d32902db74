"""Opening training and validation data: folders -> cached sequences with world ids.

Each path given is one *world*: either one dataset folder (a KITTI sequence,
an NCLT session, a folder of scans with poses) or a KITTI-layout root with a
``sequences/`` folder, whose sequences are sessions of the same world sharing
one pose frame (the simulator's output, ``oreos simulate``). Positives and
hard negatives are only drawn within a world.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.base import ScanDataset, sequence_folders
from oreos.datasets.factory import open_dataset
from oreos.errors import DatasetError, SensorError
from oreos.sensors.lookup import get_sensor
from oreos.sensors.presets import SensorPreset
from oreos.training.cache import CachedSequence, cache_dataset

ProgressFn = Callable[[str, int, int], None]


def open_world(path: str | Path, sensor: str | None = None, source: dict[str, Any] | None = None) -> list[ScanDataset]:
    """The datasets (sessions) of one world folder, see the module docstring.

    ``source``: more arguments of :func:`oreos.datasets.factory.open_dataset` for a world that is one dataset (a
    ROS bag's ``topic`` / ``pose_topic`` / ``poses_file``).
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such data folder")
    seq_root = path / "sequences"
    if seq_root.is_dir():
        seqs = sequence_folders(path)
        if not seqs:
            raise DatasetError(f"{seq_root}: no sequence folders inside")
        return [open_dataset(p, sensor=sensor) for p in seqs]
    return [open_dataset(path, sensor=sensor, **(source or {}))]


def world_info(path: str | Path, datasets: Sequence[ScanDataset]) -> dict[str, Any]:
    """What to record about a world in the weights: its folder name, sessions, frames, and
    the simulator's JSON metadata if there is one (no absolute paths). Hidden files are skipped: oreos's
    ownership marker (:data:`oreos.storage.layouts.MARKER`) lists every file of the world, 22 kB a world."""
    path = Path(path)
    info: dict[str, Any] = {"name": path.name, "sessions": len(datasets), "frames": sum(len(d) for d in datasets)}
    metas = {}
    for js in sorted(path.glob("*.json")):
        if js.name.startswith("."):
            continue
        try:
            metas[js.name] = json.loads(js.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    if metas:
        info["metadata"] = metas
    return info


def world_lidar(path: str | Path, datasets: Sequence[ScanDataset], data_sensor: str | None = None) -> SensorPreset:
    """The LiDAR of a world's scans: the user's ``--sensor`` (a preset or a sensor file), else the simulator's
    record (``simulation.json``), else its datasets' own, else the HDL-64E (a KITTI sequence)."""
    if data_sensor:
        return get_sensor(data_sensor)
    sim = Path(path) / "simulation.json"
    if sim.is_file():
        try:
            name = json.loads(sim.read_text()).get("sensor")
        except (OSError, json.JSONDecodeError):
            name = None
        if isinstance(name, str):
            try:
                return get_sensor(name)
            except SensorError:
                pass  # a world of a sensor file no longer there: its datasets' own below
    own = next((d.sensor for d in datasets if d.sensor), None)
    try:
        return get_sensor(own or "hdl64")
    except SensorError:
        return get_sensor("hdl64")


def lidar_traits(lidar: SensorPreset, image_sensor: SensorPreset) -> tuple[np.ndarray, float]:
    """How training treats scans of ``lidar`` seen through ``image_sensor``'s projection: the image row of each
    of its beams (the ``rings`` damage) and the largest yaw to a positive (half a limited field of view)."""
    from oreos.training.augment import beam_rows

    max_yaw = math.inf if lidar.full_circle else 0.5 * lidar.azimuth_span_deg
    return beam_rows(lidar, image_sensor), max_yaw


def load_worlds(
    paths: Sequence[str | Path],
    sensor: str,
    cache_dir: str | Path | None,
    progress: ProgressFn | None = None,
    source: dict[str, Any] | None = None,
    data_sensor: str | None = None,
) -> tuple[list[tuple[CachedSequence, int]], list[dict[str, Any]], list[SensorPreset]]:
    """Cache every session of every world; returns ``[(sequence, world id)]``, the worlds' info and their LiDARs
    (:func:`world_lidar`; the info records its name).

    ``sensor``: the projection the model reads (its config's); ``data_sensor``: the LiDAR of the data, the user's
    (``oreos train --sensor``; default: each dataset's own, else ``sensor``), which the model sees through
    ``sensor``'s projection as the map builder and the localizer do. ``source``: see :func:`open_world`
    (applies to the worlds that are one dataset, such as a bag).
    """
    preset = get_sensor(sensor)
    out: list[tuple[CachedSequence, int]] = []
    infos = []
    lidars: list[SensorPreset] = []
    for g, p in enumerate(paths):
        datasets = open_world(p, sensor=data_sensor or preset.name, source=source)
        info = world_info(p, datasets)
        lidars.append(world_lidar(p, datasets, data_sensor))
        info["sensor"] = lidars[-1].name
        infos.append(info)
        for ds in datasets:
            label = f"{Path(p).name}/{ds.name}"

            def cb(done: int, total: int, label: str = label) -> None:
                if progress is not None:
                    progress(label, done, total)

            out.append((cache_dataset(ds, preset, cache_dir, cb), g))
    return out, infos, lidars
