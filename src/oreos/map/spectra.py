"""The spectra of a map's orientation descriptors, stored for re-ranking: ``rfft`` of each scan's ``w`` along azimuth.

Re-ranking (:mod:`oreos.localization.retrieval`) correlates the query's ``w`` with each candidate's over every
column shift, through the FFT: ``irfft(sum_c Q_c conj(M_c))``. The map places' half of it, ``M = rfft(w)``, is the
same for every query, so a map of layout 3 (:data:`oreos.map.manifest.MAP_LAYOUT`) stores it beside ``w``
(``w_rfft.npy``, ``(S, C, cols // 2 + 1)`` complex64, computed in float32 from the stored float16 ``w``, as the
re-ranking itself computes it), and a query takes only its own FFT and one inverse. complex64, not float16 parts:
float16 would round the spectra by about 1e-3 of their size, which can swap two candidates whose aligned
similarities lie closer than that (among 50 re-ranked places, it happens), and the 28.9 kB a place of
``oreos-eq``'s ``(8, 900)`` ``w`` keep a place well inside its disk budget.

Only a ``w`` with an azimuth axis has spectra (:func:`has_azimuth`: ``(S, C, cols)``, ``oreos-eq``); models whose
``w`` is a flat vector (``oreos``, ``locnet``) store none. A map without them (layout 1-2, made before) still
loads; its re-ranking computes the map side of the FFT per query, as before, and ``oreos map index MAP`` (or any
``oreos map`` operation, or a rebuild) adds them.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from oreos.map.store import CHUNK_BYTES, chunks_of

SPECTRA_ARRAY = "w_rfft"
SPECTRA_DTYPE = "complex64"


def has_azimuth(w_shape: tuple[int, ...] | list[int]) -> bool:
    """Whether a map's ``w`` of shape ``w_shape`` (scans first) has an azimuth axis to take spectra along."""
    return len(w_shape) >= 3 and int(w_shape[-1]) >= 2


def spectra_shape(w_shape: tuple[int, ...] | list[int]) -> tuple[int, ...]:
    """Shape of the spectra of a ``w`` of shape ``w_shape``: the last axis ``cols // 2 + 1``."""
    return (*(int(s) for s in w_shape[:-1]), int(w_shape[-1]) // 2 + 1)


def w_spectra(w: np.ndarray) -> np.ndarray:
    """``rfft`` along the last axis of ``w`` (any float dtype; float32 arithmetic), complex64."""
    return np.fft.rfft(np.asarray(w, dtype=np.float32), axis=-1).astype(np.complex64, copy=False)


def spectra_chunks(w: Any) -> Iterator[np.ndarray]:
    """The spectra of ``w`` (an array, memory map or :class:`~oreos.map.store.Rows`), chunk by chunk (bounded memory)."""
    row_bytes = max(1, int(np.prod(w.shape[1:])) * 8)  # a row's float32 copy and its complex64 spectra
    for chunk in chunks_of(w, max(1, CHUNK_BYTES // row_bytes)):
        yield w_spectra(chunk)
