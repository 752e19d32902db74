"""The simulated LiDAR's beams: the sensor as simulated and the rays of one revolution.

:class:`LidarParams` is a spinning LiDAR as the simulator casts it, made from
a sensor preset or a sensor file (:meth:`LidarParams.from_sensor`): the real
beam elevations and azimuth count, each laser's origin height (the HDL-64E's
two laser blocks), range limits, the mounting (height, pitch, roll) and the
noise and dropout knobs the return model reads (:mod:`oreos.sim.lidar`);
:meth:`LidarParams.randomized` varies them per session as real rigs vary. The
scan geometry is here too: the ray directions and origins in the sensor frame
(:func:`base_rays`, cached per sensor), the ego vehicle under the sensor as
boxes (:func:`ego_boxes`) and the rays that hit it or fall in a field of view
the rig blocks (:func:`ego_mask`, :func:`blocked_rays`): those give no point.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from oreos.errors import SensorError
from oreos.sensors.lookup import get_sensor
from oreos.sensors.presets import SENSORS, SensorPreset
from oreos.sim.materials import MAT
from oreos.sim.parts import TEMPLATES, MeshChunk

SIM_SENSORS: tuple[str, ...] = tuple(n for n, s in SENSORS.items() if (s.beam_elevations_deg and s.azimuth_samples)
                                      or (not s.has_rings and s.points_per_s))
"""The presets the simulator can cast (besides any sensor file with a beam pattern or a scan pattern)."""


@dataclass(frozen=True)
class LidarParams:
    """A LiDAR as simulated: spinning (beams x azimuths), or a scan pattern without rings
    (:mod:`oreos.sim.patterns`: ``points_per_frame`` rays a scan within ``pattern_fov_deg``)."""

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
    pattern: str = "spinning"
    """``spinning``, or the scan pattern of a LiDAR without rings (``rosette``, ``non-repetitive``)."""
    points_per_frame: int = 0
    """Rays a scan of a pattern (``points_per_s * frame_s``)."""
    points_per_s: float = 0.0
    pattern_fov_deg: tuple[float, float, float, float] = (-180.0, 180.0, -90.0, 90.0)
    """The pattern's field of view: azimuth from, to, elevation from, to (degrees)."""

    @staticmethod
    def from_sensor(sensor: str | SensorPreset, azimuth_samples: int | None = None) -> LidarParams:
        """The simulated LiDAR of a preset or a sensor file: its beams, laser origins, platform, noise."""
        preset = get_sensor(sensor)
        if not preset.has_rings and preset.points_per_s:  # a scan pattern: its rays of one frame
            return LidarParams(preset.name, (), int(azimuth_samples or preset.azimuth_samples or preset.cols),
                               float(preset.max_range_m), max(float(preset.min_range_m), 0.1),
                               float(preset.mount_height_m), float(preset.range_noise_m),
                               ego_boxes_m=ego_boxes(preset.platform, preset.mount_height_m),
                               mount_pitch_deg=float(preset.mount_pitch_deg),
                               blocked_fov_deg=tuple(tuple(float(a) for a in b) for b in preset.blocked_fov_deg),
                               pattern=preset.scan_pattern,
                               points_per_frame=int(round(preset.points_per_s * preset.frame_s)),
                               points_per_s=float(preset.points_per_s),
                               pattern_fov_deg=(float(preset.azimuth_min_deg), float(preset.azimuth_max_deg),
                                                float(preset.fov_down_deg), float(preset.fov_up_deg)))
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


@functools.lru_cache(maxsize=8)
def base_rays(params: LidarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directions at phase 0, ray origins (sensor frame) and each beam's origin height, cached per sensor."""
    d = params.directions(0.0)
    o = params.ray_origins()
    z = np.asarray(params.beam_z_offsets_m or [0.0] * params.n_beams, np.float64)
    for arr in (d, o):
        arr.setflags(write=False)
    return d, o, z


def pattern_ego_mask(params: LidarParams, d_s: np.ndarray) -> np.ndarray:
    """Rays of a scan pattern (directions ``d_s`` from the sensor's origin) that hit the ego vehicle or a blocked
    part of the field of view (a pattern's rays change every scan: not cached)."""
    m = _ego_hits(np.zeros_like(d_s), d_s, params, np.full(len(d_s), np.inf, np.float32))
    if params.blocked_fov_deg:
        m |= blocked_rays(d_s, params.blocked_fov_deg)
    return m


@functools.lru_cache(maxsize=8)
def ego_mask(params: LidarParams) -> np.ndarray:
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
    v0, f0 = TEMPLATES["box"]
    chunks = []
    for x0, x1, y0, y1, z0, z1 in params.ego_boxes_m:
        v = v0 * [x1 - x0, y1 - y0, z1 - z0] + [(x0 + x1) / 2, (y0 + y1) / 2, z0]
        v = v @ T_world_sensor[:3, :3].T + T_world_sensor[:3, 3]
        F = len(f0)
        chunks.append(MeshChunk(v, f0.copy(), np.full(F, MAT["car"], np.int16), np.full(F, 0.2, np.float32),
                                np.zeros((F, 4), np.float32)))
    return MeshChunk.concat(chunks)
