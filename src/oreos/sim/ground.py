"""The ground of a world: the road along the route and the terrain around it, and its triangles per tile.

The road follows the route's centre line at the route's height; between roads
the heights are spread into a smooth field, a membrane stretched over the
roads (Laplace interpolation on a 4 m grid), so there are no steps where two
roads at different heights meet. On that field the road has a crown, the
sidewalk and kerb stand 12 cm higher, and away from the road the terrain
undulates (a few plane waves drawn by :func:`draw_waves`) with a little
roughness. :meth:`Ground.tile` makes the height-field triangles of one square
tile (a 1 m lattice near the road, coarser where there is none) with road,
sidewalk or terrain material and patchy albedo.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from oreos.sim.materials import ALBEDO_MEAN, ALBEDO_SPREAD, MAT
from oreos.sim.parts import MeshChunk

Waves = tuple[list[np.ndarray], list[tuple[float, float]]]
"""Terrain undulation: the plane waves' wave vectors [rad/m] and (amplitude [m], phase [rad])."""


def draw_waves(rng: np.random.Generator) -> Waves:
    """Four plane waves of 30-120 m wavelength and 0.2-0.8 m total amplitude."""
    waves_k = []
    waves = []
    amp_total = rng.uniform(0.2, 0.8)
    for _ in range(4):
        kv = rng.normal(size=2)
        kv *= 2 * np.pi / rng.uniform(30, 120) / np.linalg.norm(kv)
        waves_k.append(kv)
        waves.append((amp_total * rng.uniform(0.15, 0.35), rng.uniform(0, 2 * np.pi)))
    return waves_k, waves


