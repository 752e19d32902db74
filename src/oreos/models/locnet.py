"""LocNet (Yin et al., "LocNet: Global localization in 3D point clouds for mobile vehicles").

LocNet turns a scan into a hand-crafted, rotation-invariant image and feeds it
to a small Siamese CNN:

* **Ring range histograms.** Each laser ring (a row of the range image) gives
  one histogram of its ranges over ``bins`` equal bins from 0 to the sensor's
  maximum range, normalised by the ring's number of returns. Stacking the rows
  gives a ``(rows, bins)`` image. A yaw rotation of the scan only permutes
  the points inside each ring, so the image is invariant to yaw (exactly, for
  a rotation by whole range-image columns).
* **CNN.** Three 3x3 convolution stages with PReLU and max pooling, then two
  fully connected layers giving the descriptor (L2-normalised here so that the
  map search is the same Euclidean kNN as for OREOS).

The histograms are computed inside :meth:`LocNet.forward` from the normalised
range image, so LocNet plugs into the shared trainer and the map like any
:class:`~oreos.models.base.DescriptorModel`. It has no yaw: ``has_yaw`` is
False, ``w`` is an empty ``(B, 0)`` tensor, :meth:`estimate_yaw` returns NaN
with zero confidence and :meth:`yaw_loss` is zero. The base model is trained
Siamese with the contrastive loss (as Yin et al.); LocNet++ is the same network
trained with the triplet loss and hard negatives (the OREOS recipe).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from oreos.models.base import DescriptorModel, ModelConfig

DEFAULT_BINS = 80


def ring_histograms(images: torch.Tensor, bins: int) -> torch.Tensor:
    """``(B, 1, rows, cols)`` normalised range images -> ``(B, 1, rows, bins)`` ring histograms.

    Pixels with value 0 are empty and ignored; values in (0, 1] fall into
    ``bins`` equal bins; every row is divided by its number of returns (an
    all-empty row stays zero).
    """
    x = images[:, 0]
    b, rows, cols = x.shape
    valid = x > 0
    idx = torch.clamp((x * bins).long(), 0, bins - 1)
    row_base = (torch.arange(b * rows, device=x.device) * bins).view(b, rows, 1)
    flat = (row_base + idx).reshape(-1)
    hist = torch.zeros(b * rows * bins, dtype=images.dtype, device=x.device)
    hist.scatter_add_(0, flat, valid.reshape(-1).to(images.dtype))
    hist = hist.view(b, rows, bins)
    count = valid.sum(dim=2, keepdim=True).clamp(min=1).to(images.dtype)
    return (hist / count).unsqueeze(1)


class LocNet(DescriptorModel):
    """LocNet's CNN on ring range histograms; see the module docstring."""

    has_yaw = False

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.bins = int(config.extra.get("bins", DEFAULT_BINS))
        width = int(config.extra.get("width", 32))
        self.features = nn.Sequential(
            nn.Conv2d(1, width, 3, padding=1), nn.PReLU(width),
            nn.MaxPool2d(2),
            nn.Conv2d(width, 2 * width, 3, padding=1), nn.PReLU(2 * width),
            nn.MaxPool2d(2),
            nn.Conv2d(2 * width, 4 * width, 3, padding=1), nn.PReLU(4 * width),
            nn.MaxPool2d(2),
        )
        h, w = config.rows // 8, self.bins // 8
        if h < 1 or w < 1:
            raise ValueError(f"LocNet needs at least 8 rows and 8 bins, got {config.rows} x {self.bins}")
        hidden = int(config.extra.get("hidden", 256))
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(4 * width * h * w, hidden), nn.PReLU(hidden),
            nn.Linear(hidden, config.place_dim),
        )

    def histograms(self, images: torch.Tensor) -> torch.Tensor:
        return ring_histograms(images, self.bins)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        v = self.head(self.features(self.histograms(images)))
        v = F.normalize(v, dim=1)
        return v, v[:, :0]

    def estimate_yaw(self, w_query: torch.Tensor, w_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = w_query.shape[0]
        return (torch.full((b,), float("nan"), device=w_query.device),
                torch.zeros(b, device=w_query.device))

    def yaw_loss(self, w_query: torch.Tensor, w_map: torch.Tensor, delta_deg: torch.Tensor) -> torch.Tensor:
        return w_query.sum() * 0.0 + w_map.sum() * 0.0
