"""Named LiDAR sensor presets (:data:`SENSORS`); :func:`oreos.sensors.lookup.get_sensor` resolves a name or a YAML file.

A preset fixes the range image a scan is projected to (rows, columns, vertical
field of view, maximum range) and, for the simulator, the real beam pattern of
the sensor (beam elevations, azimuth samples per revolution, per-laser origin
heights, mount height, range noise, the platform under it). A sensor of one's
own is a YAML file, see :mod:`oreos.sensors.file`.

Sources of the numbers (datasheets and manuals, cited per preset below):
Velodyne HDL-32E user manual (63-9113, vertical angle table), VLP-16 user
manual (63-9243, laser table), VLP-32C user manual (63-9325 Rev C, Table 9-6
"azimuth offsets by elevation"), Ouster OS1 gen1 datasheet (range 0.8-120 m,
repeatability +-1.5 / 3 / 10 cm at SNR 250 / 100 / 12, vertical field of view
+-16.6 deg for 64 beams and +-22.5 deg for 128, 512 / 1024 / 2048 columns) and
the Ouster OS0 datasheet (90 deg vertical field of view, about 50 m at 80 %
reflectivity), the Livox Avia user manual (v1.0 2020.10, Specifications: a non-repetitive scan of
70.4 deg (horizontal) x 77.2 deg (vertical), 240,000 points/s first return, range precision 2 cm at
20 m, 450 m at 80 % reflectivity) and the Livox Mid-360 user manual (v1.0 2023.01, Specifications:
360 deg x -7..+52 deg, non-repetitive, 200,000 points/s, 70 m at 80 % / 40 m at 10 % reflectivity,
0.1 m blind zone, range precision 2 cm at 10 m). Mount heights are of the platforms, not of the sensors: KITTI's
1.73 m, and for the Ouster OS1-64 1.57 m, which puts the simulated scans' fitted
road plane where the real MulRan scans have theirs (1.47 m under the sensor,
``scripts/realism.py``; the fit sits about 0.1 m above the simulated road, on its
camber and kerbs). The HDL-64E's mounting pitch (-0.5 deg) is the median pitch of
the road plane in the real KITTI frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oreos.errors import SensorError

PLATFORMS: tuple[str, ...] = ("car", "small", "none")
"""The ego vehicle the simulator puts under the sensor: a station wagon, a small robot, nothing."""

SCAN_PATTERNS: tuple[str, ...] = ("spinning", "rosette", "non-repetitive")
"""How a LiDAR's returns cover its field of view: ``spinning`` (rings: beams at fixed elevations turned
about z), ``rosette`` (Livox Avia: two counter-rotating prisms trace rose petals over a limited field of
view, never the same twice) or ``non-repetitive`` (Livox Mid-360: 360 deg, elevations that never repeat)."""


@dataclass(frozen=True)
class SensorPreset:
    """A LiDAR and the range image it is projected to.

    Image rows are spread uniformly over ``[fov_down_deg, fov_up_deg]``; row 0
    is the top (``fov_up_deg``). See :mod:`oreos.sensors.projection` for the column
    convention.
    """

    name: str
    rows: int
    cols: int
    fov_up_deg: float
    fov_down_deg: float
    max_range_m: float
    min_range_m: float = 0.0
    # --- the physical sensor, used by the simulator ---
    beam_elevations_deg: tuple[float, ...] = field(default=(), repr=False)
    azimuth_samples: int = 0
    mount_height_m: float = 1.73
    mount_pitch_deg: float = 0.0
    """Pitch of the sensor on its vehicle (simulator; measured as the road plane's pitch in real frames)."""
    range_noise_m: float = 0.02
    description: str = ""
    beam_z_offsets_m: tuple[float, ...] = field(default=(), repr=False)
    """Height of each laser's origin above the sensor frame's origin (empty: all at the origin)."""
    platform: str = "car"
    """One of :data:`PLATFORMS`: the ego vehicle whose rays the simulator removes."""
    blocked_fov_deg: tuple[tuple[float, float, float, float], ...] = field(default=(), repr=False)
    """Parts of the field of view that the rig itself blocks in every scan (a radar or mast beside the
    LiDAR, the roof ahead of it), as ``(azimuth_from, azimuth_to, elevation_from, elevation_to)`` in degrees
    (sensor frame, azimuth counter-clockwise from +x): the simulator gives no return there (the ``rig``
    realism effect)."""
    azimuth_min_deg: float = -180.0
    azimuth_max_deg: float = 180.0
    """The horizontal field of view (sensor frame, counter-clockwise from +x): -180..180 for a spinning LiDAR.
    A limited one's image columns span only this range (:mod:`oreos.sensors.projection`): what lies beside it
    is outside the view, not a missing return."""
    scan_pattern: str = "spinning"
    """One of :data:`SCAN_PATTERNS`."""
    points_per_s: int = 0
    """Returns a second of a non-repetitive LiDAR (datasheet): the simulator casts ``points_per_s * frame_s``
    rays a scan along its pattern (0 for a spinning one: ``beams * azimuth_samples``)."""
    frame_s: float = 0.1
    """The time one scan accumulates (10 Hz)."""

    @property
    def fov_deg(self) -> float:
        return abs(self.fov_up_deg) + abs(self.fov_down_deg)

    def __post_init__(self) -> None:
        if self.scan_pattern not in SCAN_PATTERNS:
            raise SensorError(f"sensor {self.name!r}: scan_pattern {self.scan_pattern!r} unknown; choose one of: "
                              f"{', '.join(SCAN_PATTERNS)}")
        if not -180.0 <= self.azimuth_min_deg < self.azimuth_max_deg <= 180.0:
            raise SensorError(f"sensor {self.name!r}: azimuth {self.azimuth_min_deg:g}..{self.azimuth_max_deg:g} deg "
                              "must rise within -180..180 deg")

    @property
    def azimuth_span_deg(self) -> float:
        return self.azimuth_max_deg - self.azimuth_min_deg

    @property
    def full_circle(self) -> bool:
        """Whether the image's columns go all around (a yaw is then a roll of the columns)."""
        return self.azimuth_span_deg >= 360.0

    @property
    def has_rings(self) -> bool:
        """A spinning LiDAR: its returns lie on rings (beams at fixed elevations)."""
        return self.scan_pattern == "spinning"

    @property
    def deg_per_col(self) -> float:
        return self.azimuth_span_deg / self.cols

    @property
    def n_beams(self) -> int:
        return len(self.beam_elevations_deg) or self.rows

    def beam_elevations(self) -> np.ndarray:
        """Beam elevations in degrees, top beam first, float32."""
        if self.beam_elevations_deg:
            return np.asarray(self.beam_elevations_deg, dtype=np.float32)
        return np.linspace(self.fov_up_deg, self.fov_down_deg, self.rows, dtype=np.float32)


def _hdl64_elevations() -> tuple[float, ...]:
    # HDL-64E S2: an upper block of 32 lasers at about 1/3 deg spacing and a
    # lower block of 32 at about 1/2 deg spacing (datasheet, KITTI calibration).
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.8, 32)
    return tuple(float(x) for x in np.concatenate([upper, lower]))


