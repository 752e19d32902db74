"""A learned :class:`~oreos.models.base.DescriptorModel` (OREOS, oreos-eq, LocNet, LocNet++)
behind the common :class:`~oreos.baselines.base.Method` interface.

Stages: ``preprocessing`` (spherical projection + normalisation), ``cnn``
(one forward pass at batch 1), ``nn_search`` (exact Euclidean kNN over ``v``),
``yaw`` (the model's yaw estimate from ``w``; skipped for models without yaw).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from oreos.baselines.base import Method, Retrieval, top_k_euclidean
from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel
from oreos.sensors.projection import normalize_range, project
from oreos.sensors.lookup import get_sensor


@dataclass(frozen=True)
class DeepDescriptor:
    v: np.ndarray
    """(Dv,) float32 place descriptor."""
    w: torch.Tensor
    """The orientation descriptor, as the model returns it, without the batch axis."""


class _ProjectionCache:
    """The last scan's normalised range image, shared by every DeepMethod of a run.

    The evaluation hands the same rotated query to several range-image methods;
    projecting it once saves CPU. A hit still charges each method the measured
    projection time, so the per-method runtime table stays what a method
    running alone would cost.
    """

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._points: np.ndarray | None = None
        self._image: np.ndarray | None = None
        self._ms = 0.0

    def get(self, points: np.ndarray, sensor, max_range_m: float) -> tuple[np.ndarray, float, bool]:
        key = (sensor.name, sensor.rows, sensor.cols, float(max_range_m), points.shape)
        if self._key == key and self._points is points:
            return self._image, self._ms, True  # type: ignore[return-value]
        t0 = time.perf_counter()
        image = normalize_range(project(points, sensor), max_range_m)
        ms = (time.perf_counter() - t0) * 1000.0
        self._key, self._points, self._image, self._ms = key, points, image, ms
        return image, ms, False


_PROJECTIONS = _ProjectionCache()


class DeepMethod(Method):
    """A descriptor network: project, describe, kNN over ``v``, yaw from ``w``."""

    def __init__(self, name: str, model: DescriptorModel, *, sensor: str | None = None) -> None:
        super().__init__()
        self.name = name
        self.model = model.eval()
        self.has_yaw = bool(getattr(model, "has_yaw", True))
        cfg = model.config
        self.sensor = get_sensor(sensor or cfg.sensor)
        if (self.sensor.rows, self.sensor.cols) != (cfg.rows, cfg.cols):
            raise ConfigError(
                f"method {name!r}: the model expects {cfg.rows}x{cfg.cols} images but sensor "
                f"{self.sensor.name!r} projects to {self.sensor.rows}x{self.sensor.cols}"
            )
        self.max_range_m = float(cfg.max_range_m)
        self._v = np.zeros((0, cfg.place_dim), dtype=np.float32)
        self._w: list[torch.Tensor] = []

    def describe(self, points: np.ndarray) -> DeepDescriptor:
        image, ms, _hit = _PROJECTIONS.get(points, self.sensor, self.max_range_m)
        self.timer.add("preprocessing", ms)
        x = torch.from_numpy(image)[None, None]
        with self.timer("cnn"), torch.inference_mode():
            v, w = self.model(x)
        return DeepDescriptor(v=v[0].float().numpy().copy(), w=w[0].clone())

    def descriptor_bytes(self, descriptor: DeepDescriptor) -> int:
        return int(descriptor.v.nbytes + descriptor.w.numel() * descriptor.w.element_size())

    def build_map(self, descriptors: Sequence[DeepDescriptor], load_points: Callable[[int], np.ndarray]) -> None:
        if not descriptors:
            raise ConfigError("the map holds no places")
        self._v = np.stack([d.v for d in descriptors]).astype(np.float32)
        self._w = [d.w for d in descriptors]

    def retrieve(self, query: DeepDescriptor, k: int) -> Retrieval:
        with self.timer("nn_search"):
            return top_k_euclidean(query.v, self._v, k)

    def estimate_yaw(self, query: DeepDescriptor, map_index: int) -> float | None:
        if not self.has_yaw:
            return None
        with self.timer("yaw"), torch.inference_mode():
            delta, _conf = self.model.estimate_yaw(query.w[None], self._w[map_index][None])
        value = float(delta[0])
        return value if np.isfinite(value) else None
