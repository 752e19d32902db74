"""The paper's yaw estimation network: two fully connected layers on ``(w_q, w_m)``.

It regresses ``(y0, y1) ~ (cos delta, sin delta)`` of the yaw difference
``delta`` (the yaw of the query's pose in the map scan's frame, see
:mod:`oreos.sensors.projection`); the angle is ``atan2(y1, y0)``. The orientation loss
is the paper's ``0.5 * ((y0 - cos delta)^2 + (y1 - sin delta)^2)``.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def orientation_loss(y: torch.Tensor, delta_deg: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of ``0.5 * ((y0 - cos d)^2 + (y1 - sin d)^2)``.

    ``y`` is ``(B, 2)``, ``delta_deg`` is ``(B,)`` in degrees.
    """
    d = delta_deg.to(y.dtype) * (math.pi / 180.0)
    per_pair = 0.5 * ((y[:, 0] - torch.cos(d)) ** 2 + (y[:, 1] - torch.sin(d)) ** 2)
    return per_pair.mean()


def yaw_from_output(y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(delta_deg in [-180, 180), confidence in [0, 1])`` of a ``(B, 2)`` output.

    The confidence is the length of the regressed ``(cos, sin)`` vector,
    clipped to 1: trained towards the unit circle, the network shrinks its
    output towards 0 where it cannot tell the angle.
    """
    delta_deg = torch.rad2deg(torch.atan2(y[:, 1], y[:, 0]))
    delta_deg = torch.remainder(delta_deg + 180.0, 360.0) - 180.0
    confidence = torch.linalg.vector_norm(y, dim=1).clamp(max=1.0)
    return delta_deg, confidence


class YawNet(nn.Module):
    """Two fully connected layers: ``concat(w_q, w_m) -> hidden -> PReLU -> (cos, sin)``."""

    def __init__(self, orient_dim: int = 64, hidden: int = 128) -> None:
        super().__init__()
        self.fc1 = nn.Linear(2 * orient_dim, hidden)
        self.act = nn.PReLU(hidden)
        self.fc2 = nn.Linear(hidden, 2)

    def forward(self, w_query: torch.Tensor, w_map: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(torch.cat([w_query, w_map], dim=1))))