# the HDL-64E's lasers sit in two blocks above the frame origin (vertical offset corrections of the
# S2 calibration: about 0.12-0.2 m; 0.14 m upper, 0.12 m lower block here, which matches the ring
# spacing of the real KITTI frames at the block border)
_HDL64_Z_OFFSETS: tuple[float, ...] = (0.14,) * 32 + (0.12,) * 32


def _uniform(top: float, bottom: float, n: int) -> tuple[float, ...]:
    return tuple(float(x) for x in np.linspace(top, bottom, n))


def rows_centred_fov(beams: tuple[float, ...], rows: int) -> tuple[float, float]:
    """``(fov_up, fov_down)`` that put the top and bottom beams in the middle of the first and last rows.

    With one row per beam each beam then sits half a row from its row's borders, so
    per-unit calibration (a few hundredths of a degree) never moves a beam into its
    neighbour's row.
    """
    top, bottom = max(beams), min(beams)
    half = 0.5 * ((top - bottom) / (rows - 1) if rows > 1 and top > bottom else 1.0)
    return round(top + half, 6), round(bottom - half, 6)


# VLP-32C, Table 9-6 of its user manual (63-9325 Rev C): 32 lasers from +15 to -25 deg, 1/3 deg apart
# around the horizon and sparse towards both ends
_VLP32C = (15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0,
           -0.333, -0.667, -1.0, -1.333, -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0,
           -4.667, -5.333, -6.148, -7.254, -8.843, -11.31, -15.639, -25.0)

# The Ouster OS1-64 (gen1) of MulRan, measured: the 64 ring elevations of the 21 real KAIST03 scans in
# ../shared/data/mulran (median elevation of each ring, seen from the frame origin). They span
# +17.84..-15.65 deg, not the datasheet's +16.6..-16.6, with the 4-beam stagger of the gen1 optics.
_MULRAN_OS1_64 = (
    17.84, 17.217, 16.629, 16.073, 15.615, 15.012, 14.444, 13.91, 13.442, 12.852, 12.305, 11.751,
    11.309, 10.734, 10.182, 9.633, 9.189, 8.63, 8.086, 7.54, 7.079, 6.535, 5.977, 5.443, 4.989, 4.442,
    3.891, 3.338, 2.894, 2.346, 1.799, 1.246, 0.805, 0.262, -0.29, -0.842, -1.282, -1.84, -2.274,
    -2.938, -3.382, -3.921, -4.478, -5.037, -5.47, -6.019, -6.575, -7.131, -7.574, -8.118, -8.664,
    -9.239, -9.675, -10.224, -10.78, -11.347, -11.803, -12.337, -12.908, -13.489, -13.947, -14.497,
    -15.062, -15.654)