class Ground:
    """The road and terrain heights of a world and their triangles.

    ``route`` is the road's centre line ``(M, 3)`` (z: the road's height), ``tree`` a KD-tree of its xy,
    ``bbox`` the world's (lo, hi) xy box; ``half_width`` and ``sidewalk`` are per route point [m]. Tiles
    are squares of ``tile_m`` with a lattice of ``res_m``, made up to ``extent_m`` from the road.
    """

    def __init__(self, route: np.ndarray, tree: cKDTree, bbox: tuple[np.ndarray, np.ndarray],
                 half_width: np.ndarray, sidewalk: np.ndarray, waves: Waves, seed: int, *,
                 tile_m: float, res_m: float, extent_m: float) -> None:
        self.route = route
        self.tree = tree
        self.bbox = bbox
        self.half_width = half_width
        self.sidewalk = sidewalk
        self._waves_k, self._waves = waves
        tan = np.gradient(route[:, :2], axis=0)
        tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-9)
        self.route_tangent = tan
        """Unit direction of the road at each route point, ``(M, 2)``."""
        self.seed = seed
        self.tile_m = tile_m
        self.res_m = res_m
        self.extent_m = extent_m
        self._build_height_field()

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height [m] at the points ``xy`` (``(N, 2)``)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        d, idx = self.tree.query(xy, k=1)
        d = d.reshape(len(xy), 1)
        idx = idx.reshape(len(xy), 1)
        dist = d[:, 0]
        hw = self.half_width[idx[:, 0]]
        sw = self.sidewalk[idx[:, 0]]
        # a smooth field of the roads' heights (no step half-way between two roads at different heights)
        zr = self._height_field(xy)
        z = zr - 0.015 * np.minimum(dist, hw)  # road crown
        z = z + np.where(dist > hw, 0.12, 0.0)  # sidewalk / kerb level
        bump = np.zeros(len(xy))
        for kv, (a, ph) in zip(self._waves_k, self._waves):
            bump += a * np.sin(xy @ kv + ph)
        ramp = np.clip((dist - hw - sw) / 12.0, 0.0, 1.0)
        ramp = ramp * ramp * (3 - 2 * ramp)
        rough = 0.015 * np.sin(xy[:, 0] * 3.1 + np.sin(xy[:, 1] * 2.3)) * np.cos(xy[:, 1] * 2.7 + 1.3)
        return z + ramp * (bump + rough)

    def _height_field(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of the smooth road-height grid."""
        g = self._zgrid
        f = (xy - self.bbox[0]) / self._zres
        i = np.clip(np.floor(f).astype(int), 0, np.array(g.shape) - 2)
        u = np.clip(f - i, 0.0, 1.0)
        a, b = i[:, 0], i[:, 1]
        return ((1 - u[:, 0]) * (1 - u[:, 1]) * g[a, b] + u[:, 0] * (1 - u[:, 1]) * g[a + 1, b]
                + (1 - u[:, 0]) * u[:, 1] * g[a, b + 1] + u[:, 0] * u[:, 1] * g[a + 1, b + 1])

    def _build_height_field(self, res_m: float = 4.0) -> None:
        """Road heights spread into a smooth field on a ``res_m`` grid (Laplace interpolation).

        Grid nodes on the road take the road's height; every other node is
        the harmonic interpolation between them (a membrane stretched over
        the roads): no steps, no bands, slopes only where roads differ in height.
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.linalg import spsolve

        lo, hi = self.bbox
        nx, ny = (np.ceil((hi - lo) / res_m).astype(int) + 2)
        ij = np.clip(np.round((self.route[:, :2] - lo) / res_m).astype(int), 0, [nx - 1, ny - 1])
        flat = ij[:, 0] * ny + ij[:, 1]
        n = nx * ny
        cnt = np.bincount(flat, minlength=n)
        fixed = cnt > 0
        zfix = np.bincount(flat, self.route[:, 2], minlength=n) / np.maximum(cnt, 1)
        free = np.flatnonzero(~fixed)
        pos = -np.ones(n, np.int64)
        pos[free] = np.arange(len(free))
        gi, gj = np.divmod(free, ny)
        rows, cols, vals = [], [], []
        b = np.zeros(len(free))
        deg = np.zeros(len(free))
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            ni, nj = gi + di, gj + dj
            ok = (ni >= 0) & (ni < nx) & (nj >= 0) & (nj < ny)
            nb = ni[ok] * ny + nj[ok]
            deg[ok] += 1
            f = fixed[nb]
            b[np.flatnonzero(ok)[f]] += zfix[nb[f]]
            rows.append(np.flatnonzero(ok)[~f])
            cols.append(pos[nb[~f]])
        rows = np.concatenate(rows + [np.arange(len(free))])
        cols = np.concatenate(cols + [np.arange(len(free))])
        vals = np.concatenate([-np.ones(len(rows) - len(free)), deg])
        A = coo_matrix((vals, (rows, cols)), shape=(len(free), len(free))).tocsc()
        z = zfix.copy()
        z[free] = spsolve(A, b)
        self._zres = res_m
        self._zgrid = z.reshape(nx, ny)

    def tile(self, tx: int, ty: int) -> MeshChunk:
        """Height-field triangles of tile ``(tx, ty)``, or none when the tile is beyond the world's extent."""
        t = self.tile_m
        x0, y0 = tx * t, ty * t
        d_c, _ = self.tree.query([x0 + t / 2, y0 + t / 2])
        if d_c > self.extent_m + t * 0.75:
            return MeshChunk.concat([])
        res = self.res_m
        if d_c > t * 0.7072 + 15.0:  # no road in this tile: a coarser lattice
            res = max(res, 2.5)
        n = max(int(round(t / res)), 1)
        res = t / n
        xs = x0 + np.arange(n + 1) * res
        ys = y0 + np.arange(n + 1) * res
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        xy = np.stack([X.ravel(), Y.ravel()], 1)
        z = self.height(xy)
        verts = np.concatenate([xy, z[:, None]], 1)
        i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
        i = i.ravel()
        a, b, c, dd = i, i + (n + 1), i + (n + 1) + 1, i + 1
        faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, dd], 1)])
        cent = verts[faces].mean(1)[:, :2]
        dist, ridx = self.tree.query(cent)
        hw = self.half_width[ridx]
        sw = self.sidewalk[ridx]
        mat = np.where(dist < hw, MAT["road"], np.where(dist < hw + sw, MAT["sidewalk"], MAT["terrain"]))
        # albedo: material mean with smooth patches (asphalt repairs, grass / soil)
        patch = 0.5 * (np.sin(cent[:, 0] * 0.37 + self.seed) * np.sin(cent[:, 1] * 0.29 + 2 * self.seed))
        alb = ALBEDO_MEAN[mat] + ALBEDO_SPREAD[mat] * patch
        return MeshChunk(verts, faces.astype(np.int64), mat.astype(np.int16), alb.astype(np.float32),
                         np.zeros((len(faces), 4), np.float32))
