"""The models' non-learned maths in numpy, for inference without torch.

The same functions as the torch ones the models use, on float32 numpy arrays, so that the
inference runtime (:mod:`oreos.models.onnx_runtime`) and the localizer's re-ranking
(:mod:`oreos.localization.retrieval`) need no torch:

* :func:`fill_vertical_gaps`: :func:`oreos.models.gaps.fill_vertical_gaps`, the input
  preprocessing of ``oreos-eq`` (``fill_gaps``);
* :func:`normalize_orientation`, :func:`circular_correlation`, :func:`parabolic_peak`:
  :mod:`oreos.models.circular`'s, for the equivariant ``w`` (numpy FFT);
* :func:`yaw_from_correlation`: :meth:`oreos.models.oreos_eq.OreosEq.yaw_from_correlation`
  (sub-column peak, softmax confidence), given the model's temperature;
* :func:`yaw_from_output`: :func:`oreos.models.yaw.yaw_from_output`, the angle and confidence
  of the ``oreos`` yaw network's ``(cos, sin)`` output.

``tests/test_onnx_runtime.py`` checks each against its torch twin.
"""

from __future__ import annotations

import numpy as np

from oreos.errors import ConfigError

CONFIDENCE_HALF_WIDTH_COLS: int = 2
"""Half width, in columns of ``w``, of the window whose softmax mass is ``oreos-eq``'s confidence
(:data:`oreos.models.oreos_eq.CONFIDENCE_HALF_WIDTH_COLS`, the same number)."""


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    """Angles wrapped into [-180, 180), keeping their dtype."""
    a = np.asarray(angle_deg)
    return np.remainder(a + a.dtype.type(180.0), a.dtype.type(360.0)) - a.dtype.type(180.0)


def fill_vertical_gaps(images: np.ndarray, max_gap: int = 2, rel_tol: float = 0.15) -> np.ndarray:
    """``(..., rows, cols)`` float32 normalised range images (0 = empty) with their short vertical gaps
    filled: an empty pixel between two returns of its column at most ``max_gap`` rows apart in all, whose
    ranges agree within ``rel_tol`` of the larger, gets their linear interpolation. A new array."""
    images = np.asarray(images, dtype=np.float32)
    if max_gap <= 0 or images.shape[-2] < 3:
        return images
    rows, cols = images.shape[-2:]
    g = min(max_gap, rows - 1)
    planes = images.reshape(-1, rows, cols)
    plane, row, col = np.nonzero(planes[:, 1:-1] <= 0)
    row = row + 1  # the top and bottom rows have no return on both sides
    padded = np.pad(planes, ((0, 0), (g, g), (0, 0))).reshape(-1)  # g empty rows above and below each plane
    at = plane * ((rows + 2 * g) * cols) + (row + g) * cols + col  # each empty pixel's place in ``padded``
    above, below = padded[at - cols], padded[at + cols]
    above_d = np.ones_like(above)
    below_d = np.ones_like(below)
    for d in range(2, g + 1):  # a farther row only where the nearer ones are empty
        miss = above <= 0
        above = np.where(miss, padded[at - d * cols], above)
        above_d = np.where(miss, np.float32(d), above_d)
        miss = below <= 0
        below = np.where(miss, padded[at + d * cols], below)
        below_d = np.where(miss, np.float32(d), below_d)
    ok = ((above > 0) & (below > 0) & (above_d + below_d <= g + 1)
          & (np.abs(above - below) <= np.float32(rel_tol) * np.maximum(above, below)))
    out = planes.reshape(-1).copy()
    out[(plane * (rows * cols) + row * cols + col)[ok]] = ((above * below_d + below * above_d) / (above_d + below_d))[ok]
    return out.reshape(images.shape)


