"""Training losses on hand-made cases."""

from __future__ import annotations

import math

import pytest
import torch

from oreos.training.losses import contrastive_loss, pair_distance, triplet_loss


def test_triplet_hinge_hand_cases():
    a = torch.tensor([[1.0, 0.0], [1.0, 0.0]])
    p = torch.tensor([[0.0, 1.0], [1.0, 0.0]])  # d_p^2 = 2, 0
    n = torch.tensor([[1.0, 0.0], [-1.0, 0.0]])  # d_n^2 = 0, 4
    # rows: max(0, 2 - 0 + 0.5) = 2.5 ; max(0, 0 - 4 + 0.5) = 0 -> mean 1.25
    assert triplet_loss(a, p, n, 0.5).item() == pytest.approx(1.25)
    # a satisfied triplet costs nothing (proper hinge, not the raw difference)
    assert triplet_loss(a[1:], p[1:], n[1:], 0.5).item() == 0.0


def test_triplet_gradient_zero_when_satisfied():
    a = torch.tensor([[1.0, 0.0]], requires_grad=True)
    triplet_loss(a, torch.tensor([[1.0, 0.0]]), torch.tensor([[-1.0, 0.0]]), 0.5).backward()
    assert torch.equal(a.grad, torch.zeros_like(a))


def test_contrastive_hand_cases():
    a = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    b = torch.tensor([[3.0, 4.0], [0.3, 0.4], [3.0, 4.0]])  # d = 5, 0.5, 5
    y = torch.tensor([1.0, 0.0, 0.0])
    # similar: d^2 = 25; dissimilar d=0.5, m=1: (1-0.5)^2 = 0.25; dissimilar d=5 > m: 0
    assert contrastive_loss(a, b, y, 1.0).item() == pytest.approx((25 + 0.25 + 0) / 3)
    assert pair_distance(a, b).tolist() == pytest.approx([5.0, 0.5, 5.0])
    assert math.isfinite(contrastive_loss(a, a, torch.zeros(3), 1.0).item())