# What MulRan's rig blocks: the pixels of the os1-64-mulran image that hold no point in any of the 21
# KAIST03 keyframes of ../shared/data (32 % of the image): a sector ahead of the LiDAR at every
# elevation (az -33..+38 deg: the radar and its mount), widening below -5 deg to the whole front half
# below -9 deg (the roof and bonnet ahead of the sensor). Measured per row; the steps are rounded.
_MULRAN_BLOCKED: tuple[tuple[float, float, float, float], ...] = (
    (-33.0, 38.0, -90.0, 90.0), (-41.0, 39.0, -90.0, -5.2), (-52.0, 46.0, -90.0, -6.4),
    (-63.0, 55.0, -90.0, -7.3), (-74.0, 62.0, -90.0, -7.9), (-88.0, 86.0, -90.0, -8.9))


# What KITTI's rig blocks: where the HDL-64E's lasers below -17 deg return nothing in any of the 13 KITTI
# frames of ../shared/data (five places of 00, one of 08 seen twice): ahead of the sensor (-18..+18 deg below -21.5 deg: the camera
# bar and bonnet), on the right behind it (-78..-57 deg: the rig's mast) and behind it (the boot, beyond
# the simulated car). Made by ``scripts/measure_rig.py`` (3 deg bins, runs of 9 deg or more), which
# prints these ranges; ``tests/test_rig.py`` checks them against the real frames.
_KITTI_BLOCKED: tuple[tuple[float, float, float, float], ...] = (
    (-78.0, -63.0, -17.845, -17.33), (168.0, 180.0, -21.451, -18.876), (-78.0, -57.0, -22.482, -19.391),
    (-180.0, -153.0, -24.542, -20.421), (-18.0, 18.0, -90.0, -21.451), (156.0, 180.0, -24.027, -21.451),
    (-78.0, -63.0, -23.512, -22.482), (147.0, 180.0, -24.542, -24.027), (-180.0, -162.0, -90.0, -24.542),
    (129.0, 180.0, -90.0, -24.542))

def _beam_preset(name: str, beams: tuple[float, ...], cols: int, **kw) -> SensorPreset:
    """A preset with one image row per beam, rows centred on the beams (see :func:`rows_centred_fov`)."""
    up, down = rows_centred_fov(beams, len(beams))
    return SensorPreset(name=name, rows=len(beams), cols=cols, fov_up_deg=up, fov_down_deg=down,
                        beam_elevations_deg=beams, **kw)


