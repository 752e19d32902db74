"""A learned model ranked the way the localizer ranks: ``v`` first, then the aligned correlation of ``w``.

:class:`RerankedMethod` is the ``/ rerank`` row of the benchmark as an evaluation
:class:`~oreos.baselines.base.Method`: the first ``n`` places by ``v`` are
re-ordered by :func:`oreos.localization.retrieval.rerank` (the localizer's own
function), and the yaw of a re-ranked place comes from its correlation curve
(``model.yaw_from_correlation``), as :class:`~oreos.localization.localizer.Localizer`
reads it. The search and the re-ranking are timed together as ``nn_search``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from oreos.baselines.base import Method, Retrieval, top_k_euclidean
from oreos.baselines.deep import DeepDescriptor, DeepMethod
from oreos.errors import ConfigError
from oreos.localization.retrieval import Reranked, can_rerank, rerank
from oreos.models import inference
from oreos.models.base import DescriptorModel

UNRANKED_DISTANCE = 2.0
"""Distance given to places past the re-ranked ones (kept in the ``v`` order): above every ``1 - similarity``."""


class RerankedMethod(Method):
    """``model``'s ``v`` search re-ranked over its first ``n`` places by ``w`` (a yaw-equivariant model only)."""

    has_yaw = True

    def __init__(self, name: str, model: DescriptorModel, n: int = 50) -> None:
        super().__init__()
        if not can_rerank(model):
            raise ConfigError(f"method {name!r}: the {model.config.arch!r} model's w cannot re-rank "
                              "(re-ranking needs a yaw-equivariant w, as oreos-eq's)")
        if n < 2:
            raise ConfigError(f"method {name!r}: re-ranking needs at least 2 places, got {n}")
        self.name, self.n, self.model = name, int(n), model
        self.base = DeepMethod(name, model)
        self.timer = self.base.timer  # one timer: the base's projection and CNN are this row's too
        self._w = np.zeros((0,), dtype=np.float32)
        self._last: tuple[DeepDescriptor, Reranked] | None = None

    def describe(self, points: np.ndarray) -> DeepDescriptor:
        return self.base.describe(points)

    def descriptor_bytes(self, descriptor: DeepDescriptor) -> int:
        return self.base.descriptor_bytes(descriptor)

    def build_map(self, descriptors: Sequence[DeepDescriptor], load_points: Callable[[int], np.ndarray]) -> None:
        self.base.build_map(descriptors, load_points)
        self._w = np.stack([d.w.float().numpy() for d in descriptors]).astype(np.float32)
        self._last = None

    def retrieve(self, query: DeepDescriptor, k: int) -> Retrieval:
        m = len(self._w)
        with self.timer("nn_search"):
            pool = top_k_euclidean(query.v, self.base._v, max(k, min(self.n, m)))
            ranked = rerank(self.model, query.w.float(), pool.indices[:self.n], self._w)
            k = min(k, m)
            top = min(k, len(ranked.indices))
            rest = pool.indices[top:k]  # fewer re-ranked places than k: the rest keeps the v order, ranked last
            indices = np.r_[ranked.indices[:top], rest].astype(np.int64)
            distances = np.r_[ranked.distances[:top], np.full(len(rest), UNRANKED_DISTANCE)].astype(np.float64)
        self._last = (query, ranked)
        return Retrieval(indices=indices, distances=distances)

    def estimate_yaw(self, query: DeepDescriptor, map_index: int) -> float | None:
        last = self._last
        if last is None or last[0] is not query:
            return self.base.estimate_yaw(query, map_index)
        at = np.flatnonzero(last[1].indices == map_index)
        if not len(at) or last[1].correlation is None:
            return self.base.estimate_yaw(query, map_index)
        with self.timer("yaw"):  # the localizer's own call: the correlation is a numpy array (either runtime)
            delta, _conf = inference.yaw_from_correlation(self.model, last[1].correlation[int(at[0]):int(at[0]) + 1])
        value = float(delta[0])
        return value if np.isfinite(value) else None

    def describe_map(self, points: np.ndarray) -> Any:
        return self.base.describe_map(points)
