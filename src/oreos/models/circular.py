"""Circular maths over azimuth for the yaw-equivariant model (:mod:`oreos.models.oreos_eq`).

An orientation descriptor ``w`` is ``(B, C, N)``: one feature vector per
azimuth column. These functions act on the last (circular) axis:

* :func:`normalize_orientation`: zero mean over azimuth, unit L2 norm over
  the whole map; commutes with a roll of the columns.
* :func:`circular_correlation`: the correlation of two descriptors over all
  ``N`` column shifts (``torch.fft``), peaking at ``s`` when
  ``w_query == roll(w_map, s)``.
* :func:`parabolic_peak`: the curve's integer argmax and a sub-column offset.
* :func:`circular_soft_label`: the Gaussian target of the yaw loss, wrapped
  round the circle.

No learned parameters: the model's layers are in :mod:`oreos.models.eq_layers`.
"""

from __future__ import annotations

import torch

from oreos.errors import ConfigError


def wrap_deg_t(angle_deg: torch.Tensor) -> torch.Tensor:
    """Wrap a tensor of angles into [-180, 180)."""
    return torch.remainder(angle_deg + 180.0, 360.0) - 180.0


def circular_correlation(w_query: torch.Tensor, w_map: torch.Tensor) -> torch.Tensor:
    """Circular cross-correlation over the last axis, summed over channels.

    ``corr[..., s] = sum_c sum_n w_map[..., c, n] * w_query[..., c, (n + s) % N]``,
    so ``corr`` peaks at ``s = k`` when ``w_query == roll(w_map, k)``. Inputs
    ``(B, C, N)`` (batch dims broadcast); output float32 ``(B, N)``.
    """
    if w_query.shape[-1] != w_map.shape[-1] or w_query.shape[-2] != w_map.shape[-2]:
        raise ConfigError(
            f"orientation descriptors do not match: query {tuple(w_query.shape)} vs map {tuple(w_map.shape)}"
        )
    n = w_query.shape[-1]
    q = torch.fft.rfft(w_query.float(), dim=-1)
    m = torch.fft.rfft(w_map.float(), dim=-1)
    return torch.fft.irfft((q * m.conj()).sum(dim=-2), n=n, dim=-1)


def parabolic_peak(corr: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Integer argmax of a circular curve ``(B, N)`` and its sub-sample offset in [-0.5, 0.5]."""
    n = corr.shape[-1]
    idx = corr.argmax(dim=-1)
    y0 = corr.gather(-1, idx[:, None])[:, 0]
    ym = corr.gather(-1, ((idx - 1) % n)[:, None])[:, 0]
    yp = corr.gather(-1, ((idx + 1) % n)[:, None])[:, 0]
    denom = ym - 2.0 * y0 + yp
    safe = torch.where(denom < 0, denom, torch.full_like(denom, -1.0))
    offset = torch.where(denom < 0, 0.5 * (ym - yp) / safe, torch.zeros_like(denom))
    return idx, offset.clamp(-0.5, 0.5)


def circular_soft_label(target_cols: torch.Tensor, n: int, sigma_cols: float) -> torch.Tensor:
    """``(B, n)`` circular Gaussian distributions centred on fractional shifts ``target_cols (B,)``."""
    s = torch.arange(n, dtype=torch.float32, device=target_cols.device)
    d = torch.remainder(s[None, :] - target_cols[:, None] + n / 2.0, float(n)) - n / 2.0
    label = torch.exp(-0.5 * (d / sigma_cols) ** 2)
    return label / label.sum(dim=-1, keepdim=True)


def normalize_orientation(w: torch.Tensor) -> torch.Tensor:
    """Zero-mean over azimuth per channel, then unit L2 norm over (channels, columns).

    Both steps commute with a roll of the columns. Idempotent.
    """
    w = w - w.mean(dim=-1, keepdim=True)
    norm = w.flatten(-2).norm(dim=-1).clamp_min(1e-12)
    return w / norm[..., None, None]


def as_orientation_batch(w: torch.Tensor) -> torch.Tensor:
    """``w`` as ``(B, C, cols)``: a single ``(C, cols)`` descriptor gets a batch axis of 1."""
    w = torch.as_tensor(w)
    if w.ndim == 2:
        return w[None]
    if w.ndim != 3:
        raise ConfigError(f"orientation descriptor must be (B, C, cols) or (C, cols), got {tuple(w.shape)}")
    return w