def normalize_orientation(w: np.ndarray) -> np.ndarray:
    """``(..., C, N)``: zero mean over azimuth per channel, then unit L2 norm over (channels, columns)."""
    w = np.asarray(w, dtype=np.float32)
    w = w - w.mean(axis=-1, keepdims=True)
    norm = np.sqrt(np.einsum("...ij,...ij->...", w, w))
    return w / np.maximum(norm, np.float32(1e-12))[..., None, None]


def circular_correlation(w_query: np.ndarray, w_map: np.ndarray) -> np.ndarray:
    """``corr[..., s] = sum_c sum_n w_map[..., c, n] * w_query[..., c, (n + s) % N]`` (batch dims broadcast):
    peaks at ``s = k`` when ``w_query == roll(w_map, k)``. Inputs ``(B, C, N)``; float32 ``(B, N)``."""
    wq, wm = np.asarray(w_query, dtype=np.float32), np.asarray(w_map, dtype=np.float32)
    if wq.shape[-2:] != wm.shape[-2:]:
        raise ConfigError(f"orientation descriptors do not match: query {wq.shape} vs map {wm.shape}")
    n = wq.shape[-1]
    q = np.fft.rfft(wq, axis=-1)
    m = np.fft.rfft(wm, axis=-1)
    return np.fft.irfft((q * m.conj()).sum(axis=-2), n=n, axis=-1).astype(np.float32, copy=False)


def parabolic_peak(corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Integer argmax ``(B,)`` of circular curves ``(B, N)`` and the sub-sample offset in [-0.5, 0.5] of the
    parabola through the peak and its two neighbours."""
    n = corr.shape[-1]
    idx = corr.argmax(axis=-1)
    y0 = np.take_along_axis(corr, idx[:, None], -1)[:, 0]
    ym = np.take_along_axis(corr, ((idx - 1) % n)[:, None], -1)[:, 0]
    yp = np.take_along_axis(corr, ((idx + 1) % n)[:, None], -1)[:, 0]
    denom = ym - 2 * y0 + yp
    safe = np.where(denom < 0, denom, np.float32(-1.0))
    offset = np.where(denom < 0, np.float32(0.5) * (ym - yp) / safe, np.float32(0.0))
    return idx, np.clip(offset, -0.5, 0.5).astype(np.float32)


def softmax(x: np.ndarray) -> np.ndarray:
    """Softmax over the last axis."""
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def yaw_from_correlation(corr: np.ndarray, deg_per_col: float, temperature: float) -> tuple[np.ndarray, np.ndarray]:
    """``(delta_deg (B,) in [-180, 180), confidence (B,) in [0, 1])`` of correlation curves ``(B, N)``:
    the sub-column peak times ``deg_per_col``, and the softmax mass (at ``temperature``) within
    :data:`CONFIDENCE_HALF_WIDTH_COLS` columns of it."""
    corr = np.asarray(corr, dtype=np.float32)
    if corr.shape[0] == 0:
        return np.zeros(0, np.float32), np.zeros(0, np.float32)
    idx, offset = parabolic_peak(corr)
    delta = wrap_deg((idx.astype(np.float32) + offset) * np.float32(deg_per_col))
    prob = softmax(corr / np.float32(temperature))
    window = np.arange(-CONFIDENCE_HALF_WIDTH_COLS, CONFIDENCE_HALF_WIDTH_COLS + 1)
    near = (idx[:, None] + window[None, :]) % corr.shape[-1]
    conf = np.clip(np.take_along_axis(prob, near, -1).sum(axis=-1), 0.0, 1.0)
    return delta.astype(np.float32), conf.astype(np.float32)


def yaw_from_output(y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(delta_deg in [-180, 180), confidence in [0, 1])`` of the yaw network's ``(B, 2)`` output
    ``(~cos, ~sin)``: the angle, and the output's length clipped to 1."""
    y = np.asarray(y, dtype=np.float32)
    delta = wrap_deg(np.degrees(np.arctan2(y[:, 1], y[:, 0])))
    return delta, np.minimum(np.sqrt(np.einsum("ij,ij->i", y, y)), np.float32(1.0))
