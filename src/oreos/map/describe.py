"""What a map is made of: the model's identity, the scans' network inputs and descriptors, the frames chosen.

Used by :meth:`oreos.map.place_map.PlaceMap.build` and the localizer (which
describe scans the same way) and re-exported by :mod:`oreos.map.place_map`.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import ConfigError, SensorError
from oreos.models.inference import describe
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
def check_model_sensor(model: DescriptorModel, sensor: SensorPreset) -> None:
    """The sensor's range image must have the size the model was built for."""
    cfg = model.config
    if (sensor.rows, sensor.cols) != (cfg.rows, cfg.cols):
        raise SensorError(
            f"the {cfg.arch!r} model expects {cfg.rows}x{cfg.cols} range images (sensor {cfg.sensor!r}) "
            f"but sensor {sensor.name!r} gives {sensor.rows}x{sensor.cols}; with sensor {cfg.sensor!r} the model "
            "sees any LiDAR's scans through its own projection (docs/cross_sensor.md)"
        )


def scan_to_input(points: np.ndarray, sensor: SensorPreset, max_range_m: float) -> np.ndarray:
    """Points -> the normalised (rows, cols) float32 network input."""
    return normalize_range(project(points, sensor), max_range_m)


def image_fill(image: np.ndarray) -> float:
    """Share of the image's pixels that hold a return (the map records its scans' median)."""
    return float((image > 0).mean())


def row_share(image: np.ndarray) -> float:
    """Share of the image's rows with at least 2% of their pixels filled (the map records its scans' median)."""
    return float(((image > 0).mean(axis=1) >= 0.02).mean())


FOV_MARGIN_DEG = 3.0
"""A point is outside a sensor's vertical field of view when it lies more than this beyond it."""


def outside_fov_share(xyz: np.ndarray, sensor: SensorPreset, margin_deg: float = FOV_MARGIN_DEG) -> float:
    """Share of the points within ``sensor``'s range (``(N, 3)``, beyond 0.5 m) whose elevation lies more than
    ``margin_deg`` outside its vertical field of view; 0 for no such point."""
    xyz = np.asarray(xyz[:, :3], dtype=np.float32)
    r2 = np.einsum("ij,ij->i", xyz, xyz)
    in_range = (r2 > max(sensor.min_range_m, 0.5) ** 2) & (r2 < sensor.max_range_m**2)
    if not in_range.any():
        return 0.0
    # elevation outside [fov_down - margin, fov_up + margin]  <=>  z / r outside [sin(lo), sin(hi)]
    z, r = xyz[in_range, 2], np.sqrt(r2[in_range])
    lo = math.sin(math.radians(max(sensor.fov_down_deg - margin_deg, -90.0)))
    hi = math.sin(math.radians(min(sensor.fov_up_deg + margin_deg, 90.0)))
    return float(((z > hi * r) | (z < lo * r)).mean())


SCAN_FIT_KEYS: tuple[str, ...] = ("median_image_fill", "median_outside_fov", "median_row_share")
"""The map's build record of how its own scans fit its sensor (medians over the places), in the order of
:func:`scan_fit`; the localizer's sensor checks compare a query with them (:mod:`oreos.localization.scan_checks`)."""


def scan_fit(points: np.ndarray, image: np.ndarray, sensor: SensorPreset) -> tuple[float, float, float]:
    """How one scan fits ``sensor``: its image's pixel fill, the share of its points outside the vertical field
    of view (every 4th point: exact enough) and its image's row share."""
    return image_fill(image), outside_fov_share(np.asarray(points)[::4], sensor), row_share(image)


def median_fit(fits: Sequence[Sequence[float]]) -> dict[str, float]:
    """The build record of :data:`SCAN_FIT_KEYS` from the places' :func:`scan_fit`."""
    med = np.median(np.asarray(fits, dtype=np.float64).reshape(-1, len(SCAN_FIT_KEYS)), axis=0)
    return {key: round(float(m), 4) for key, m in zip(SCAN_FIT_KEYS, med)}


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
