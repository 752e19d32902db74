"""Procedural towns laid along a road: deterministic from a seed.

A :class:`World` is built around a road centre line (the route of a
:class:`~oreos.sim.trajectory.Trajectory`). Space is split into *districts*
(residential, downtown, villas, park, industrial, open land), each with its own
road width, sidewalk, building sizes and set-backs, tree and parking density,
so that streets differ. Along both sides of the road the builder places kerbs,
parking slots, poles and signs, street trees and lots (buildings of varied
footprint and height with gaps, gardens, hedges, fences and walls), rejecting
anything that would overlap the road or another object.

Geometry is kept as *parts*: instances of a few unit templates (box, cylinder,
lumpy ellipsoid, gable roof, cone) with a centre, size, yaw, material and
albedo. What does not change between sessions (buildings, walls, poles, kerbs,
trunks, ground) is in :attr:`World.static`; parked cars, tree canopies, bushes
and construction objects are drawn per session by
:meth:`World.session_parts`. The ground is a height field on a 1 m lattice
made per tile by :meth:`World.ground_tile`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from oreos.errors import ConfigError
from oreos.sim.gardens import gap_fill
from oreos.sim.streets import HouseType, draw_catalogue, pick_house

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------- materials

MATERIALS: tuple[str, ...] = (
    "road", "sidewalk", "terrain", "building", "wall", "fence", "trunk", "foliage", "bush",
    "pole", "sign", "car", "kerb", "construction", "pedestrian", "roof", "glass",
)
MAT = {name: i for i, name in enumerate(MATERIALS)}
# mean albedo (KITTI-like reflectance scale) and spread per material
ALBEDO_MEAN = np.array([0.22, 0.30, 0.36, 0.30, 0.28, 0.25, 0.30, 0.42, 0.40,
                        0.30, 0.85, 0.18, 0.30, 0.60, 0.25, 0.22, 0.10], np.float32)
ALBEDO_SPREAD = np.array([0.04, 0.06, 0.08, 0.12, 0.08, 0.08, 0.06, 0.08, 0.08,
                          0.10, 0.10, 0.15, 0.05, 0.25, 0.10, 0.08, 0.05], np.float32)
# probability that a ray hitting the material goes on through it (foliage, fences)
PASS_THROUGH = np.zeros(len(MATERIALS), np.float32)
PASS_THROUGH[MAT["foliage"]] = 0.40
PASS_THROUGH[MAT["bush"]] = 0.15
PASS_THROUGH[MAT["fence"]] = 0.55
PASS_THROUGH[MAT["glass"]] = 0.30
# probability that a ray hitting the material gives no return at all (glass: specular)
LOSS = np.zeros(len(MATERIALS), np.float32)
LOSS[MAT["glass"]] = 0.60

DISTRICTS: tuple[str, ...] = ("residential", "downtown", "villas", "park", "industrial", "open")
_DISTRICT_WEIGHTS = np.array([0.52, 0.17, 0.12, 0.07, 0.08, 0.04])


# --------------------------------------------------------------------------- templates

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


# --------------------------------------------------------------------------- world

@dataclass(frozen=True)
class WorldConfig:
    """Knobs of the town builder (the seed picks everything else)."""

    seed: int = 0
    tile_m: float = 40.0
    ground_res_m: float = 1.0
    extent_m: float = 90.0
    """Ground and objects are made up to this distance from the road."""
    density: float = 1.0
    """Multiplier of object density (trees, poles, parked cars, bushes)."""
    district_m: float = 110.0
    mount_height_m: float = 1.73
    """Height of the route above the road (the trajectory's nominal sensor height)."""
    repetition: bool = True
    """Realism: districts repeat a few house types and plant street trees at a fixed spacing (``sim.streets``)."""
    gardens: bool = True
    """Realism: hedges and garden walls between the lots of built-up districts (``sim.gardens``)."""

    def validate(self) -> None:
        if not 10.0 <= self.tile_m <= 500.0:
            raise ConfigError(f"world tile_m must be in [10, 500] m, got {self.tile_m}")
        if not 0.25 <= self.ground_res_m <= 5.0:
            raise ConfigError(f"world ground_res_m must be in [0.25, 5] m, got {self.ground_res_m}")
        if not 0.0 <= self.density <= 5.0:
            raise ConfigError(f"world density must be in [0, 5], got {self.density}")


@dataclass
class District:
    kind: str
    half_width_m: float
    sidewalk_m: float
    lot_m: tuple[float, float]
    build_prob: float
    setback_m: tuple[float, float]
    height_m: tuple[float, float]
    depth_m: tuple[float, float]
    gable_prob: float
    street_tree_m: float  # 0 = none
    garden_trees: float
    park_prob: float
    pole_m: float
    front: dict  # boundary type -> probability
    facade_albedo: float
    back_row_prob: float


def _draw_district(kind: str, rng: np.random.Generator) -> District:
    u = rng.uniform
    if kind == "residential":
        return District(kind, u(5.4, 7.2), u(1.5, 3.0), (9, 20), u(0.88, 0.99), (0.0, 3.0), (7, 18), (9, 16),
                        u(0.2, 0.6), u(8, 14) if u() < 0.7 else 0.0, u(0.6, 1.6), u(0.75, 0.98), u(22, 35),
                        {"hedge": 0.3, "fence": 0.25, "wall": 0.2}, u(0.22, 0.4), 0.6)
    if kind == "downtown":
        return District(kind, u(6.0, 8.5), u(3.0, 5.0), (14, 30), u(0.85, 1.0), (0.0, 1.5), (12, 30), (12, 22),
                        0.0, u(10, 18) if u() < 0.5 else 0.0, 0.1, u(0.5, 0.8), u(20, 30), {"wall": 0.1},
                        u(0.2, 0.45), 0.7)
    if kind == "villas":
        return District(kind, u(3.8, 5.0), u(1.5, 2.5), (18, 30), u(0.55, 0.8), (3.0, 9.0), (4, 9), (9, 14),
                        u(0.5, 0.9), 0.0, u(1.0, 2.5), u(0.2, 0.5), u(35, 50),
                        {"hedge": 0.45, "fence": 0.3, "wall": 0.15}, u(0.28, 0.45), 0.3)
    if kind == "park":
        return District(kind, u(3.5, 4.5), u(2.0, 3.0), (12, 20), 0.03, (8.0, 15.0), (4, 8), (8, 12), 0.2,
                        u(8, 14), u(2.0, 4.0), u(0.0, 0.2), u(30, 45), {"fence": 0.15, "hedge": 0.1},
                        0.3, 0.0)
    if kind == "industrial":
        return District(kind, u(4.5, 6.5), u(1.0, 2.5), (20, 45), u(0.6, 0.85), (3.0, 12.0), (5, 14), (15, 40),
                        0.0, 0.0, u(0.0, 0.4), u(0.1, 0.4), u(30, 45), {"fence": 0.5, "wall": 0.3},
                        u(0.25, 0.5), 0.4)
    return District(kind, u(3.5, 4.5), u(0.0, 1.0), (20, 40), 0.08, (10.0, 25.0), (4, 8), (8, 14), 0.5,
                    0.0, u(0.3, 1.0), u(0.0, 0.1), u(40, 60), {"fence": 0.3}, 0.3, 0.0)


class World:
    """A static town around ``route_xyz`` (``(M, 3)``, ~1 m spacing, z = route height over the road)."""

    def __init__(self, route_xyz: np.ndarray, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self.config.validate()
        route_xyz = np.asarray(route_xyz, np.float64)
        if route_xyz.ndim != 2 or route_xyz.shape[1] != 3 or len(route_xyz) < 2:
            raise ConfigError(f"world route must be (M>=2, 3) points, got shape {route_xyz.shape}")
        self.seed = int(self.config.seed)
        cfg = self.config
        self.route = route_xyz.copy()
        self.route[:, 2] -= cfg.mount_height_m
        self.tree = cKDTree(self.route[:, :2])
        # one road height where passes overlap: ground-truth heights of revisits disagree
        # (KITTI 00: 0.35 m median, 1 m at worst), average them within 6 m
        nb = self.tree.query_ball_point(self.route[:, :2], r=6.0)
        z = self.route[:, 2].copy()
        self.route[:, 2] = [z[ix].mean() for ix in nb]
        rng = np.random.default_rng([self.seed, 101])
        lo = self.route[:, :2].min(0) - cfg.extent_m - 60
        hi = self.route[:, :2].max(0) + cfg.extent_m + 60
        self.bbox = (lo, hi)
        self._build_height_field()
        # districts on a jittered grid
        gx = np.arange(lo[0], hi[0] + cfg.district_m, cfg.district_m)
        gy = np.arange(lo[1], hi[1] + cfg.district_m, cfg.district_m)
        centers = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        centers = centers + rng.uniform(-0.4, 0.4, centers.shape) * cfg.district_m
        kinds = rng.choice(len(DISTRICTS), size=len(centers), p=_DISTRICT_WEIGHTS)
        self.district_centers = centers
        self.districts = [_draw_district(DISTRICTS[k], rng) for k in kinds]
        # each district's house types, each from its own stream
        self.catalogues = [draw_catalogue(d.kind, d.lot_m, d.depth_m, d.height_m, d.setback_m, d.gable_prob, d.front,
                                          d.facade_albedo, d.garden_trees,
                                          np.random.default_rng([self.seed, 111, k]))
                           if cfg.repetition else [] for k, d in enumerate(self.districts)]
        # each neighbourhood's trees: trunk height, crown diameter, crown aspect (with repetition)
        self.tree_styles = [tuple(np.random.default_rng([self.seed, 112, k]).uniform([1.8, 3.0, 0.8], [3.5, 7.5, 1.4]))
                            for k in range(len(self.districts))]
        self._dtree = cKDTree(centers)
        _, self.route_district = self._dtree.query(self.route[:, :2])
        self.half_width = np.array([self.districts[d].half_width_m for d in self.route_district])
        self.sidewalk = np.array([self.districts[d].sidewalk_m for d in self.route_district])
        # smooth the road width along the route so it does not jump at district borders
        k = np.ones(21) / 21
        self.half_width = np.convolve(np.pad(self.half_width, 10, mode="edge"), k, "valid")
        self.sidewalk = np.convolve(np.pad(self.sidewalk, 10, mode="edge"), k, "valid")
        # terrain undulation: plane waves
        self._waves_k = []
        self._waves = []
        amp_total = rng.uniform(0.2, 0.8)
        for _ in range(4):
            kv = rng.normal(size=2)
            kv *= 2 * np.pi / rng.uniform(30, 120) / np.linalg.norm(kv)
            self._waves_k.append(kv)
            self._waves.append((amp_total * rng.uniform(0.15, 0.35), rng.uniform(0, 2 * np.pi)))
        # occupancy grid (0.5 m) of everything placed
        self._occ_res = 0.5
        shape = np.ceil((hi - lo) / self._occ_res).astype(int) + 1
        self._occ = np.zeros(tuple(shape), bool)
        self._occ_kerb = np.zeros(tuple(shape), bool)
        tan = np.gradient(self.route[:, :2], axis=0)
        tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-9)
        self.route_tangent = tan
        self._build(rng)
        self._occ = self._occ_kerb = None  # only needed while building
        log.info("world seed %d: %d static parts, %d parking slots, %d trees, %d bushes, %d sites",
                 self.seed, len(self.static), len(self.parking), len(self.trees), len(self.bushes),
                 len(self.sites))

    # ------------------------------------------------------------------ ground
    def road_info(self, xy: np.ndarray):
        """Distance to the road centre line, nearest route index."""
        d, i = self.tree.query(xy)
        return d, i

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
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

    def ground_tile(self, tx: int, ty: int) -> MeshChunk:
        """Height-field triangles of tile ``(tx, ty)``, or none when the tile is beyond the world's extent."""
        cfg = self.config
        t = cfg.tile_m
        x0, y0 = tx * t, ty * t
        d_c, _ = self.tree.query([x0 + t / 2, y0 + t / 2])
        if d_c > cfg.extent_m + t * 0.75:
            return MeshChunk.concat([])
        res = cfg.ground_res_m
        if d_c > t * 0.7072 + 15.0:  # no road in this tile: a coarser lattice
            res = max(res, 2.5)
        n = max(int(round(t / res)), 1)
        res = t / n
        xs = x0 + np.arange(n + 1) * res
        ys = y0 + np.arange(n + 1) * res
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        xy = np.stack([X.ravel(), Y.ravel()], 1)
        z = self.ground_height(xy)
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

    # ------------------------------------------------------------------ placement helpers
    def _cells(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((pts - self.bbox[0]) / self._occ_res).astype(int)
        ij[:, 0] = np.clip(ij[:, 0], 0, self._occ.shape[0] - 1)
        ij[:, 1] = np.clip(ij[:, 1], 0, self._occ.shape[1] - 1)
        return ij[:, 0], ij[:, 1]

    @staticmethod
    def _rect_points(cxy, yaw: float, length: float, width: float, step: float = 0.5) -> np.ndarray:
        u = np.arange(-length / 2, length / 2 + 1e-6, step)
        v = np.arange(-width / 2, width / 2 + 1e-6, step)
        if len(u) < 2:
            u = np.array([-length / 2, length / 2])
        if len(v) < 2:
            v = np.array([-width / 2, width / 2])
        U, V = np.meshgrid(u, v, indexing="ij")
        c, s = np.cos(yaw), np.sin(yaw)
        return np.stack([cxy[0] + c * U.ravel() - s * V.ravel(), cxy[1] + s * U.ravel() + c * V.ravel()], 1)

    def _try_place(self, cxy, yaw: float, length: float, width: float, road_clear_m: float,
                   mark: bool = True, grid: np.ndarray | None = None) -> bool:
        grid = self._occ if grid is None else grid
        pts = self._rect_points(cxy, yaw, length, width)
        lo, hi = self.bbox
        if np.any(pts < lo) or np.any(pts > hi):
            return False
        ci, cj = self._cells(pts)
        if grid[ci, cj].any():
            return False
        if road_clear_m > 0:
            d, _ = self.tree.query(pts, distance_upper_bound=road_clear_m)
            if np.isfinite(d).any():
                return False
        if mark:
            grid[ci, cj] = True
        return True

    # ------------------------------------------------------------------ the town
    def _build(self, rng: np.random.Generator) -> None:
        cfg = self.config
        st = PartsBuilder()
        parking: list[tuple] = []  # (x, y, yaw, base_occupied_prob)
        trees: list[tuple] = []  # (x, y, z, trunk_h, trunk_r, canopy_d, canopy_h)
        bushes: list[tuple] = []  # (x, y, z, sx, sy, sz, yaw)
        sites: list[tuple] = []  # construction sites (x, y, yaw)
        R = self.route
        M = len(R)
        dens = cfg.density
        side_rng = np.random.default_rng([self.seed, 121])  # the gardens effect's own stream

        def gz(x, y):
            return float(self.ground_height(np.array([[x, y]]))[0])

        def tree_at(x, y, big=1.0):
            trunk_h = rng.uniform(1.8, 3.5)
            canopy_d = rng.uniform(3.0, 7.5)
            trunk_r = rng.uniform(0.12, 0.3)
            aspect = rng.uniform(0.8, 1.4)
            if cfg.repetition:  # a neighbourhood's trees are of one kind and age: its style, +-10 %
                th, cd, asp = self.tree_styles[int(self._dtree.query([x, y])[1])]
                trunk_h = th * (0.9 + 0.2 * (trunk_h - 1.8) / 1.7)
                canopy_d = cd * (0.9 + 0.2 * (canopy_d - 3.0) / 4.5)
                aspect = asp * (0.9 + 0.2 * (aspect - 0.8) / 0.6)
            trees.append((x, y, gz(x, y), trunk_h * big, trunk_r * big, canopy_d * big, canopy_d * big * aspect))

        for side in (+1.0, -1.0):
            cursors = {"kerb": 0.0, "park": 0.0, "pole": rng.uniform(0, 20), "stree": rng.uniform(0, 8),
                       "lot": 0.0, "site": rng.uniform(0, 150), "furn": rng.uniform(0, 10)}
            s_acc = 0.0
            for i in range(M):
                if i > 0:
                    s_acc += float(np.linalg.norm(R[i, :2] - R[i - 1, :2]))
                p = R[i, :2]
                t = self.route_tangent[i]
                nrm = np.array([-t[1], t[0]]) * side
                yaw = float(np.arctan2(t[1], t[0]))
                dist = self.districts[self.route_district[i]]
                hw, sw = self.half_width[i], self.sidewalk[i]
                # kerb stones: 3 m pieces
                if s_acc >= cursors["kerb"]:
                    cursors["kerb"] = s_acc + 3.0
                    c = p + nrm * (hw + 0.12)
                    if self._try_place(c, yaw, 3.0, 0.25, hw - 0.3, grid=self._occ_kerb):
                        st.add("box", (c[0], c[1], gz(*c) - 0.14), (3.05, 0.25, 0.16), yaw, "kerb",
                               ALBEDO_MEAN[MAT["kerb"]] + rng.uniform(-0.03, 0.03))
                # parking slots along the kerb
                if s_acc >= cursors["park"]:
                    cursors["park"] = s_acc + rng.uniform(5.0, 6.2)
                    if hw >= 4.3 and dist.park_prob > 0.05:
                        c = p + nrm * (hw - 1.15)
                        if self._try_place(c, yaw, 4.8, 2.0, hw - 2.3):
                            parking.append((c[0], c[1], yaw + (np.pi if rng.uniform() < 0.15 else 0.0),
                                            min(1.0, dist.park_prob * dens)))
                # poles: lamps and signs
                if s_acc >= cursors["pole"]:
                    cursors["pole"] = s_acc + dist.pole_m * rng.uniform(0.7, 1.3) / max(dens, 0.2)
                    c = p + nrm * (hw + 0.5)
                    if self._try_place(c, yaw, 0.6, 0.6, hw + 0.2):
                        z = gz(*c)
                        kind = rng.uniform()
                        if kind < 0.6:  # street lamp with arm
                            h = rng.uniform(5.5, 9.0)
                            st.add("cyl", (c[0], c[1], z), (0.22, 0.22, h), 0.0, "pole", 0.3)
                            arm = c - nrm * 0.9
                            st.add("box", (arm[0], arm[1], z + h - 0.1), (0.25, 1.8, 0.15), yaw, "pole", 0.35)
                        else:  # sign post
                            h = rng.uniform(2.6, 3.4)
                            st.add("cyl", (c[0], c[1], z), (0.1, 0.1, h), 0.0, "pole", 0.3)
                            w = rng.uniform(0.5, 0.9)
                            st.add("box", (c[0], c[1], z + h - w), (0.04, w, w), yaw, "sign",
                                   rng.uniform(0.7, 1.0))
                # street trees on the sidewalk
                if dist.street_tree_m > 0 and sw >= 2.0 and s_acc >= cursors["stree"]:
                    cursors["stree"] = s_acc + dist.street_tree_m * (
                        rng.uniform(0.97, 1.03) if cfg.repetition else rng.uniform(0.8, 1.25)) / max(dens, 0.2)
                    c = p + nrm * (hw + sw * 0.6)
                    if self._try_place(c, yaw, 1.2, 1.2, hw + 0.4):
                        tree_at(c[0], c[1])
                # street furniture on the sidewalk: bins, bollards, benches, bike stands, boxes
                if sw >= 1.2 and s_acc >= cursors["furn"]:
                    cursors["furn"] = s_acc + rng.uniform(4.0, 16.0) / max(dens, 0.2)
                    kind = rng.integers(0, 5)
                    size = [(0.6, 0.6, 1.1), (0.2, 0.2, 0.9), (1.8, 0.6, 0.8), (2.0, 0.5, 1.0), (0.9, 0.6, 1.4)][kind]
                    c = p + nrm * (hw + rng.uniform(0.5, max(sw - 0.4, 0.6)))
                    if self._try_place(c, yaw, size[0], size[1], hw + 0.2):
                        st.add("box" if kind != 1 else "cyl", (c[0], c[1], gz(*c)), size, yaw + rng.normal(0, 0.1),
                               "pole" if kind in (1, 3) else "wall", rng.uniform(0.15, 0.5))
                # construction site candidates
                if s_acc >= cursors["site"]:
                    cursors["site"] = s_acc + rng.uniform(80, 200)
                    c = p + nrm * (hw + sw + 1.5)
                    sites.append((c[0], c[1], yaw, side))
                # lots
                if s_acc >= cursors["lot"]:
                    house = pick_house(dist.kind, self.catalogues[self.route_district[i]], rng)
                    lot = house.lot_m * rng.uniform(0.98, 1.02) if house else rng.uniform(*dist.lot_m)
                    cursors["lot"] = s_acc + lot
                    if cfg.gardens:
                        wf = house.width_frac if house else 0.8
                        setback = house.setback_m if house else float(np.mean(dist.setback_m))
                        gf = gap_fill(dist.kind, p, t, nrm, hw + sw, lot * (1 - wf), setback, side_rng)
                        if gf is not None:
                            x, y = gf.center_xy
                            L, D, H = gf.size_m
                            if gf.kind == "hedge":
                                bushes.append((x, y, gz(x, y) - 0.1, L, D, H, gf.yaw))
                            else:
                                st.add("box", (x, y, gz(x, y) - 0.1), (L, D, H + 0.1), gf.yaw,
                                       "building" if gf.kind == "garage" else "wall", gf.albedo)
                    self._lot(st, trees, bushes, tree_at, gz, rng, p, t, nrm, yaw, hw, sw, lot, dist, house)
        self._background(st, tree_at, rng)
        self.static = st.build()
        self.parking = np.array(parking, float).reshape(-1, 4)
        self.trees = np.array(trees, float).reshape(-1, 7)
        self.bushes = np.array(bushes, float).reshape(-1, 7)
        self.sites = np.array(sites, float).reshape(-1, 4)

    def _background(self, st: PartsBuilder, tree_at, rng: np.random.Generator) -> None:
        """Blocks and trees behind the street front, so that the horizon is closed as in a town."""
        cfg = self.config
        lo, hi = self.bbox
        n = int(np.prod(hi - lo) / 70.0 * cfg.density)
        pts = rng.uniform(lo, hi, (n, 2))
        d, i = self.tree.query(pts)
        front = self.half_width[i] + self.sidewalk[i]
        ok = (d > front + 10.0) & (d < cfg.extent_m - 5.0)
        _, di = self._dtree.query(pts)
        for k in np.flatnonzero(ok):
            dist = self.districts[di[k]]
            t = self.route_tangent[i[k]]
            yaw = float(np.arctan2(t[1], t[0])) + (np.pi / 2 if rng.uniform() < 0.3 else 0.0) + rng.normal(0, 0.1)
            r = rng.uniform()
            if r < dist.build_prob * 0.55:
                house = pick_house(dist.kind, self.catalogues[di[k]], rng)
                if house:  # the district's own designs behind its street front too
                    W, D, H = house.lot_m * house.width_frac, house.depth_m, house.height_m
                else:
                    W, D = rng.uniform(8, 28), rng.uniform(*dist.depth_m)
                    H = float(np.exp(rng.uniform(np.log(dist.height_m[0]), np.log(dist.height_m[1]))))
                self._building(st, rng, pts[k], yaw, W, D, H, front[k] + 6.0, dist, house)
            elif r < dist.build_prob * 0.55 + 0.45 + 0.1 * dist.garden_trees:
                if self._try_place(pts[k], 0.0, 2.0, 2.0, front[k] + 2.0):
                    tree_at(pts[k][0], pts[k][1], big=rng.uniform(1.0, 1.9))

    def _lot(self, st, trees, bushes, tree_at, gz, rng, p, t, nrm, yaw, hw, sw, lot, dist: District,
             house: HouseType | None = None) -> None:
        front = hw + sw
        center_along = p + t * lot / 2
        # front boundary: hedge / fence / wall along the lot (a house type's own, continuous along a row)
        r = rng.uniform()
        acc = 0.0
        fronts = {house.front: 1.0} if house and house.front else ({} if house else dist.front)
        for kind, prob in fronts.items():
            acc += prob
            if r < acc:
                c = center_along + nrm * (front + 0.35)
                L = lot * (0.98 if house else rng.uniform(0.7, 0.95))
                if self._try_place(c, yaw, L, 0.5, front - 0.1):
                    z = gz(*c)
                    if kind == "hedge":
                        h = house.front_h_m if house else rng.uniform(0.8, 2.0)
                        bushes.append((c[0], c[1], z - 0.1, L, rng.uniform(0.6, 1.2), h, yaw))
                    elif kind == "fence":
                        st.add("box", (c[0], c[1], z), (L, 0.05, house.front_h_m if house else rng.uniform(1.0, 2.0)),
                               yaw, "fence", rng.uniform(0.2, 0.35))
                    else:
                        h = house.front_h_m if house else rng.uniform(0.6, 2.5)
                        st.add("box", (c[0], c[1], z - 0.1), (L, 0.3, h), yaw, "wall", rng.uniform(0.2, 0.4))
                break
        # building
        if rng.uniform() < dist.build_prob:
            if house:
                W, D, setback, H = lot * house.width_frac, house.depth_m, house.setback_m, house.height_m
            else:
                row = dist.kind in ("residential", "downtown")
                W = lot * (rng.uniform(0.7, 0.98) if row else rng.uniform(0.5, 0.9))
                D = rng.uniform(*dist.depth_m)
                setback = rng.uniform(*dist.setback_m)
                H = float(np.exp(rng.uniform(np.log(dist.height_m[0]), np.log(dist.height_m[1]))))
            c = center_along + nrm * (front + 1.2 + setback + D / 2)
            byaw = yaw + (0.0 if house else rng.normal(0, 0.04))
            self._building(st, rng, c, byaw, W, D, H, front + 0.6, dist, house)
            if rng.uniform() < dist.back_row_prob:
                D2 = rng.uniform(*dist.depth_m)
                c2 = c + nrm * (D / 2 + rng.uniform(3, 12) + D2 / 2)
                self._building(st, rng, c2, byaw, lot * rng.uniform(0.5, 0.95), D2,
                               float(rng.uniform(*dist.height_m)), front + 5, dist)
        # garden / park vegetation
        if house:  # the type's own garden
            for along, depth, big in house.garden:
                c = p + t * along * lot + nrm * (front + depth)
                if self._try_place(c, 0.0, 1.5, 1.5, front + 1.0):
                    tree_at(c[0], c[1], big=big)
        else:
            for _ in range(rng.poisson(dist.garden_trees * self.config.density * lot / 15)):
                c = p + t * rng.uniform(0, lot) + nrm * (front + rng.uniform(2, 25))
                if self._try_place(c, 0.0, 1.5, 1.5, front + 1.0):
                    tree_at(c[0], c[1], big=rng.uniform(0.8, 1.5))
        n_bush = rng.poisson(0.8 * self.config.density * lot / 15)
        for _ in range(n_bush):
            c = p + t * rng.uniform(0, lot) + nrm * (front + rng.uniform(0.8, 12))
            sx, sy = rng.uniform(0.8, 3.0), rng.uniform(0.8, 2.0)
            if self._try_place(c, yaw, sx, sy, front + 0.3):
                bushes.append((c[0], c[1], gz(*c) - 0.15, sx, sy, rng.uniform(0.5, 1.8), yaw + rng.normal(0, 0.5)))

    def _building(self, st, rng, c, yaw, W, D, H, clear, dist: District, house: HouseType | None = None) -> bool:
        if not self._try_place(c, yaw, W, D, clear):
            if W * D < 60:
                return False
            return self._building(st, rng, c, yaw, W * 0.7, D * 0.7, H, clear, dist)
        corners = self._rect_points(c, yaw, W, D, step=max(W, D))
        z = float(self.ground_height(corners).min()) - 0.3
        if house:  # a row house: its type's facade, windows and roof; no wings
            st.add("box", (c[0], c[1], z), (W, D, H + 0.3), yaw, "building", house.albedo, window=house.window)
            if house.gable:
                ryaw = yaw if W >= D else yaw + np.pi / 2
                L, Wd = (W, D) if W >= D else (D, W)
                st.add("gable", (c[0], c[1], z + H + 0.3), (L + 0.6, Wd + 0.6, house.roof_m), ryaw, "roof", 0.22)
            return True
        alb = float(np.clip(dist.facade_albedo + rng.normal(0, 0.06), 0.08, 0.7))
        window = (rng.uniform(2.0, 4.0), rng.uniform(0.2, 0.6)) if rng.uniform() < 0.8 else (0.0, 0.0)
        st.add("box", (c[0], c[1], z), (W, D, H + 0.3), yaw, "building", alb, window=window)
        if rng.uniform() < dist.gable_prob and H < 14:
            rh = rng.uniform(2.0, 4.5)
            ryaw = yaw if W >= D else yaw + np.pi / 2
            L, Wd = (W, D) if W >= D else (D, W)
            st.add("gable", (c[0], c[1], z + H + 0.3), (L + 0.6, Wd + 0.6, rh), ryaw, "roof",
                   rng.uniform(0.15, 0.3))
        elif rng.uniform() < 0.35:
            # stepped block / wing: a second box on top or beside
            f = rng.uniform(0.4, 0.8)
            st.add("box", (c[0], c[1], z + H + 0.3), (W * f, D * f, rng.uniform(2.5, 8.0)), yaw, "building", alb)
        if rng.uniform() < 0.3:
            # an L-shaped wing towards the back
            off = np.array([np.cos(yaw), np.sin(yaw)]) * rng.uniform(-0.3, 0.3) * W
            back = np.array([-np.sin(yaw), np.cos(yaw)])
            sgn = 1.0 if (c - self.route[self.tree.query(c)[1], :2]) @ back > 0 else -1.0
            c2 = c + off + back * sgn * (D / 2 + D * 0.3)
            if self._try_place(c2, yaw, W * 0.4, D * 0.6, clear + 2):
                st.add("box", (c2[0], c2[1], z), (W * 0.4, D * 0.6, H * rng.uniform(0.5, 1.0) + 0.3), yaw,
                       "building", alb, window=window)
        return True

    # ------------------------------------------------------------------ per session
    def session_parts(self, session: int, change: float) -> Parts:
        """Parked cars, canopies, bushes and construction of session ``session`` at change level ``change``.

        Session 0 is the reference. In later sessions each parking slot is
        re-drawn (moved / emptied / newly taken / another car) with probability
        ``0.7 * change``, vegetation grows or thins by up to ``35% * change``
        and each construction site is active with probability ``0.5 * change``.
        """
        if not 0.0 <= change <= 1.0:
            raise ConfigError(f"change must be in [0, 1], got {change}")
        b = PartsBuilder()
        ses_rng = np.random.default_rng([self.seed, 202, session])
        # parked cars
        for k, (x, y, yaw, occ) in enumerate(self.parking):
            r0 = np.random.default_rng([self.seed, 203, k])
            present = r0.uniform() < occ
            car = r0.uniform(size=4)
            shift = 0.0
            if session > 0 and ses_rng.uniform() < 0.7 * change:
                rs = np.random.default_rng([self.seed, 204, k, session])
                present = rs.uniform() < occ
                car = rs.uniform(size=4)
                shift = rs.uniform(-1.0, 1.0)
            if present:
                c = np.array([x, y]) + shift * np.array([np.cos(yaw), np.sin(yaw)])
                self._car(b, c, yaw, car)
        # vegetation
        grow, _ = self.vegetation(session, change)
        for k, (x, y, z, th, tr, cd, ch) in enumerate(self.trees):
            r0 = np.random.default_rng([self.seed, 205, k])
            jit = r0.uniform(-0.15, 0.15)  # drawn in every session: r0's stream stays aligned
            jitter = 1.0 + (jit * change * ses_rng.uniform() if session else 0.0)
            g = grow * jitter
            b.add("cyl", (x, y, z - 0.1), (2 * tr, 2 * tr, th + 0.1 + ch * 0.3), 0.0, "trunk",
                  ALBEDO_MEAN[MAT["trunk"]] + r0.uniform(-0.05, 0.05))
            alb = ALBEDO_MEAN[MAT["foliage"]] + r0.uniform(-0.08, 0.08)
            b.add("ellip", (x, y, z + th - 0.3 * ch * (g - 1)), (cd * g, cd * g * r0.uniform(0.8, 1.0), ch * g),
                  r0.uniform(0, np.pi), "foliage", alb, lumpy=r0.uniform(0.2, 0.45))
            for _ in range(int(r0.integers(0, 3))):  # side lobes: irregular crowns
                a = r0.uniform(0, 2 * np.pi)
                off = r0.uniform(0.2, 0.4) * cd * g
                f = r0.uniform(0.45, 0.7)
                b.add("ellip", (x + off * np.cos(a), y + off * np.sin(a), z + th + r0.uniform(0.0, 0.4) * ch * g),
                      (cd * g * f, cd * g * f, ch * g * f), r0.uniform(0, np.pi), "foliage", alb,
                      lumpy=r0.uniform(0.2, 0.45))
        for k, (x, y, z, sx, sy, sz, yaw) in enumerate(self.bushes):
            r0 = np.random.default_rng([self.seed, 206, k])
            g = grow if session else 1.0
            if session and ses_rng.uniform() < 0.1 * change:
                continue  # cut down
            tpl = "ellip1" if sx < 4 else "box"
            b.add(tpl, (x, y, z), (sx * g, sy * g, sz * g), yaw, "bush",
                  ALBEDO_MEAN[MAT["bush"]] + r0.uniform(-0.08, 0.08), lumpy=0.3 if tpl != "box" else 0.0)
        # construction
        for k, (x, y, yaw, side) in enumerate(self.sites):
            active = session > 0 and ses_rng.uniform() < 0.5 * change
            if not active:
                continue
            rs = np.random.default_rng([self.seed, 207, k, session])
            self._construction(b, rs, np.array([x, y]), yaw)
        return b.build()

    def vegetation(self, session: int, change: float) -> tuple[float, float]:
        """(canopy growth factor, foliage pass-through probability) of a session; session 0 is (1, base)."""
        if session == 0:
            return 1.0, float(PASS_THROUGH[MAT["foliage"]])
        r = np.random.default_rng([self.seed, 208, session])
        grow = 1.0 + change * r.uniform(-0.35, 0.25)
        thin = change * r.uniform(-0.15, 0.35)
        return float(grow), float(np.clip(PASS_THROUGH[MAT["foliage"]] + thin, 0.05, 0.9))

    def _car(self, b: PartsBuilder, c, yaw, u) -> None:
        L = 3.9 + 1.0 * u[0]
        W = 1.7 + 0.2 * u[1]
        Hb = 0.75 + 0.35 * u[2] * (u[0] > 0.7)
        alb = 0.05 + 0.5 * u[3] ** 1.5
        z = float(self.ground_height(np.array(c).reshape(1, 2))[0])
        b.add("box", (c[0], c[1], z + 0.25), (L, W, Hb), yaw, "car", alb)
        off = np.array([np.cos(yaw), np.sin(yaw)]) * (-0.1 * L)
        b.add("box", (c[0] + off[0], c[1] + off[1], z + 0.25 + Hb), (L * 0.55, W * 0.9, 0.55), yaw, "glass",
              0.1)

    def _construction(self, b: PartsBuilder, rs: np.random.Generator, c, yaw) -> None:
        z = float(self.ground_height(c.reshape(1, 2))[0])
        t = np.array([np.cos(yaw), np.sin(yaw)])
        kind = rs.uniform()
        if kind < 0.4:  # a row of barriers
            for j in range(rs.integers(3, 8)):
                q = c + t * j * 1.3
                b.add("box", (q[0], q[1], z), (1.2, 0.25, 1.0), yaw, "construction", rs.uniform(0.5, 0.9))
        elif kind < 0.7:  # a container or site hut
            b.add("box", (c[0], c[1], z), (6.0, 2.4, 2.6), yaw + rs.normal(0, 0.1), "construction",
                  rs.uniform(0.2, 0.6))
        else:  # site fence with cones
            b.add("box", (c[0], c[1], z), (rs.uniform(6, 15), 0.05, 2.0), yaw, "fence", 0.3)
            for j in range(rs.integers(2, 6)):
                q = c + t * (j * 1.5 - 3)
                b.add("cone", (q[0], q[1], z), (0.35, 0.35, 0.7), 0.0, "construction", 0.9)

    def tile_of(self, xy: np.ndarray) -> np.ndarray:
        return np.floor(np.asarray(xy, np.float64) / self.config.tile_m).astype(np.int64)

    def summary(self) -> dict:
        kinds: dict[str, int] = {}
        for d in self.route_district:
            kinds[self.districts[d].kind] = kinds.get(self.districts[d].kind, 0) + 1
        return {"seed": self.seed, "route_m": int(len(self.route)), "static_parts": int(len(self.static)),
                "parking_slots": int(len(self.parking)), "trees": int(len(self.trees)),
                "bushes": int(len(self.bushes)), "construction_sites": int(len(self.sites)),
                "districts_along_route_m": kinds, "tile_m": self.config.tile_m,
                "density": self.config.density}
