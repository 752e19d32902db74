"""The interface every descriptor architecture implements.

A model maps a batch of normalised range images ``(B, 1, rows, cols)`` (see
:func:`oreos.sensors.projection.normalize_range`) to

* ``v``: a place descriptor ``(B, Dv)``, L2-normalised, compared by Euclidean
  distance (kNN in the map);
* ``w``: an orientation descriptor, ``(B, Dw)`` or ``(B, C, cols')`` — any
  shape, as long as :meth:`estimate_yaw` and :meth:`yaw_loss` understand it.

Yaw convention (:mod:`oreos.sensors.projection`): ``delta_deg`` is the yaw of the
query's pose in the map scan's frame, ``p_map = Rz(delta) p_query``.
"""

from __future__ import annotations

import torch
from torch import nn

from oreos.models.config import ModelConfig  # noqa: F401 (re-exported: first defined here)


class DescriptorModel(nn.Module):
    """Base class of ``oreos`` and ``oreos-eq``; see the module docstring."""

    config: ModelConfig

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # pragma: no cover - abstract
        """Return ``(v, w)`` for a ``(B, 1, rows, cols)`` batch."""
        raise NotImplementedError

    def estimate_yaw(self, w_query: torch.Tensor, w_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # pragma: no cover
        """Yaw difference ``delta_deg (B,)`` in [-180, 180) and a confidence ``(B,)`` in [0, 1]."""
        raise NotImplementedError

    def yaw_loss(self, w_query: torch.Tensor, w_map: torch.Tensor, delta_deg: torch.Tensor) -> torch.Tensor:  # pragma: no cover
        """Orientation loss of a batch of pairs against the true yaw difference."""
        raise NotImplementedError
