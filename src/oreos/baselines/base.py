"""The one interface every evaluated method implements.

OREOS, oreos-eq, LocNet, LocNet++, FPFH + RANSAC and Scan Context all sit
behind :class:`Method`, so that the evaluation protocols treat them alike:

1. ``describe(points)`` turns one scan into the method's descriptor (any
   object; the method alone reads it);
2. ``build_map(descriptors, load_points)`` indexes the map places' descriptors
   (``load_points(i)`` reads map place ``i``'s scan, for methods that need the
   raw points later, e.g. FPFH);
3. ``retrieve(query, k)`` returns the ``k`` best map places, best first, with
   a distance each (lower = more similar);
4. ``estimate_yaw(query, map_index)`` returns the yaw difference ``delta_deg``
   of the query relative to that map place (the yaw of the query's pose in the
   map scan's frame, ``p_map = Rz(delta) p_query``, see
   :mod:`oreos.sensors.projection`), or ``None`` when the method has no yaw;
   ``estimate_pose`` turns it into the 4x4 initial guess of the shared ICP.

Each call is timed into ``method.timer`` under the paper's Table I stage
names (:data:`STAGES`).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from oreos.errors import ConfigError
from oreos.geometry import rot_z

STAGES: tuple[str, ...] = (
    "preprocessing",
    "feature_extraction",
    "cnn",
    "nn_search",
    "yaw",
    "ransac",
    "icp",
)
"""Stage names of the runtime table, in the order of the paper's Table I
(``yaw`` is the paper's "FCN" column: the yaw estimation step of any method)."""


class StageTimer:
    """Collects wall-clock durations per stage, in milliseconds."""

    def __init__(self) -> None:
        self.samples_ms: dict[str, list[float]] = defaultdict(list)

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        if stage not in STAGES:
            raise ConfigError(f"unknown timing stage {stage!r}; expected one of {', '.join(STAGES)}")
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.samples_ms[stage].append((time.perf_counter() - t0) * 1000.0)

    def add(self, stage: str, ms: float) -> None:
        self.samples_ms[stage].append(float(ms))

    def medians_ms(self) -> dict[str, float]:
        """Median ms of every stage that ran at least once."""
        return {s: float(np.median(self.samples_ms[s])) for s in STAGES if self.samples_ms.get(s)}

    def reset(self) -> None:
        self.samples_ms.clear()


@dataclass(frozen=True)
class Retrieval:
    """The best map places for one query, best first."""

    indices: np.ndarray
    """(k,) int64 map place indices."""
    distances: np.ndarray
    """(k,) float64 descriptor distances (lower = more similar)."""


def top_k_euclidean(query: np.ndarray, database: np.ndarray, k: int) -> Retrieval:
    """Exact k nearest neighbours of one vector among the rows of ``database``."""
    if database.shape[0] == 0:
        raise ConfigError("the map holds no places")
    k = min(k, database.shape[0])
    d2 = np.sum((database - query[None, :]) ** 2, axis=1)
    idx = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
    idx = idx[np.argsort(d2[idx], kind="stable")]
    return Retrieval(indices=idx.astype(np.int64), distances=np.sqrt(np.maximum(d2[idx], 0.0)).astype(np.float64))


class Method(ABC):
    """A place-recognition (and possibly yaw) method; see the module docstring."""

    name: str = "method"
    has_yaw: bool = False

    def __init__(self) -> None:
        self.timer = StageTimer()

    @abstractmethod
    def describe(self, points: np.ndarray) -> Any:
        """The descriptor of one ``(N, >=3)`` scan."""

    @abstractmethod
    def build_map(self, descriptors: Sequence[Any], load_points: Callable[[int], np.ndarray]) -> None:
        """Index the map places' descriptors (place ``i`` is ``descriptors[i]``)."""

    @abstractmethod
    def retrieve(self, query: Any, k: int) -> Retrieval:
        """The ``k`` best map places for a described query."""

    def estimate_yaw(self, query: Any, map_index: int) -> float | None:
        """Yaw difference in degrees of the query relative to a map place, or ``None``."""
        return None

    def estimate_pose(self, query: Any, map_index: int) -> np.ndarray | None:
        """Initial guess ``T_map_query`` (4x4) for ICP, or ``None`` when the method has no yaw.

        Default: the map place's position (zero translation) and :meth:`estimate_yaw`.
        Methods that estimate a full pose (FPFH + RANSAC) override it.
        """
        yaw = self.estimate_yaw(query, map_index)
        return None if yaw is None else rot_z(yaw)

    def descriptor_bytes(self, descriptor: Any) -> int | None:
        """Bytes one map place's descriptor takes in memory (None: not meaningful)."""
        return None

    def reset_timers(self) -> None:
        """Forget the timings so far (the map build is not timed)."""
        self.timer.reset()

    def timings_ms(self) -> dict[str, float]:
        """Median ms per stage of the queries so far (a composite method combines its parts)."""
        return self.timer.medians_ms()

    def describe_map(self, points: np.ndarray) -> Any:
        """Descriptor of a map scan; the same as :meth:`describe` unless a method differs."""
        return self.describe(points)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, has_yaw={self.has_yaw})"
