"""Filling the vertical gaps of a range image: missing laser rings, dropped returns.

A scan of a sensor with half the beams, a failing laser block, or returns lost
to rain or dark surfaces leaves empty pixels *between* returns of the same
column. A network that learned on full scans reads those holes as structure
(every other row empty looks nothing like a wall). :func:`fill_vertical_gaps`
closes them where the column itself says what is there: an empty pixel whose
nearest returns above and below close a gap of at most ``max_gap`` empty rows and agree in
range (within ``rel_tol`` of the larger) gets their linear interpolation.
Pixels across a depth edge (the two returns disagree), beyond the top or bottom
return of a column, or in a longer gap (sky, the ground beyond the car's
shadow) stay empty.

It acts on each column alone, so it commutes with any roll of the columns (a
yaw rotation of the scan) and keeps the yaw-equivariance of
:class:`~oreos.models.oreos_eq.OreosEq`; a full image passes unchanged.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def fill_vertical_gaps(images: torch.Tensor, max_gap: int = 2, rel_tol: float = 0.15) -> torch.Tensor:
    """``(B, C, rows, cols)`` normalised range images (0 = empty) with their short vertical gaps filled.

    ``max_gap`` is the longest run of empty rows in a column that is filled (0: no filling).
    Returns a new tensor; the input is not modified.
    """
    if max_gap <= 0 or images.shape[-2] < 3:
        return images
    rows, cols = images.shape[-2:]
    g = min(max_gap, rows - 1)
    planes = images.reshape(-1, rows, cols)
    # Only the empty pixels are looked at (a tenth of a clean scan): their plane, row and column.
    plane, row, col = torch.nonzero(planes[:, 1:-1] <= 0, as_tuple=True)
    row = row + 1  # the top and bottom rows have no return on both sides
    padded = F.pad(planes, (0, 0, g, g)).reshape(-1)  # g empty rows above and below each plane
    at = plane * ((rows + 2 * g) * cols) + (row + g) * cols + col  # each pixel's place in ``padded``
    above, below = padded[at - cols], padded[at + cols]
    above_d = torch.ones_like(above)
    below_d = torch.ones_like(below)
    for d in range(2, g + 1):  # a farther row only where the nearer ones are empty
        miss = above <= 0
        above = torch.where(miss, padded[at - d * cols], above)
        above_d = torch.where(miss, float(d), above_d)
        miss = below <= 0
        below = torch.where(miss, padded[at + d * cols], below)
        below_d = torch.where(miss, float(d), below_d)
    ok = (above > 0) & (below > 0) & (above_d + below_d <= g + 1) & ((above - below).abs() <= rel_tol * torch.maximum(above, below))
    out = planes.reshape(-1).clone()
    out[(plane * (rows * cols) + row * cols + col)[ok]] = ((above * below_d + below * above_d) / (above_d + below_d))[ok]
    return out.reshape(images.shape)
