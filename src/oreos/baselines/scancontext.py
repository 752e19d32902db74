"""Scan Context (Kim and Kim, IROS 2018), our own implementation.

A scan becomes a polar grid around the sensor, ``rings`` radial bins out to
``max_radius_m`` by ``sectors`` azimuth bins (20 x 60 in the paper); each bin
holds the maximum point height (z plus ``height_offset_m``, so that the ground
is positive; empty bins hold 0). Retrieval is two-stage: the *ring key* (the
mean of each ring over the sectors, invariant to yaw) proposes candidates by
nearest-neighbour search, and the candidates are re-ranked by the Scan Context
distance: the mean over the sectors of ``1 - cos`` between corresponding
columns, minimised over every circular shift of the sectors. The best shift is
the yaw estimate (refined below one sector by a parabola through the distance
curve).

Sector convention: sector ``j`` covers counter-clockwise azimuth
``[j, j+1) * 360 / sectors`` degrees from +x. If ``p_map = Rz(delta) p_query``
then ``sc_map == roll(sc_query, delta / sector_deg)`` along the sectors, so a
shift ``s`` that aligns the query onto the map gives ``delta = s * sector_deg``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from oreos.baselines.base import Method, Retrieval, top_k_euclidean
from oreos.errors import ConfigError
from oreos.geometry import wrap_deg


@dataclass(frozen=True)
class ScanContextConfig:
    rings: int = 20
    sectors: int = 60
    max_radius_m: float = 80.0
    height_offset_m: float = 2.0
    candidates: int = 10
    """Ring-key candidates re-ranked by the full distance (at least k are always taken)."""

    def __post_init__(self) -> None:
        if self.rings < 1 or self.sectors < 2 or self.max_radius_m <= 0 or self.candidates < 1:
            raise ConfigError(f"bad Scan Context configuration {self}")

    @property
    def sector_deg(self) -> float:
        return 360.0 / self.sectors


@dataclass(frozen=True)
class ScanContextDescriptor:
    context: np.ndarray
    """(rings, sectors) float32 max heights."""
    ring_key: np.ndarray
    """(rings,) float32 mean of each ring."""


def scan_context(points: np.ndarray, cfg: ScanContextConfig = ScanContextConfig()) -> np.ndarray:
    """The ``(rings, sectors)`` max-height polar grid of one scan."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ConfigError(f"points must be an (N, 3) or (N, 4) array, got shape {pts.shape}")
    x, y = pts[:, 0].astype(np.float64), pts[:, 1].astype(np.float64)
    z = pts[:, 2] + np.float32(cfg.height_offset_m)
    r = np.hypot(x, y)
    keep = (r < cfg.max_radius_m) & (r > 0) & np.isfinite(z)
    x, y, z, r = x[keep], y[keep], z[keep], r[keep]
    az = np.degrees(np.arctan2(y, x)) % 360.0
    ring = np.minimum((r / cfg.max_radius_m * cfg.rings).astype(np.int64), cfg.rings - 1)
    sector = np.minimum((az / cfg.sector_deg).astype(np.int64), cfg.sectors - 1)
    sc = np.zeros(cfg.rings * cfg.sectors, dtype=np.float32)
    np.maximum.at(sc, ring * cfg.sectors + sector, np.maximum(z, 0.0).astype(np.float32))
    return sc.reshape(cfg.rings, cfg.sectors)


def ring_key(context: np.ndarray) -> np.ndarray:
    """Yaw-invariant ring key: the mean of every ring (row) over the sectors."""
    return context.mean(axis=-1).astype(np.float32)


def shift_distances(query: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """``(C, sectors)`` Scan Context distance of ``roll(query, s)`` to each candidate, for every shift ``s``.

    The distance is the mean over columns of ``1 - cos``, counting only the
    columns that are non-empty in both contexts (1.0 when none is).
    """
    q = np.asarray(query, dtype=np.float64)
    m = np.asarray(candidates, dtype=np.float64)
    if m.ndim == 2:
        m = m[None]
    n_sec = q.shape[1]
    # rolled[s] = roll(q, s, axis=1): column j of rolled[s] is column (j - s) of q.
    idx = (np.arange(n_sec)[None, :] - np.arange(n_sec)[:, None]) % n_sec
    rolled = q[:, idx].transpose(1, 0, 2)  # (S, R, J)
    dots = np.einsum("srj,crj->csj", rolled, m)
    nq = np.linalg.norm(rolled, axis=1)  # (S, J)
    nm = np.linalg.norm(m, axis=1)  # (C, J)
    denom = nq[None] * nm[:, None, :]
    valid = denom > 0
    cos = np.where(valid, dots / np.where(valid, denom, 1.0), 0.0)
    n_valid = valid.sum(axis=2)
    dist = np.where(n_valid > 0, (valid * (1.0 - cos)).sum(axis=2) / np.maximum(n_valid, 1), 1.0)
    return dist


def refine_shift(curve: np.ndarray) -> tuple[float, float]:
    """The minimum of a circular distance curve: (sub-bin shift, distance) by parabola fit."""
    n = len(curve)
    s = int(np.argmin(curve))
    a, b, c = curve[(s - 1) % n], curve[s], curve[(s + 1) % n]
    den = a - 2 * b + c
    off = 0.5 * (a - c) / den if den > 1e-12 else 0.0
    return float(s + np.clip(off, -0.5, 0.5)), float(b)


class ScanContextMethod(Method):
    """Scan Context behind the common :class:`~oreos.baselines.base.Method` interface."""

    name = "scancontext"
    has_yaw = True

    def __init__(self, config: ScanContextConfig | None = None) -> None:
        super().__init__()
        self.config = config or ScanContextConfig()
        self._contexts = np.zeros((0, self.config.rings, self.config.sectors), dtype=np.float32)
        self._keys = np.zeros((0, self.config.rings), dtype=np.float32)
        self._last: dict[int, tuple[float, float]] = {}
        self._last_query: ScanContextDescriptor | None = None

    def describe(self, points: np.ndarray) -> ScanContextDescriptor:
        with self.timer("feature_extraction"):
            sc = scan_context(points, self.config)
            key = ring_key(sc)
        return ScanContextDescriptor(sc, key)

    def descriptor_bytes(self, descriptor: ScanContextDescriptor) -> int:
        return int(descriptor.context.nbytes + descriptor.ring_key.nbytes)

    def build_map(self, descriptors: Sequence[ScanContextDescriptor], load_points: Callable[[int], np.ndarray]) -> None:
        if not descriptors:
            raise ConfigError("the map holds no places")
        self._contexts = np.stack([d.context for d in descriptors])
        self._keys = np.stack([d.ring_key for d in descriptors])

    def retrieve(self, query: ScanContextDescriptor, k: int) -> Retrieval:
        with self.timer("nn_search"):
            pool = top_k_euclidean(query.ring_key, self._keys, max(k, self.config.candidates))
            curves = shift_distances(query.context, self._contexts[pool.indices])
            best = [refine_shift(c) for c in curves]
            dist = np.array([b[1] for b in best])
            order = np.argsort(dist, kind="stable")[:k]
            self._last_query = query
            self._last = {int(pool.indices[i]): best[i] for i in order}
        return Retrieval(indices=pool.indices[order], distances=dist[order])

    def estimate_yaw(self, query: ScanContextDescriptor, map_index: int) -> float:
        with self.timer("yaw"):
            if self._last_query is query and map_index in self._last:
                shift, _ = self._last[map_index]
            else:
                shift, _ = refine_shift(shift_distances(query.context, self._contexts[map_index])[0])
            delta = shift * self.config.sector_deg
        return wrap_deg(float(delta))
