"""The geometry of a world: parts (instances of a few unit shapes) and the triangles made from them.

A world keeps its objects as :class:`Parts`, a struct of arrays with one row a
part: which unit template it instantiates (box, cylinder, lumpy ellipsoid,
gable roof, cone, see :data:`TEMPLATES`), its bottom centre, size and yaw, its
material (:mod:`oreos.sim.materials`), albedo, the lumpiness of an ellipsoid
(tree crowns, bushes) and a building's window pattern. :class:`PartsBuilder`
collects parts one by one while a town is built. Only the parts near the
sensor become triangles: :func:`parts_to_mesh` instantiates the templates,
vectorised per template, into a :class:`MeshChunk` (world-frame triangles with
a material, an albedo and facade attributes per triangle), which is what the
LiDAR's scenes (:mod:`oreos.sim.scenes`) are built from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from oreos.sim.materials import MAT


def _unit_templates() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Unit meshes: xy in [-0.5, 0.5], z in [0, 1]."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    box = trimesh.creation.box(extents=(1, 1, 1))
    out["box"] = (box.vertices + [0, 0, 0.5], box.faces)
    cyl = trimesh.creation.cylinder(radius=0.5, height=1.0, sections=8)
    out["cyl"] = (cyl.vertices + [0, 0, 0.5], cyl.faces)
    for name, sub in (("ellip", 2), ("ellip1", 1)):
        ico = trimesh.creation.icosphere(subdivisions=sub, radius=0.5)
        out[name] = (ico.vertices + [0, 0, 0.5], ico.faces)
    cone = trimesh.creation.cone(radius=0.5, height=1.0, sections=8)
    out["cone"] = (cone.vertices, cone.faces)
    gv = np.array([[-.5, -.5, 0], [.5, -.5, 0], [.5, .5, 0], [-.5, .5, 0], [-.5, 0, 1], [.5, 0, 1]], float)
    gf = np.array([[0, 1, 5], [0, 5, 4], [2, 3, 4], [2, 4, 5], [1, 2, 5], [3, 0, 4], [0, 2, 1], [0, 3, 2]])
    out["gable"] = (gv, gf)
    return {k: (np.asarray(v, np.float64), np.asarray(f, np.int64)) for k, (v, f) in out.items()}


TEMPLATES = _unit_templates()
TEMPLATE_NAMES: tuple[str, ...] = tuple(TEMPLATES)
TPL = {name: i for i, name in enumerate(TEMPLATE_NAMES)}


@dataclass
class Parts:
    """Struct-of-arrays of template instances (one row a part)."""

    template: np.ndarray  # (K,) int
    center: np.ndarray  # (K, 3) bottom centre, world
    size: np.ndarray  # (K, 3) full extents
    yaw: np.ndarray  # (K,) rad
    material: np.ndarray  # (K,) int
    albedo: np.ndarray  # (K,) float32
    lumpy: np.ndarray  # (K,) float32, radial noise amplitude of ellipsoids
    window: np.ndarray  # (K, 2) float32 window spacing [m] and width fraction (buildings), else 0

    def __len__(self) -> int:
        return len(self.template)

    @staticmethod
    def empty() -> Parts:
        return Parts(np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, int),
                     np.zeros(0, np.float32), np.zeros(0, np.float32), np.zeros((0, 2), np.float32))

    @staticmethod
    def concat(items: list[Parts]) -> Parts:
        items = [p for p in items if len(p)] or [Parts.empty()]
        return Parts(*(np.concatenate([getattr(p, f) for p in items]) for f in Parts.__dataclass_fields__))

    def select(self, mask: np.ndarray) -> Parts:
        return Parts(*(getattr(self, f)[mask] for f in Parts.__dataclass_fields__))


class PartsBuilder:
    """Accumulates parts one by one (world building only; not on the ray path)."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def add(self, template: str, center, size, yaw: float, material: str, albedo: float,
            lumpy: float = 0.0, window: tuple[float, float] = (0.0, 0.0)) -> None:
        self.rows.append((TPL[template], tuple(center), tuple(size), float(yaw), MAT[material],
                          float(albedo), float(lumpy), window))

    def build(self) -> Parts:
        if not self.rows:
            return Parts.empty()
        t, c, s, y, m, a, lu, w = zip(*self.rows)
        return Parts(np.array(t, int), np.array(c, float), np.array(s, float), np.array(y, float),
                     np.array(m, int), np.array(a, np.float32), np.array(lu, np.float32),
                     np.array(w, np.float32).reshape(-1, 2))


