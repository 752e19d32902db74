"""The layers of the yaw-equivariant model (:mod:`oreos.models.oreos_eq`), and their eval-mode fusion.

* :class:`CircularConvBN`: a 3x3 convolution that is circular along azimuth
  (padded by its own halo) and zero-padded along the rows, then batch norm and
  ReLU. Its column stride is 1, so it commutes with any whole-column roll.
* :func:`bn_affine` and :meth:`CircularConvBN.fused`: an eval-mode batch norm
  folded into the convolution before it.
* :func:`fused_heads`: the two heads' first (per-column) convolutions as one,
  with the place head's batch norm folded in.
* :func:`gem_over_azimuth`: generalised-mean pooling over the columns, which
  makes the place descriptor invariant to yaw.

The attribute names (``conv``, ``bn``) are those of the shipped weights' keys.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

GEM_P: int = 3
"""GeM exponent (fixed: an integer power is ten times faster than a learned one here)."""
GEM_EPS: float = 1e-6


class CircularConvBN(nn.Module):
    """Conv (valid along columns, zero-padded rows) + BatchNorm + ReLU."""

    def __init__(self, c_in: int, c_out: int, *, row_stride: int, col_dilation: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, (3, 3), stride=(row_stride, 1), padding=(1, 0),
                              dilation=(1, col_dilation), bias=False)
        self.bn = nn.BatchNorm2d(c_out)
        self.col_halo = col_dilation  # kernel 3: one dilated tap each side

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Circular padding by this layer's own halo, so that batch statistics see each column once."""
        h = self.col_halo
        return F.relu(self.bn(self.conv(torch.cat([x[..., -h:], x, x[..., :h]], dim=-1))))

    def fused(self) -> nn.Conv2d:
        """A plain convolution equal to conv + eval-mode BN (channels_last weights)."""
        conv = nn.Conv2d(self.conv.in_channels, self.conv.out_channels, self.conv.kernel_size,
                         stride=self.conv.stride, padding=self.conv.padding, dilation=self.conv.dilation,
                         bias=True)
        scale, shift = bn_affine(self.bn)
        conv.weight.data.copy_(self.conv.weight * scale[:, None, None, None])
        conv.bias.data.copy_(shift)
        return conv.to(memory_format=torch.channels_last).requires_grad_(False)


def bn_affine(bn: nn.modules.batchnorm._BatchNorm) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode batch norm as ``x * scale + shift``."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - bn.running_mean * scale


def trunk_out_rows(rows: int, n_layers: int) -> int:
    """Rows left after ``n_layers`` convolutions of stride 2 on the rows."""
    for _ in range(n_layers):
        rows = (rows - 1) // 2 + 1  # kernel 3, padding 1, stride 2
    return rows


def fused_heads(orient_in: nn.Conv2d, place_expand: nn.Conv2d, place_bn: nn.BatchNorm2d) -> nn.Conv2d:
    """One convolution whose first ``orient_in.out_channels`` outputs are ``orient_in``'s and the rest
    ``place_bn(place_expand(x))`` in eval mode (channels_last weights)."""
    scale, shift = bn_affine(place_bn)
    hid, ph = orient_in.out_channels, place_expand.out_channels
    heads = nn.Conv2d(orient_in.in_channels, hid + ph, orient_in.kernel_size)
    heads.weight.data.copy_(torch.cat([orient_in.weight, place_expand.weight * scale[:, None, None, None]]))
    heads.bias.data.copy_(torch.cat([orient_in.bias, shift]))
    return heads.to(memory_format=torch.channels_last).requires_grad_(False)


def gem_over_azimuth(x: torch.Tensor) -> torch.Tensor:
    """GeM (exponent :data:`GEM_P`) of ``(B, C, cols)`` over the columns: invariant to column rolls.
    ``x`` must be positive (clamped to :data:`GEM_EPS` by the caller)."""
    return x.pow(GEM_P).mean(dim=-1).pow(1.0 / GEM_P)
