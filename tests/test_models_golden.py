"""Golden outputs of the shipped oreos-eq weights on a fixed, seeded range image.

The values below were computed once from the shipped weights (``src/oreos/weights/oreos-eq.safetensors``, stage d,
sha256 ``b103f27c...``,
loaded by :func:`oreos.models.loading.load_model`) and rounded to 5 decimals. They change when the weights
are replaced (random weights move ``v`` by up to 0.31) or when the network's arithmetic changes: plain mean
pooling instead of GeM over azimuth moves ``v`` by up to 0.015. The input is made here, not projected from
points, so that only the model is under test. A deliberate change of the weights or the architecture updates
these numbers with it.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from oreos.models.loading import load_model

ATOL = 5e-5
"""Rounding (5e-6) and float32 differences between machines, well below the changes above."""
V_FIRST_12 = [0.07423, 0.06414, 0.0751, 0.00648, 0.00972, 0.05863, 0.09929, -0.00372, -0.07279, 0.0069, 0.03991,
              0.07889]
W_COLUMN_0 = [0.01111, 0.01062, 0.0029, 0.01053, 0.00256, -0.00708, -0.01965, 0.00043]
W_CHANNEL_0_COLUMNS_450_TO_453 = [0.0019, 0.00631, 0.00812, 0.01137]


def seeded_image() -> torch.Tensor:
    """(1, 1, 64, 900) normalised ranges in [0.05, 1], a tenth of the pixels empty (0: no return); seed 29."""
    rng = np.random.default_rng(29)
    img = rng.uniform(0.05, 1.0, (64, 900)).astype(np.float32)
    img[rng.random((64, 900)) < 0.1] = 0.0
    return torch.from_numpy(img)[None, None]


@pytest.fixture(scope="module")
def outputs() -> tuple[torch.Tensor, torch.Tensor]:
    model = load_model()
    assert model.weights_info["_source"] == "packaged:oreos-eq" and not model.training
    with torch.no_grad():
        return model(seeded_image())


def test_the_shipped_oreos_eq_gives_its_golden_v(outputs):
    v, _ = outputs
    assert v.shape == (1, 128) and v.dtype == torch.float32
    np.testing.assert_allclose(v[0, :12].numpy(), V_FIRST_12, rtol=0, atol=ATOL)
    assert float(v.norm()) == pytest.approx(1.0, abs=1e-5)  # L2-normalised


def test_the_shipped_oreos_eq_gives_its_golden_w(outputs):
    _, w = outputs
    assert w.shape == (1, 8, 900)
    np.testing.assert_allclose(w[0, :, 0].numpy(), W_COLUMN_0, rtol=0, atol=ATOL)
    np.testing.assert_allclose(w[0, 0, 450:454].numpy(), W_CHANNEL_0_COLUMNS_450_TO_453, rtol=0, atol=ATOL)
