"""What a map is made of: the model's identity, the scans' network inputs and descriptors, the frames chosen.

Used by :meth:`oreos.map.place_map.PlaceMap.build` and the localizer (which
describe scans the same way) and re-exported by :mod:`oreos.map.place_map`.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import ConfigError, SensorError
from oreos.models.inference import describe
from oreos.sensors.fit import (  # noqa: F401 (image_fill, outside_fov_share, row_share re-exported: first defined here)
    FOV_MARGIN_DEG,
    OWN_OUTSIDE_SHARE,
    OWN_SHARE,
    ScanFit,
    image_fill,
    outside_fov_share,
    row_share,
)
from oreos.sensors.fit import scan_fit as sensor_scan_fit
from oreos.sensors.lookup import get_sensor
from oreos.sensors.projection import normalize_range, project
from oreos.sensors.presets import SensorPreset

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel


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
def model_input_sensor(model: DescriptorModel, sensor: SensorPreset | None = None) -> SensorPreset:
    """The projection the model reads its input through, whatever LiDAR the scans come from.

    A model takes range images of one size, made by its own sensor's projection (the shipped models: the
    64 x 900 HDL-64E image, ``docs/cross_sensor.md`` says why every sensor is projected into it). A model
    whose config names a sensor that is no preset here (trained on a sensor file) reads ``sensor`` when
    that has the model's image size.
    """
    cfg = model.config
    try:
        own: SensorPreset | None = get_sensor(cfg.sensor)
    except SensorError:
        own = None
    if own is not None and (own.rows, own.cols) == (cfg.rows, cfg.cols):
        return own
    if sensor is not None and (sensor.rows, sensor.cols) == (cfg.rows, cfg.cols):
        return sensor
    raise SensorError(
        f"the {cfg.arch!r} model reads {cfg.rows}x{cfg.cols} range images of its sensor {cfg.sensor!r}, which is no "
        "preset here; give the sensor file it was trained with as --sensor")


def sensor_rows_view(sensor: SensorPreset, model: DescriptorModel) -> SensorPreset:
    """The other way a model could see ``sensor``: an image of the model's size over the sensor's own field of
    view (its vertical field, and its columns for a limited one), instead of the model's own projection. Kept
    to measure the choice (``benchmarks/cross_sensor.py``, ``docs/cross_sensor.md``); maps record it whole."""
    from dataclasses import replace

    cfg = model.config
    return replace(sensor, name=f"{sensor.name}-view{cfg.rows}x{cfg.cols}", rows=cfg.rows, cols=cfg.cols,
                   beam_elevations_deg=(), beam_z_offsets_m=(), max_range_m=float(cfg.max_range_m),
                   description=f"{sensor.name}'s field of view in the {cfg.arch} model's {cfg.rows}x{cfg.cols} image")


def check_model_sensor(model: DescriptorModel, sensor: SensorPreset) -> None:
    """The model input's range image (``sensor``: a map's ``model_input``) must have the size the model takes."""
    cfg = model.config
    if (sensor.rows, sensor.cols) != (cfg.rows, cfg.cols):
        raise SensorError(
            f"the {cfg.arch!r} model reads {cfg.rows}x{cfg.cols} range images (sensor {cfg.sensor!r}) but the map's "
            f"model input {sensor.name!r} is {sensor.rows}x{sensor.cols}: a map of another model"
        )


def scan_to_input(points: np.ndarray, sensor: SensorPreset, max_range_m: float) -> np.ndarray:
    """Points -> the normalised (rows, cols) float32 network input (``sensor``: the model's input projection)."""
    return normalize_range(project(points, sensor), max_range_m)


SCAN_FIT_KEYS: tuple[str, ...] = ("median_image_fill", "median_outside_fov", "median_row_share")
"""The map's build record of how its own scans fit its sensor (medians over the places), in the order of
:func:`scan_fit`; the localizer's sensor checks compare a query with them (:mod:`oreos.localization.scan_checks`,
:mod:`oreos.sensors.fit`)."""


def scan_fit(points: np.ndarray, image: np.ndarray, sensor: SensorPreset) -> tuple[float, float, float]:
    """How one scan fits ``sensor`` (``image``: its range image in ``sensor``): pixel fill, the share of its
    points outside the field of view and row share (:func:`oreos.sensors.fit.scan_fit`)."""
    fit = sensor_scan_fit(points, sensor, image)
    return fit.fill, fit.outside_fov, fit.row_share


def median_fit(fits: Sequence[Sequence[float]]) -> dict[str, float]:
    """The build record of :data:`SCAN_FIT_KEYS` from the places' :func:`scan_fit`."""
    med = np.median(np.asarray(fits, dtype=np.float64).reshape(-1, len(SCAN_FIT_KEYS)), axis=0)
    return {key: round(float(m), 4) for key, m in zip(SCAN_FIT_KEYS, med)}


def reference_fit(build: dict[str, Any]) -> ScanFit:
    """How a map's own scans fit its sensor, from its build record (a map built before a key: the sensor's own).

    The record holds no column share: a map of the sensor's own scans (few points outside its field of view,
    nearly all rows filled) is held to the column check as ``project`` is; one of another LiDAR's scans
    (the old maps of other LiDARs in the model's projection) is not, its scans' columns being unknown.
    """
    def get(key: str, default: float) -> float:
        value = build.get(key)
        return default if value is None else float(value)

    outside, rows = get("median_outside_fov", 0.0), get("median_row_share", 1.0)
    own = outside <= OWN_OUTSIDE_SHARE and rows >= OWN_SHARE
    return ScanFit(outside, rows, 1.0 if own else 0.0, get("median_image_fill", 0.0))


def describe_images(model: DescriptorModel, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v, w)`` as float32 numpy arrays for a ``(B, rows, cols)`` batch of inputs (a torch model or the
    ONNX runtime: :func:`oreos.models.inference.describe`)."""
    return describe(model, images)


# --------------------------------------------------------------------------- frame selection
_RANGE = re.compile(r"^(\d+)(?:-(\d+)(?::(\d+))?)?$")
MAX_LISTED_FRAMES = 10_000_000
"""The most frame numbers :func:`parse_frames` lists (far more than any dataset holds)."""


def frame_ranges(spec: str) -> list[range]:
    """The ranges of a spec like ``"720"``, ``"0-1000"``, ``"0-1000:5"`` or ``"1,5,100-200"``, in its order.

    Ranges are inclusive; ``:S`` takes every S-th frame number. The numbers
    are the frames' ids in their dataset (file names), not positions. No list
    of frame numbers is built, so ``0-99999999999999`` costs nothing.
    """
    out: list[range] = []
    for part in (p.strip() for p in spec.split(",")):
        m = _RANGE.match(part)
        if not m:
            raise ConfigError(f"--frames: cannot parse {part!r} in {spec!r}; use N, A-B or A-B:STEP, comma separated")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3)) if m.group(3) is not None else 1
        if b < a or step < 1:
            raise ConfigError(f"--frames: bad range {part!r} (need A <= B and STEP >= 1)")
        out.append(range(a, b + 1, step))
    return out


def parse_frames(spec: str) -> list[int]:
    """The frame numbers of a spec (see :func:`frame_ranges`), sorted, each once; a spec naming more than
    :data:`MAX_LISTED_FRAMES` is refused rather than listed."""
    ranges = frame_ranges(spec)
    count = sum(len(r) for r in ranges)
    if count > MAX_LISTED_FRAMES:
        raise ConfigError(f"--frames: {spec!r} names {count} frames, more than the {MAX_LISTED_FRAMES:,} a list "
                          "of them may hold")
    return sorted({f for r in ranges for f in r})


def _range_text(r: range) -> str:
    """A range as its spec was typed (``720``, ``0-1000``, ``0-1000:5``)."""
    if len(r) == 1 and r.step == 1:
        return str(r.start)
    return f"{r.start}-{r.stop - 1}" + (f":{r.step}" if r.step != 1 else "")


def select_frames(dataset: Any, frames: str | Sequence[int] | None, every_m: float | None) -> np.ndarray:
    """Positions in ``dataset`` of the map places: the frames asked for, then spaced by ``every_m``.

    A spec that selects none of the dataset's frames, or a range of it that runs past the dataset's last
    frame, is a :class:`~oreos.errors.ConfigError` naming the range and the dataset's frame count.
    """
    from oreos.datasets.sampling import sample_by_distance

    n = len(dataset)
    if frames is None:
        positions = np.arange(n)
    elif isinstance(frames, str):
        ranges = frame_ranges(frames)
        ids = [int(f) for f in dataset.frame_ids]  # ints: ``f in range`` is O(1) for an int only
        positions = np.asarray([i for i, f in enumerate(ids) if any(f in r for r in ranges)], dtype=np.int64)
        if len(positions) == 0:
            raise ConfigError(f"--frames: {frames!r} selects none of the {n} frames of {dataset.name} "
                              f"(its frame numbers run {min(ids, default='-')}..{max(ids, default='-')})")
        past = next((r for r in ranges if r[-1] > max(ids)), None)
        if past is not None:
            raise ConfigError(f"--frames: {_range_text(past)} runs past the last frame of {dataset.name}: its {n} "
                              f"frames are numbered {min(ids)}..{max(ids)}")
    else:
        wanted = {int(f) for f in frames}
        positions = np.asarray([i for i, f in enumerate(dataset.frame_ids) if f in wanted], dtype=np.int64)
        if len(positions) == 0:
            raise ConfigError(
                f"--frames selects none of the {n} frames of {dataset.name} "
                f"(its frame numbers run {min(dataset.frame_ids)}..{max(dataset.frame_ids)})"
            )
    if every_m:
        positions = sample_by_distance(dataset.positions_xy(), float(every_m), candidates=positions)
    return positions