@dataclass
class MeshChunk:
    """Triangles in world coordinates with per-triangle attributes."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    material: np.ndarray  # (F,) int16
    albedo: np.ndarray  # (F,) float32
    facade: np.ndarray  # (F, 4) float32: tangent yaw, base z, window spacing, window fraction

    @staticmethod
    def concat(chunks: list[MeshChunk]) -> MeshChunk:
        chunks = [c for c in chunks if len(c.faces)]
        if not chunks:
            return MeshChunk(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int16),
                             np.zeros(0, np.float32), np.zeros((0, 4), np.float32))
        offs = np.cumsum([0] + [len(c.vertices) for c in chunks[:-1]])
        return MeshChunk(np.concatenate([c.vertices for c in chunks]),
                         np.concatenate([c.faces + o for c, o in zip(chunks, offs)]),
                         np.concatenate([c.material for c in chunks]),
                         np.concatenate([c.albedo for c in chunks]),
                         np.concatenate([c.facade for c in chunks]))


def parts_to_mesh(parts: Parts) -> MeshChunk:
    """Instantiate the templates of ``parts`` (vectorised per template)."""
    chunks = []
    for tid, name in enumerate(TEMPLATE_NAMES):
        sel = np.flatnonzero(parts.template == tid)
        if not len(sel):
            continue
        v0, f0 = TEMPLATES[name]
        v = v0[None, :, :] * parts.size[sel][:, None, :]  # (K, V, 3)
        if name.startswith("ellip"):
            lum = parts.lumpy[sel]
            if np.any(lum > 0):
                # deterministic lumps: low-frequency noise on the unit sphere, keyed by the part's position
                key = (np.abs(parts.center[sel, 0] * 7.31 + parts.center[sel, 1] * 3.17) % 1000.0)
                dirs = (v0 - [0, 0, 0.5]) * 2.0
                noise = np.zeros((len(sel), len(v0)))
                for k in range(4):
                    w = np.array([np.sin(k * 1.7 + 0.3), np.cos(k * 2.3 + 1.1), np.sin(k * 0.7 + 2.0)]) * (2.0 + k)
                    noise += np.sin(dirs @ w + key[:, None] * (k + 1.3)) / (k + 1)
                scale = 1.0 + lum[:, None] * noise * 0.5
                cz = 0.5 * parts.size[sel][:, None, 2:3]
                v = np.concatenate([v[..., :2] * scale[..., None], cz + (v[..., 2:] - cz) * scale[..., None]], -1)
        c, s = np.cos(parts.yaw[sel]), np.sin(parts.yaw[sel])
        x = c[:, None] * v[..., 0] - s[:, None] * v[..., 1]
        y = s[:, None] * v[..., 0] + c[:, None] * v[..., 1]
        v = np.stack([x, y, v[..., 2]], -1) + parts.center[sel][:, None, :]
        K, V = len(sel), len(v0)
        faces = (f0[None, :, :] + (np.arange(K) * V)[:, None, None]).reshape(-1, 3)
        F = len(f0)
        facade = np.zeros((K, 4), np.float32)
        facade[:, 0] = parts.yaw[sel]
        facade[:, 1] = parts.center[sel, 2]
        facade[:, 2:] = parts.window[sel]
        chunks.append(MeshChunk(v.reshape(-1, 3), faces, np.repeat(parts.material[sel], F).astype(np.int16),
                                np.repeat(parts.albedo[sel], F).astype(np.float32), np.repeat(facade, F, axis=0)))
    return MeshChunk.concat(chunks)
