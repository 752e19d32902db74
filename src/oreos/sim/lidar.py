"""The simulated spinning LiDAR: Embree ray casting against the tiles near the sensor.

Ray casting goes through ``embreex`` (Intel Embree) directly: one call casts
every ray of a scan (64 x 2083 for the HDL-64E) against a BVH of the triangles
within reach of the sensor. The world is cut in square tiles; a
:class:`SceneCache` keeps the Embree scene of the tiles around the sensor's
current tile and rebuilds it only when the sensor enters another tile, so a
town of any size costs the same per scan.

The sensor model (:class:`LidarParams`, :func:`cast_scan`): the real beam
elevations of the preset, a per-scan random azimuth phase, rays that pass
through foliage and fences with a probability (then re-cast behind the hit),
windows that swallow or pass rays, moving agents and the ego vehicle in a
second tiny scene (points on the ego car are removed), range noise, random and
incidence-dependent dropout, no return from the sky (a ray that hits nothing),
and intensity from material albedo and incidence angle, quantised like KITTI's.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, replace

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from oreos.errors import SensorError
from oreos.sensors.presets import SENSORS, SensorPreset
from oreos.sensors.lookup import get_sensor
from oreos.sim.materials import LOSS, MAT, PASS_THROUGH
from oreos.sim.parts import MeshChunk, Parts, parts_to_mesh
from oreos.sim.world import World

log = logging.getLogger(__name__)

SIM_SENSORS: tuple[str, ...] = tuple(n for n, s in SENSORS.items() if s.beam_elevations_deg and s.azimuth_samples)
"""The presets the simulator can cast (besides any sensor file with a beam pattern)."""
BLOCK_TILES = 2
"""The scene is rebuilt when the sensor enters another block of BLOCK_TILES x BLOCK_TILES tiles."""


@dataclass(frozen=True)
class LidarParams:
    """A spinning LiDAR as simulated."""

    name: str
    elevations_deg: tuple[float, ...]
    azimuth_samples: int
    max_range_m: float
    min_range_m: float
    mount_height_m: float
    range_noise_m: float = 0.02
    dropout: float = 0.02
    """Probability that a return is lost at random."""
    grazing_dropout: float = 0.6
    """Extra loss probability at grazing incidence (cos < 0.12)."""
    intensity_noise: float = 0.08
    beam_z_offsets_m: tuple[float, ...] = ()
    """Height of each laser's origin above the sensor frame's origin (HDL-64E: two blocks)."""
    ego_boxes_m: tuple[tuple[float, float, float, float, float, float], ...] = ()
    """The ego vehicle in the sensor frame as boxes x0 x1 y0 y1 z0 z1 (rays hitting it give no point)."""
    blocked_fov_deg: tuple[tuple[float, float, float, float], ...] = ()
    """Azimuth / elevation ranges the rig blocks (:attr:`oreos.sensors.SensorPreset.blocked_fov_deg`): no point."""
    mount_pitch_deg: float = 0.0
    """The sensor's pitch on the vehicle (the preset's, varied per session when the attitude effect is on)."""
    mount_roll_deg: float = 0.0
    attitude_jitter_deg: float = 0.0
    """Per-scan pitch and roll noise (suspension), standard deviation."""

    @staticmethod
    def from_sensor(sensor: str | SensorPreset, azimuth_samples: int | None = None) -> LidarParams:
        """The simulated LiDAR of a preset or a sensor file: its beams, laser origins, platform, noise."""
        preset = get_sensor(sensor)
        if not preset.beam_elevations_deg or not preset.azimuth_samples:
            raise SensorError(f"sensor {preset.name!r} has no beam pattern to simulate")
        az = int(azimuth_samples or preset.azimuth_samples)
        if az < 8:
            raise SensorError(f"azimuth_samples must be >= 8, got {az}")
        n = len(preset.beam_elevations_deg)
        # near points of the HDL-64E appear at other elevations than their beam's (two laser blocks
        # above the origin), which is what fills every row of KITTI's range images
        offs = tuple(float(z) for z in preset.beam_z_offsets_m) or (0.0,) * n
        return LidarParams(preset.name, tuple(float(e) for e in preset.beam_elevations_deg), az,
                           float(preset.max_range_m), max(float(preset.min_range_m), 0.9),
                           float(preset.mount_height_m), float(preset.range_noise_m),
                           ego_boxes_m=ego_boxes(preset.platform, preset.mount_height_m), beam_z_offsets_m=offs,
                           mount_pitch_deg=float(preset.mount_pitch_deg),
                           blocked_fov_deg=tuple(tuple(float(a) for a in b) for b in preset.blocked_fov_deg))

    def randomized(self, rng: np.random.Generator, attitude: bool = True) -> LidarParams:
        """The same sensor with per-session variation: height, noise, dropout (what real rigs vary).

        ``attitude``: the mounting pitch and roll vary by up to 0.3 deg a session and every scan has 0.1 deg
        of suspension noise; off, the sensor sits level on the vehicle (as before the effect was added).
        """
        drawn = replace(
            self,
            mount_height_m=self.mount_height_m + float(rng.uniform(-0.04, 0.04)),
            range_noise_m=float(self.range_noise_m * rng.uniform(0.6, 1.5)),
            dropout=float(rng.uniform(0.002, 0.02)),
            grazing_dropout=float(rng.uniform(0.4, 0.8)),
            intensity_noise=float(rng.uniform(0.05, 0.12)),
        )
        if not attitude:
            return replace(drawn, mount_pitch_deg=0.0, mount_roll_deg=0.0, attitude_jitter_deg=0.0)
        a = np.random.default_rng([int(rng.integers(1 << 31)), 7])  # its own stream: the draws above stay
        return replace(drawn, mount_pitch_deg=self.mount_pitch_deg + float(a.uniform(-0.3, 0.3)),
                       mount_roll_deg=self.mount_roll_deg + float(a.uniform(-0.3, 0.3)), attitude_jitter_deg=0.1)

    @property
    def n_beams(self) -> int:
        return len(self.elevations_deg)

    def directions(self, phase: float = 0.0) -> np.ndarray:
        """Unit ray directions in the sensor frame, ``(beams * azimuths, 3)`` float32, beam-major.

        ``phase`` (in units of one azimuth step) shifts the azimuth grid.
        """
        el = np.radians(np.asarray(self.elevations_deg, np.float64))
        az = (np.arange(self.azimuth_samples) + phase) * (2 * np.pi / self.azimuth_samples) - np.pi
        ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
        d = np.stack([ce * np.cos(az)[None, :], ce * np.sin(az)[None, :],
                      np.broadcast_to(se, (len(el), len(az)))], -1)
        return d.reshape(-1, 3).astype(np.float32)

    def ray_origins(self) -> np.ndarray:
        """Origin of every ray in the sensor frame, ``(beams * azimuths, 3)`` float32 (beam-major)."""
        o = np.zeros((self.n_beams, self.azimuth_samples, 3), np.float32)
        if self.beam_z_offsets_m:
            o[..., 2] = np.asarray(self.beam_z_offsets_m, np.float32)[:, None]
        return o.reshape(-1, 3)


def ego_boxes(platform: str, mount_height_m: float) -> tuple[tuple[float, float, float, float, float, float], ...]:
    """The vehicle under the sensor in the sensor frame, boxes x0 x1 y0 y1 z0 z1 (``platform``: car, small, none)."""
    h = mount_height_m
    if platform == "car":
        # a station wagon under a roof-mounted sensor (KITTI): body with hood / trunk, cabin; blocks the
        # lowest beams to the front and back, not sideways (as in the real frames)
        return ((-2.6, 2.2, -0.9, 0.9, -h - 0.2, -0.95), (-1.2, 0.4, -0.7, 0.7, -h - 0.2, -0.35))
    if platform == "small":  # a small platform (NCLT Segway): a small footprint
        return ((-0.6, 0.5, -0.4, 0.4, -h - 0.2, -0.3),)
    if platform == "none":
        return ()
    raise SensorError(f"platform {platform!r} unknown; choose one of: car, small, none")


# --------------------------------------------------------------------------- scenes


@dataclass
class _Scene:
    scene: rtcore_scene.EmbreeScene | None
    origin: np.ndarray
    material: np.ndarray
    albedo: np.ndarray
    facade: np.ndarray
    n_triangles: int


SKY = len(PASS_THROUGH)
"""Material id of a miss: the per-triangle arrays of a scene carry it at index -1 (primID -1)."""
LOSS_EXT = np.append(LOSS, np.float32(0.0))


def build_scene(chunk: MeshChunk, origin: np.ndarray) -> _Scene:
    """An Embree scene of ``chunk`` with coordinates relative to ``origin`` (float32 precision).

    The per-triangle arrays get one more entry at the end (the sky) so that
    indexing them with Embree's primID -1 of a miss is valid.
    """
    material = np.append(chunk.material, np.int16(SKY))
    albedo = np.append(chunk.albedo, np.float32(0.0))
    facade = np.concatenate([chunk.facade, np.zeros((1, 4), np.float32)])
    if not len(chunk.faces):
        return _Scene(None, origin, material, albedo, facade, 0)
    sc = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=sc, vertices=(chunk.vertices - origin).astype(np.float32),
                 indices=chunk.faces.astype(np.int32))
    return _Scene(sc, origin, material, albedo, facade, len(chunk.faces))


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
        self._scene: _Scene | None = None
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

    def scene_at(self, xy: np.ndarray) -> _Scene:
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


# --------------------------------------------------------------------------- casting

def _cast(scene: _Scene, origins: np.ndarray, dirs: np.ndarray):
    """(t, prim, Ng) of the first hit (t = inf, prim = -1 on a miss)."""
    n = len(dirs)
    if scene.scene is None or n == 0:
        return np.full(n, np.inf, np.float32), np.full(n, -1, np.int32), np.zeros((n, 3), np.float32)
    o = np.ascontiguousarray((origins - scene.origin).astype(np.float32))
    res = scene.scene.run(o, np.ascontiguousarray(dirs, dtype=np.float32), output=1)
    prim = res["primID"]
    t = np.where(prim >= 0, res["tfar"], np.inf).astype(np.float32)
    return t, prim, res["Ng"]


def cast_scan(cache: SceneCache, T_world_sensor: np.ndarray, params: LidarParams, rng: np.random.Generator,
              agents: Parts | None = None, foliage_pass: float | None = None,
              max_passes: int = 3) -> np.ndarray:
    """One revolution of the LiDAR at ``T_world_sensor``: ``(N, 4)`` float32 x y z intensity, sensor frame."""
    R = T_world_sensor[:3, :3]
    o = T_world_sensor[:3, 3]
    phase = float(rng.uniform(0.0, 1.0))
    dirs0, o_s, zoff_beam = _base_rays(params)
    a = phase * 2 * np.pi / params.azimuth_samples  # the azimuth phase is a rotation about z
    Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    d_s = _rotate(dirs0, Rz)
    d_w = _rotate(dirs0, R @ Rz)
    n = len(d_s)
    scene = cache.scene_at(o)
    pass_p = np.append(PASS_THROUGH, np.float32(0.0))  # index SKY: a miss passes nothing
    if foliage_pass is not None:
        pass_p[MAT["foliage"]] = foliage_pass
    origins = np.repeat((o + zoff_beam[:, None] * R[:, 2]).astype(np.float32), params.azimuth_samples, axis=0)
    t, prim, ng = _cast(scene, origins, d_w)
    t_acc = np.zeros(n, np.float32)
    lost = np.zeros(n, bool)
    active = np.arange(n)  # rays whose current hit has not been looked at yet
    for k in range(max_passes):
        mat = scene.material[prim[active]]
        p = pass_p[mat]
        u_pass = rng.random(len(active), dtype=np.float32)
        u_loss = rng.random(len(active), dtype=np.float32)
        # windows: part of a facade is glass, which swallows most rays and lets some through
        bsel = np.flatnonzero(mat == MAT["building"])
        if len(bsel):
            bi = active[bsel]
            fac = scene.facade[prim[bi]]
            pts = o + d_w[bi] * (t_acc[bi] + t[bi])[:, None]
            g = ng[bi]
            nz = np.abs(g[:, 2]) / np.maximum(np.sqrt((g * g).sum(1)), 1e-9)
            cf, sf = np.cos(fac[:, 0]), np.sin(fac[:, 0])
            along = pts[:, 0] * cf + pts[:, 1] * sf
            across = -pts[:, 0] * sf + pts[:, 1] * cf
            # the horizontal coordinate that runs along the wall that was hit
            h = np.where(np.abs(g[:, 0] * cf + g[:, 1] * sf) > np.abs(-g[:, 0] * sf + g[:, 1] * cf), across, along)
            spacing = np.maximum(fac[:, 2], 1e-3)
            zrel = pts[:, 2] - fac[:, 1]
            zm = np.mod(zrel, 3.0)
            win = ((fac[:, 3] > 0) & (nz < 0.5) & (zrel > 1.5) & (zm > 0.9) & (zm < 2.3)
                   & (np.mod(h, spacing) < fac[:, 3] * spacing))
            wi = bi[win]
            lost[wi] |= u_loss[bsel[win]] < 0.45
            p[bsel[win]] = np.where(lost[wi], 0.0, 0.5)
        # glass: most rays are lost, some go through
        gl = np.flatnonzero(LOSS_EXT[mat] > 0)
        if len(gl):
            lost[active[gl]] |= u_loss[gl] < LOSS_EXT[mat[gl]]
        through = ~lost[active] & (u_pass < p)
        if k == max_passes - 1 or not through.any():
            break
        idx = active[through]
        t_acc[idx] += t[idx] + 0.05
        t2, p2, n2 = _cast(scene, origins[idx] + d_w[idx] * t_acc[idx, None], d_w[idx])
        t[idx], prim[idx], ng[idx] = t2, p2, n2
        active = idx
    t_static = t_acc + t
    mat_hit = scene.material[prim]
    alb = scene.albedo[prim]
    # moving agents: a small second scene, cast only with the rays of the columns they cover
    t_final = t_static
    if agents is not None and len(agents):
        dyn = parts_to_mesh(agents)
        cols = _columns_covering(agents, T_world_sensor, params.azimuth_samples, phase)
        if len(cols):
            ray_idx = (np.arange(params.n_beams)[:, None] * params.azimuth_samples + cols[None, :]).ravel()
            dsc = build_scene(dyn, o.copy())
            td, pd, nd = _cast(dsc, origins[ray_idx], d_w[ray_idx])
            closer = td < t_static[ray_idx]
            ri = ray_idx[closer]
            pi = pd[closer]
            t_final = t_static.copy()
            t_final[ri] = td[closer]
            mat_hit[ri] = dsc.material[pi]
            lost[ri] = rng.random(len(ri), dtype=np.float32) < LOSS_EXT[dsc.material[pi]]
            alb[ri] = dsc.albedo[pi]
            ng[ri] = nd[closer]
    # the ego vehicle (fixed in the sensor frame): rays that hit it give no point
    on_ego = _ego_mask(params)
    # returns
    valid = np.isfinite(t_final) & ~lost & ~on_ego
    valid &= (t_final > params.min_range_m) & (t_final < params.max_range_m)
    cos_inc = np.abs((ng * d_w).sum(1)) / np.maximum(np.linalg.norm(ng, axis=1), 1e-9)
    idx = np.flatnonzero(valid)
    ci = cos_inc[idx]
    p_drop = params.dropout + params.grazing_dropout * np.clip((0.12 - ci) / 0.12, 0.0, 1.0)
    p_drop = p_drop + 0.5 * (t_final[idx] / params.max_range_m) ** 2 * (alb[idx] < 0.12)
    idx = idx[rng.random(len(idx), dtype=np.float32) >= p_drop]
    m = len(idx)
    r = t_final[idx] + np.float32(params.range_noise_m) * rng.standard_normal(m, dtype=np.float32)
    # rays enter foliage before they come back: volumetric scatter inside crowns and bushes
    mh = mat_hit[idx]
    leafy = np.flatnonzero((mh == MAT["foliage"]) | (mh == MAT["bush"]))
    r[leafy] += np.minimum(rng.standard_exponential(len(leafy), dtype=np.float32) * np.float32(0.35),
                           np.float32(1.2))
    inten = alb[idx] * (0.9 + 0.5 * cos_inc[idx]) * (
        1.0 + np.float32(params.intensity_noise) * rng.standard_normal(m, dtype=np.float32))
    inten = np.round(np.clip(inten, 0.0, 0.99), 2)
    pts = np.empty((len(idx), 4), np.float32)
    pts[:, :3] = o_s[idx] + d_s[idx] * r[:, None]
    pts[:, 3] = inten
    return pts


def _columns_covering(parts: Parts, T_world_sensor: np.ndarray, n_az: int, phase: float) -> np.ndarray:
    """Azimuth columns whose rays can hit ``parts`` (the azimuth span of each part's bounding box)."""
    c, s_ = np.cos(parts.yaw), np.sin(parts.yaw)
    sx, sy, sz = parts.size[:, 0] / 2, parts.size[:, 1] / 2, parts.size[:, 2]
    ux = np.array([-1, 1, 1, -1] * 2)[None, :] * sx[:, None]
    uy = np.array([-1, -1, 1, 1] * 2)[None, :] * sy[:, None]
    uz = np.array([0] * 4 + [1] * 4)[None, :] * sz[:, None]
    corners = np.stack([parts.center[:, 0:1] + c[:, None] * ux - s_[:, None] * uy,
                        parts.center[:, 1:2] + s_[:, None] * ux + c[:, None] * uy,
                        parts.center[:, 2:3] + uz], -1)  # (K, 8, 3)
    v = (corners - T_world_sensor[:3, 3]) @ T_world_sensor[:3, :3]
    az = np.arctan2(v[..., 1], v[..., 0])
    ref = az[:, :1]
    rel = (az - ref + np.pi) % (2 * np.pi) - np.pi
    lo = ref[:, 0] + rel.min(1)
    hi = ref[:, 0] + rel.max(1)
    step = 2 * np.pi / n_az
    mask = np.zeros(n_az, bool)
    for a0, a1 in zip(lo, hi):
        c0 = int(np.floor((a0 + np.pi) / step - phase)) - 1
        c1 = int(np.ceil((a1 + np.pi) / step - phase)) + 1
        mask[np.arange(c0, c1 + 1) % n_az] = True
    return np.flatnonzero(mask)


def _rotate(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``v @ M.T`` for many float32 vectors, without BLAS (whose threads stall on a busy machine)."""
    M = M.astype(np.float32)
    out = v[:, 0:1] * M[:, 0]
    out += v[:, 1:2] * M[:, 1]
    out += v[:, 2:3] * M[:, 2]
    return out


@functools.lru_cache(maxsize=8)
def _base_rays(params: LidarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directions at phase 0, ray origins (sensor frame) and each beam's origin height, cached per sensor."""
    d = params.directions(0.0)
    o = params.ray_origins()
    z = np.asarray(params.beam_z_offsets_m or [0.0] * params.n_beams, np.float64)
    for arr in (d, o):
        arr.setflags(write=False)
    return d, o, z


@functools.lru_cache(maxsize=8)
def _ego_mask(params: LidarParams) -> np.ndarray:
    """Rays that hit the ego vehicle (fixed in the sensor frame; the azimuth phase, < 1 column, is ignored)."""
    d = params.directions(0.5)
    m = _ego_hits(params.ray_origins(), d, params, np.full(params.n_beams * params.azimuth_samples, np.inf,
                                                           np.float32))
    if params.blocked_fov_deg:
        m |= blocked_rays(d, params.blocked_fov_deg)
    m.setflags(write=False)
    return m


def blocked_rays(d_s: np.ndarray, blocked_fov_deg: tuple[tuple[float, float, float, float], ...]) -> np.ndarray:
    """Rays (unit directions, sensor frame) inside any ``(az_from, az_to, el_from, el_to)`` range, degrees."""
    az = np.degrees(np.arctan2(d_s[:, 1], d_s[:, 0]))
    el = np.degrees(np.arcsin(np.clip(d_s[:, 2], -1.0, 1.0)))
    hit = np.zeros(len(d_s), bool)
    for a0, a1, e0, e1 in blocked_fov_deg:
        hit |= (az >= a0) & (az <= a1) & (el >= e0) & (el <= e1)
    return hit


def _ego_hits(o_s: np.ndarray, d_s: np.ndarray, params: LidarParams, t: np.ndarray) -> np.ndarray:
    """Rays (sensor frame, from ``o_s``) that hit an ego box before ``t``."""
    hit = np.zeros(len(d_s), bool)
    if not params.ego_boxes_m:
        return hit
    zmax = max(b[5] for b in params.ego_boxes_m)
    ext = max(max(abs(b[0]), abs(b[1]), abs(b[2]), abs(b[3])) for b in params.ego_boxes_m)
    zmax -= float(o_s[:, 2].max())
    cand = np.flatnonzero(d_s[:, 2] < zmax / np.hypot(ext, zmax) * 0.999 + 1e-6) if zmax < 0 else \
        np.arange(len(d_s))
    d = d_s[cand].astype(np.float64)
    oc = o_s[cand].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        for x0, x1, y0, y1, z0, z1 in params.ego_boxes_m:
            lo = np.array([x0, y0, z0])
            hi = np.array([x1, y1, z1])
            a = (lo - oc) * inv
            b = (hi - oc) * inv
            tmin = np.nanmax(np.minimum(a, b), axis=1)
            tmax = np.nanmin(np.maximum(a, b), axis=1)
            h = (tmax >= np.maximum(tmin, 0.0)) & (tmin < t[cand])
            hit[cand[h]] = True
    return hit


def _ego_chunk(params: LidarParams, T_world_sensor: np.ndarray) -> MeshChunk:
    from oreos.sim.parts import TEMPLATES

    v0, f0 = TEMPLATES["box"]
    chunks = []
    for x0, x1, y0, y1, z0, z1 in params.ego_boxes_m:
        v = v0 * [x1 - x0, y1 - y0, z1 - z0] + [(x0 + x1) / 2, (y0 + y1) / 2, z0]
        v = v @ T_world_sensor[:3, :3].T + T_world_sensor[:3, 3]
        F = len(f0)
        chunks.append(MeshChunk(v, f0.copy(), np.full(F, MAT["car"], np.int16), np.full(F, 0.2, np.float32),
                                np.zeros((F, 4), np.float32)))
    return MeshChunk.concat(chunks)
