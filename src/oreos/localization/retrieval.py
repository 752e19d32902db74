"""Retrieval: the map places nearest a query's place descriptor, re-ranked by the aligned orientation descriptor.

Stage ``descriptors -> map`` of the pipeline. The first stage ranks the map
by the Euclidean distance of the place descriptors ``v`` (a kNN index, see
:class:`oreos.map.place_map.DescriptorIndex`). A model with a yaw-equivariant
orientation descriptor (``oreos-eq``: ``w`` is ``(C, cols)``, rolled by a
yaw) can re-rank the first ``n`` candidates by their *aligned similarity*:
the peak over every circular shift of the cross-correlation of ``w_query``
and ``w_map`` (both zero-mean and unit-norm, so the peak lies in [-1, 1]).
It is Scan Context's idea — compare two scans at their best relative yaw —
on learned features instead of max heights, and the shift at the peak is the
yaw estimate of that candidate for free.

Torch-free: the correlations are numpy FFTs for the ONNX runtime, the torch model's own for a torch
model (:mod:`oreos.models.inference`); either way numpy arrays come back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.models import inference

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel


def can_rerank(model: DescriptorModel) -> bool:
    """Whether the model's ``w`` supports aligned re-ranking (a circular ``correlation`` and a yaw read from it)."""
    return (callable(getattr(model, "correlation", None)) and callable(getattr(model, "yaw_from_correlation", None))
            and hasattr(model, "deg_per_w_col"))


@dataclass(frozen=True)
class Reranked:
    """Candidates of one query, best first."""

    indices: np.ndarray
    """(n,) int64 map place indices."""
    similarity: np.ndarray
    """(n,) float64 aligned similarity (peak correlation) in [-1, 1]."""
    delta_deg: np.ndarray
    """(n,) float64 yaw of the query in each place's frame at the peak (whole columns)."""
    correlation: np.ndarray | None = None
    """(n, cols') float32 the correlation curves, in the same order (for the model's sub-column yaw and confidence)."""

    @property
    def distances(self) -> np.ndarray:
        """``1 - similarity``: lower is more similar, like a descriptor distance."""
        return 1.0 - self.similarity


def correlations(model: DescriptorModel, w_query: Any, w_places: Any, *, places_normalized: bool = False) -> np.ndarray:
    """Correlation curves ``(n, cols')`` of one query's ``w (C, cols)`` against ``(n, C, cols)`` places.

    ``places_normalized``: the places' ``w`` are the model's own (normalised) output, as a map stores them.
    """
    wq = np.asarray(w_query, dtype=np.float32)
    wm = np.asarray(w_places, dtype=np.float32)
    if wm.shape[0] == 0:
        return np.zeros((0, wq.shape[-1]), np.float32)
    # the query broadcasts: its FFT is taken once, not once a place
    return inference.correlation(model, wq[None], wm, map_normalized=places_normalized)


def _peaks(model: DescriptorModel, corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if corr.shape[0] == 0:
        return np.zeros(0), np.zeros(0)
    shift = corr.argmax(axis=-1)
    peak = np.take_along_axis(corr, shift[:, None], -1)[:, 0]
    delta = np.remainder(shift.astype(np.float32) * np.float32(model.deg_per_w_col) + np.float32(180.0),
                         np.float32(360.0)) - np.float32(180.0)
    return peak.astype(np.float64), delta.astype(np.float64)


def aligned_similarity(model: DescriptorModel, w_query: Any, w_places: Any) -> tuple[np.ndarray, np.ndarray]:
    """Peak correlation ``(n,)`` and the yaw at the peak ``(n,)`` of one query's ``w (C, cols)`` against ``(n, C, cols)``."""
    return _peaks(model, correlations(model, w_query, w_places))


def rerank(model: DescriptorModel, w_query: Any, candidates: np.ndarray, w_map: Any, *,
           places_normalized: bool = True) -> Reranked:
    """Order ``candidates`` (map indices from the ``v`` search) by aligned similarity, best first.

    Ties keep the order of the ``v`` search (a stable sort). ``w_map`` holds the model's own output
    (a map's stored ``w``), already normalised; ``places_normalized=False`` for any other array.
    """
    candidates = np.asarray(candidates, dtype=np.int64)
    corr = correlations(model, w_query, np.asarray(w_map[candidates], dtype=np.float32),
                        places_normalized=places_normalized)
    sim, delta = _peaks(model, corr)
    order = np.argsort(-sim, kind="stable")
    return Reranked(indices=candidates[order], similarity=sim[order], delta_deg=delta[order],
                    correlation=corr[order])
