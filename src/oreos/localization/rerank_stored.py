"""Re-ranking from the spectra a map stores (:mod:`oreos.map.spectra`): the query's FFT once, one inverse FFT a place.

The same aligned similarity as :func:`oreos.localization.retrieval.rerank`, numpy only: the correlation
``irfft(sum_c Q_c conj(M_c))`` of the query's normalised ``w`` (zero mean over azimuth per channel, unit norm,
as the model's own ``correlation`` normalises it) with each candidate's stored spectra ``M``, float32 as there;
the same peaks, the same stable order (ties keep the ``v`` search's), the curves handed on for the model's
sub-column yaw. Measured on 50 candidates of ``oreos-eq`` (``(8, 900)``): the torch path computes 51 forward FFTs
a query, this one 1 forward and 50 inverse ones.
"""

from __future__ import annotations

import numpy as np
import torch

from oreos.localization.retrieval import Reranked
from oreos.models.base import DescriptorModel


def query_spectrum(w_query: np.ndarray) -> np.ndarray:
    """``rfft`` along azimuth of the query's ``w (C, cols)``, normalised first; complex64 ``(C, cols // 2 + 1)``."""
    q = np.asarray(w_query, dtype=np.float32)
    q = q - q.mean(axis=-1, keepdims=True)
    q = q / np.float32(max(float(np.linalg.norm(q)), 1e-12))
    return np.fft.rfft(q, axis=-1)


def spectra_correlation(q_spectrum: np.ndarray, spectra: np.ndarray, cols: int) -> np.ndarray:
    """Correlation curves ``(n, cols)`` float32 of a query's spectrum ``(C, F)`` against ``(n, C, F)`` places'.

    ``corr[j, s] = sum_c sum_n w_j[c, n] w_q[c, (n + s) % cols]`` (the convention of
    :func:`oreos.models.circular.circular_correlation`).
    """
    if len(spectra) == 0:
        return np.zeros((0, cols), np.float32)
    # sum_c conj(Q_c) M_c is the conjugate of sum_c Q_c conj(M_c): conjugating the query (C x F) and the sum
    # (n x F) costs less than conjugating every place's spectra (n x C x F)
    # (n, C, F) products summed over C: 0.16 ms for 50 places of (8, 451), against 0.41 ms through np.einsum
    cross = (spectra * np.conj(q_spectrum)[None]).sum(axis=1)
    return np.fft.irfft(np.conj(cross), n=cols, axis=-1).astype(np.float32, copy=False)


def rerank_spectra(model: DescriptorModel, w_query: np.ndarray, candidates: np.ndarray,
                   spectra: np.ndarray) -> Reranked:
    """Order ``candidates`` by aligned similarity from their stored ``spectra`` (``(n, C, F)``, in the order of
    ``candidates``), best first; what :func:`~oreos.localization.retrieval.rerank` gives from their ``w``."""
    candidates = np.asarray(candidates, dtype=np.int64)
    w_query = np.asarray(w_query)
    corr = spectra_correlation(query_spectrum(w_query), np.asarray(spectra), int(w_query.shape[-1]))
    if len(corr):
        shift = corr.argmax(axis=-1)
        sim = corr[np.arange(len(corr)), shift].astype(np.float64)
        deg = np.float32(model.deg_per_w_col)
        delta = (np.remainder(shift.astype(np.float32) * deg + np.float32(180.0), np.float32(360.0))
                 - np.float32(180.0)).astype(np.float64)
    else:
        sim, delta = np.zeros(0), np.zeros(0)
    order = np.argsort(-sim, kind="stable")
    return Reranked(indices=candidates[order], similarity=sim[order], delta_deg=delta[order],
                    correlation=torch.from_numpy(np.ascontiguousarray(corr[order])))
