"""The covariances of a map's clouds, stored for ICP: one int16 normal a cloud point (:mod:`oreos.registration.covariances`).

A place's cloud is prepared for VGICP on its first use by a query: a kd-tree, the points' covariances and the
Gaussian voxel map. The covariances, about two thirds of that (kNN and an eigen-decomposition a point), depend
only on the stored cloud and the registration's ``num_neighbors``, so a map of layout 4
(:data:`oreos.map.manifest.MAP_LAYOUT`) stores them beside ``cloud_cm``: ``cloud_normals.npy``, ``(M, 3)`` int16,
row for row with ``cloud_cm``, computed from the clouds as a query decodes them (:func:`decode_cloud`); the
manifest's ``cloud`` entry records ``normals_neighbors``. 6 bytes a point (39 kB a place of the simulated
HDL-64E map's 6,460 points). A localizer whose ``num_neighbors`` differs, or a map without them (layouts 1-3,
made before), estimates the covariances at query time as before; ``oreos map index MAP`` (or any ``oreos map``
operation, or a rebuild) adds them.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from oreos.map.manifest import CLOUD_SCALE_M
from oreos.registration import RegistrationConfig, stored_normals

NORMALS_ARRAY = "cloud_normals"
NORMALS_DTYPE = "int16"
NORMALS_NEIGHBORS = RegistrationConfig().num_neighbors
"""The ``num_neighbors`` a map's normals are computed with (the registration's default)."""


def decode_cloud(cloud_cm: Any) -> np.ndarray:
    """``(n, 3)`` float32 metres of stored int16 centimetres (what a query's ICP reads)."""
    return np.asarray(cloud_cm).astype(np.float32) * np.float32(CLOUD_SCALE_M)


def cloud_normals(cloud_cm: Any, num_neighbors: int = NORMALS_NEIGHBORS) -> np.ndarray:
    """The stored normals of one scan's cloud (``(n, 3)`` int16 centimetres)."""
    return stored_normals(decode_cloud(cloud_cm).astype(np.float64), num_neighbors)


def normals_chunks(cloud_cm: Any, offsets: Any, scans: Any = None) -> Iterator[np.ndarray]:
    """The normals of the clouds of ``scans`` (default: all), scan by scan (bounded memory), in that order."""
    offsets = np.asarray(offsets, dtype=np.int64)
    for j in range(len(offsets) - 1) if scans is None else np.asarray(scans, dtype=np.int64):
        a, b = int(offsets[j]), int(offsets[j + 1])
        yield cloud_normals(cloud_cm[a:b]) if b > a else np.zeros((0, 3), np.int16)
