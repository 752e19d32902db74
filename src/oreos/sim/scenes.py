"""Embree scenes of the world near the sensor: what the LiDAR's rays are cast against.

Ray casting goes through ``embreex`` (Intel Embree) directly: one call of
:func:`first_hits` casts every ray of a scan (64 x 2083 for the HDL-64E)
against a BVH of the triangles within reach of the sensor. The world is cut
in square tiles; a :class:`SceneCache` bins one session's parts by tile, makes
each tile's triangles once (its ground and its parts, :mod:`oreos.sim.parts`)
and keeps the Embree scene (:class:`Scene`, built by :func:`build_scene`) of
the tiles around the sensor's current block of tiles, rebuilding it only when
the sensor enters another block, so a town of any size costs the same per
scan. A scene's per-triangle arrays carry one more entry, the sky
(:data:`SKY`), which a miss (primID -1) indexes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from oreos.sim.materials import PASS_THROUGH
from oreos.sim.parts import MeshChunk, Parts, parts_to_mesh
from oreos.sim.world import World

BLOCK_TILES = 2
"""The scene is rebuilt when the sensor enters another block of BLOCK_TILES x BLOCK_TILES tiles."""


@dataclass
class Scene:
    """An Embree scene (None: no triangles) in coordinates relative to ``origin``, and its triangles' attributes."""

    scene: rtcore_scene.EmbreeScene | None
    origin: np.ndarray
    material: np.ndarray
    albedo: np.ndarray
    facade: np.ndarray
    n_triangles: int


SKY = len(PASS_THROUGH)
"""Material id of a miss: the per-triangle arrays of a scene carry it at index -1 (primID -1)."""


def build_scene(chunk: MeshChunk, origin: np.ndarray) -> Scene:
    """An Embree scene of ``chunk`` with coordinates relative to ``origin`` (float32 precision).

    The per-triangle arrays get one more entry at the end (the sky) so that
    indexing them with Embree's primID -1 of a miss is valid.
    """
    material = np.append(chunk.material, np.int16(SKY))
    albedo = np.append(chunk.albedo, np.float32(0.0))
    facade = np.concatenate([chunk.facade, np.zeros((1, 4), np.float32)])
    if not len(chunk.faces):
        return Scene(None, origin, material, albedo, facade, 0)
    sc = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=sc, vertices=(chunk.vertices - origin).astype(np.float32),
                 indices=chunk.faces.astype(np.int32))
    return Scene(sc, origin, material, albedo, facade, len(chunk.faces))


class SceneCache:
    """Embree scenes of the tiles around the sensor, for one session's parts.

    Parts are binned by the tile of their centre; the scene for a sensor in
    tile ``c`` holds every tile whose centre is within ``reach_m`` of ``c``'s
    centre (max range + tile half-diagonal + the largest object), and is kept
    until the sensor leaves ``c``.
    """

    def __init__(self, world: World, parts: Parts, max_range_m: float) -> None:
        self.world = world
        self.parts = parts
        t = world.config.tile_m
        self.reach_m = max_range_m + t * 0.7072 + 25.0
        tiles = world.tile_of(parts.center[:, :2]) if len(parts) else np.zeros((0, 2), np.int64)
        self._bins: dict[tuple[int, int], np.ndarray] = {}
        if len(parts):
            order = np.lexsort((tiles[:, 1], tiles[:, 0]))
            keys, starts = np.unique(tiles[order], axis=0, return_index=True)
            ends = list(starts[1:]) + [len(order)]
            for k, s, e in zip(keys, starts, ends):
                self._bins[(int(k[0]), int(k[1]))] = order[s:e]
        self._tile_mesh: dict[tuple[int, int], MeshChunk] = {}
        self._key: tuple[int, int] | None = None
        self._scene: Scene | None = None
        self.rebuilds = 0
        r = int(np.ceil(self.reach_m / t))
        off = np.array([(i, j) for i in range(-r, r + 1) for j in range(-r, r + 1)
                        if np.hypot(i, j) * t <= self.reach_m], np.int64)
        self._offsets = off

    def tile_mesh(self, key: tuple[int, int]) -> MeshChunk:
        m = self._tile_mesh.get(key)
        if m is None:
            chunks = [self.world.ground_tile(*key)]
            idx = self._bins.get(key)
            if idx is not None:
                chunks.append(parts_to_mesh(self.parts.select(idx)))
            m = MeshChunk.concat(chunks)
            self._tile_mesh[key] = m
        return m

    def block_of(self, xy: np.ndarray) -> tuple[int, int]:
        tile = self.world.tile_of(np.asarray(xy)[:2])
        return int(tile[0] // BLOCK_TILES), int(tile[1] // BLOCK_TILES)

    def block_chunk(self, key: tuple[int, int]) -> tuple[MeshChunk, np.ndarray, list[tuple[int, int]]]:
        """The triangles within reach of block ``key``, the scene origin and the tiles used."""
        base = (key[0] * BLOCK_TILES, key[1] * BLOCK_TILES)
        keys = sorted({(base[0] + a + int(i), base[1] + b + int(j)) for i, j in self._offsets
                       for a in range(BLOCK_TILES) for b in range(BLOCK_TILES)})
        t = self.world.config.tile_m
        return MeshChunk.concat([self.tile_mesh(k) for k in keys]), np.array([base[0] * t, base[1] * t, 0.0]), keys

    def scene_at(self, xy: np.ndarray) -> Scene:
        """The scene for a sensor at ``xy``: a function of the sensor's block only (deterministic)."""
        key = self.block_of(xy)
        if key != self._key or self._scene is None:
            chunk, origin, keys = self.block_chunk(key)
            self._scene = build_scene(chunk, origin)
            self._key = key
            self.rebuilds += 1
            # forget tile meshes far away (bounded memory on long drives)
            if len(self._tile_mesh) > 3 * len(keys):
                keep = set(keys)
                self._tile_mesh = {k: v for k, v in self._tile_mesh.items() if k in keep}
        return self._scene


def first_hits(scene: Scene, origins: np.ndarray, dirs: np.ndarray):
    """(t, prim, Ng) of the first hit (t = inf, prim = -1 on a miss)."""
    n = len(dirs)
    if scene.scene is None or n == 0:
        return np.full(n, np.inf, np.float32), np.full(n, -1, np.int32), np.zeros((n, 3), np.float32)
    o = np.ascontiguousarray((origins - scene.origin).astype(np.float32))
    res = scene.scene.run(o, np.ascontiguousarray(dirs, dtype=np.float32), output=1)
    prim = res["primID"]
    t = np.where(prim >= 0, res["tfar"], np.inf).astype(np.float32)
    return t, prim, res["Ng"]