SENSORS: dict[str, SensorPreset] = {
    "hdl64": SensorPreset(
        name="hdl64", rows=64, cols=900, fov_up_deg=2.0, fov_down_deg=-24.8,
        max_range_m=80.0, beam_elevations_deg=_hdl64_elevations(),
        azimuth_samples=2083, mount_height_m=1.73, range_noise_m=0.02, mount_pitch_deg=-0.5,
        description="Velodyne HDL-64E S2 (KITTI), 10 Hz", beam_z_offsets_m=_HDL64_Z_OFFSETS,
        blocked_fov_deg=_KITTI_BLOCKED,
    ),
    # HDL-32E user manual: 32 lasers +10.67..-30.67 deg, 1.33 deg apart; returns 5 cm - 100 m, +-2 cm;
    # about 695,000 points a second, so 2,172 firings a turn at 10 Hz (the real pair of ../shared/data: 69k points)
    "hdl32": SensorPreset(
        name="hdl32", rows=32, cols=900, fov_up_deg=10.67, fov_down_deg=-30.67,
        max_range_m=70.0, beam_elevations_deg=_uniform(10.67, -30.67, 32),
        azimuth_samples=2172, mount_height_m=1.2, range_noise_m=0.02,
        description="Velodyne HDL-32E (NCLT Segway), 10 Hz", platform="small",
    ),
    # VLP-16 user manual: 16 lasers +15..-15 deg, 2 deg apart; 100 m, +-3 cm; 0.2 deg at 10 Hz
    "vlp16": SensorPreset(
        name="vlp16", rows=16, cols=900, fov_up_deg=15.0, fov_down_deg=-15.0,
        max_range_m=100.0, beam_elevations_deg=_uniform(15.0, -15.0, 16),
        azimuth_samples=1800, mount_height_m=1.0, range_noise_m=0.03,
        description="Velodyne VLP-16 Puck, 10 Hz", platform="small",
    ),
    # VLP-32C user manual: 200 m, +-3 cm; 0.2 deg at 10 Hz (1800 firings a turn); image 900 columns
    # like the other Velodyne presets. Its dense middle beams share image rows (uniform rows).
    "vlp32c": _beam_preset(
        "vlp32c", _VLP32C, 900, max_range_m=200.0, azimuth_samples=1800, mount_height_m=1.73,
        range_noise_m=0.03, description="Velodyne VLP-32C Ultra Puck, 10 Hz",
    ),
    # OS1 gen1 datasheet: +16.6..-16.6 deg, 0.8-120 m, +-3 cm at SNR 100; 1024 x 10 Hz
    "os1-64": SensorPreset(
        name="os1-64", rows=64, cols=1024, fov_up_deg=16.6, fov_down_deg=-16.6,
        max_range_m=120.0, beam_elevations_deg=_uniform(16.6, -16.6, 64),
        azimuth_samples=1024, mount_height_m=1.57, range_noise_m=0.03,
        description="Ouster OS1-64 (gen1 datasheet), 1024 x 10 Hz",
    ),
    "os1-64-mulran": _beam_preset(
        "os1-64-mulran", _MULRAN_OS1_64, 1024, max_range_m=120.0, min_range_m=0.8, azimuth_samples=1024,
        mount_height_m=1.57, range_noise_m=0.03, blocked_fov_deg=_MULRAN_BLOCKED,
        description="Ouster OS1-64 of MulRan (beam elevations and what its rig blocks measured on its scans), "
                    "1024 x 10 Hz",
    ),
    # OS1 gen1 datasheet, 128 beams: +22.5..-22.5 deg; Ouster's default mode 1024 x 10 Hz
    "os1-128": _beam_preset(
        "os1-128", _uniform(22.5, -22.5, 128), 1024, max_range_m=120.0, min_range_m=0.8,
        azimuth_samples=1024, mount_height_m=1.73, range_noise_m=0.03,
        description="Ouster OS1-128, 1024 x 10 Hz",
    ),
    # OS0 datasheet: 90 deg vertical field of view (+45..-45), about 50 m, +-3 cm; 1024 x 10 Hz
    "os0-64": _beam_preset(
        "os0-64", _uniform(45.0, -45.0, 64), 1024, max_range_m=50.0, min_range_m=0.3,
        azimuth_samples=1024, mount_height_m=1.73, range_noise_m=0.03,
        description="Ouster OS0-64 (ultra-wide), 1024 x 10 Hz",
    ),
    # Livox Avia (user manual v1.0, Specifications): non-repetitive rosette over 70.4 x 77.2 deg, 240,000 points/s,
    # 2 cm at 20 m, 450 m at 80 % reflectivity; closer than 1 m dropped (FAST-LIO's Avia setting, as in the real
    # keyframes of ../shared/data/avia). Image: 0.5 deg pixels over its own field of view only.
    "avia": SensorPreset(
        name="avia", rows=154, cols=141, fov_up_deg=38.6, fov_down_deg=-38.6, max_range_m=450.0, min_range_m=1.0,
        azimuth_min_deg=-35.2, azimuth_max_deg=35.2, scan_pattern="rosette", points_per_s=240_000,
        azimuth_samples=720, mount_height_m=1.3, range_noise_m=0.02, platform="small",
        description="Livox Avia, 70.4 x 77.2 deg non-repetitive rosette, 10 Hz",
    ),
    # Livox Mid-360 (user manual v1.0, Specifications): 360 x -7..+52 deg non-repetitive, 200,000 points/s,
    # 70 m at 80 % reflectivity, 0.1 m blind zone, 2 cm at 10 m. Image: 0.5 deg pixels.
    "mid360": SensorPreset(
        name="mid360", rows=118, cols=720, fov_up_deg=52.0, fov_down_deg=-7.0, max_range_m=70.0, min_range_m=0.1,
        scan_pattern="non-repetitive", points_per_s=200_000, azimuth_samples=720, mount_height_m=0.6,
        range_noise_m=0.02, platform="small", description="Livox Mid-360, 360 x 59 deg non-repetitive, 10 Hz",
    ),
    "overlapnet": SensorPreset(
        name="overlapnet", rows=64, cols=900, fov_up_deg=3.0, fov_down_deg=-25.0,
        max_range_m=50.0, beam_elevations_deg=_hdl64_elevations(),
        azimuth_samples=2083, mount_height_m=1.73, beam_z_offsets_m=_HDL64_Z_OFFSETS,
        description="PRBonn/OverlapNet's range-image convention for KITTI HDL-64E",
    ),
}
