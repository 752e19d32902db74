"""Training losses: the paper's triplet hinge, a contrastive loss, the orientation loss.

Distances are Euclidean between (L2-normalised) place descriptors.
"""

from __future__ import annotations

import torch

from oreos.models.yaw import orientation_loss

__all__ = ["aligned_triplet_loss", "contrastive_loss", "orientation_loss", "pair_distance", "triplet_loss"]


def pair_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise Euclidean distance ``||a_i - b_i||_2`` of two ``(B, D)`` batches."""
    return torch.linalg.vector_norm(a - b, dim=1)


def triplet_loss(
    anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor, margin: float
) -> torch.Tensor:
    """Mean of the hinge ``max(0, d_p^2 - d_n^2 + m)`` (paper, Eq. 1, as a proper hinge)."""
    d_p2 = ((anchor - positive) ** 2).sum(dim=1)
    d_n2 = ((anchor - negative) ** 2).sum(dim=1)
    return torch.clamp(d_p2 - d_n2 + margin, min=0.0).mean()


def contrastive_loss(a: torch.Tensor, b: torch.Tensor, similar: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean of ``y d^2 + (1 - y) max(0, m - d)^2`` (Hadsell et al.; LocNet's loss).

    ``similar`` is ``(B,)`` of 1 for a similar pair and 0 for a dissimilar one.
    """
    d = pair_distance(a, b)
    y = similar.to(d.dtype)
    return (y * d**2 + (1.0 - y) * torch.clamp(margin - d, min=0.0) ** 2).mean()


def aligned_triplet_loss(model: torch.nn.Module, w_anchor: torch.Tensor, w_positive: torch.Tensor,
                         w_negative: torch.Tensor, margin: float) -> torch.Tensor:
    """Mean of ``max(0, s_n - s_p + m)`` on the aligned similarity of equivariant orientation descriptors.

    ``s = max over shifts of model.correlation(w_anchor, w_other)``: the peak
    circular correlation, in [-1, 1], by which :mod:`oreos.localization.retrieval` re-ranks
    candidates. The hinge asks the positive's peak to exceed the negative's by
    ``margin``.
    """
    s_p = model.correlation(w_anchor, w_positive).amax(dim=-1)
    s_n = model.correlation(w_anchor, w_negative).amax(dim=-1)
    return torch.clamp(s_n - s_p + margin, min=0.0).mean()
