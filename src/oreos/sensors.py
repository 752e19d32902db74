"""Named LiDAR sensor presets.

A preset fixes the range image a scan is projected to (rows, columns, vertical
field of view, maximum range) and, for the simulator, the real beam pattern of
the sensor (beam elevations, azimuth samples per revolution, mount height).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from oreos.errors import SensorError


@dataclass(frozen=True)
class SensorPreset:
    """A LiDAR and the range image it is projected to.

    Image rows are spread uniformly over ``[fov_down_deg, fov_up_deg]``; row 0
    is the top (``fov_up_deg``). See :mod:`oreos.projection` for the column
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
    range_noise_m: float = 0.02
    description: str = ""

    @property
    def fov_deg(self) -> float:
        return abs(self.fov_up_deg) + abs(self.fov_down_deg)

    @property
    def deg_per_col(self) -> float:
        return 360.0 / self.cols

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


def _uniform(top: float, bottom: float, n: int) -> tuple[float, ...]:
    return tuple(float(x) for x in np.linspace(top, bottom, n))


SENSORS: dict[str, SensorPreset] = {
    "hdl64": SensorPreset(
        name="hdl64", rows=64, cols=900, fov_up_deg=2.0, fov_down_deg=-24.8,
        max_range_m=80.0, beam_elevations_deg=_hdl64_elevations(),
        azimuth_samples=2083, mount_height_m=1.73, range_noise_m=0.02,
        description="Velodyne HDL-64E S2 (KITTI), 10 Hz",
    ),
    "hdl32": SensorPreset(
        name="hdl32", rows=32, cols=900, fov_up_deg=10.67, fov_down_deg=-30.67,
        max_range_m=70.0, beam_elevations_deg=_uniform(10.67, -30.67, 32),
        azimuth_samples=1084, mount_height_m=1.2, range_noise_m=0.02,
        description="Velodyne HDL-32E (NCLT Segway), 10 Hz",
    ),
    "vlp16": SensorPreset(
        name="vlp16", rows=16, cols=900, fov_up_deg=15.0, fov_down_deg=-15.0,
        max_range_m=100.0, beam_elevations_deg=_uniform(15.0, -15.0, 16),
        azimuth_samples=1800, mount_height_m=1.0, range_noise_m=0.03,
        description="Velodyne VLP-16 Puck, 10 Hz",
    ),
    "os1-64": SensorPreset(
        name="os1-64", rows=64, cols=1024, fov_up_deg=16.6, fov_down_deg=-16.6,
        max_range_m=120.0, beam_elevations_deg=_uniform(16.6, -16.6, 64),
        azimuth_samples=1024, mount_height_m=1.8, range_noise_m=0.03,
        description="Ouster OS1-64, 1024 x 10 Hz",
    ),
    "overlapnet": SensorPreset(
        name="overlapnet", rows=64, cols=900, fov_up_deg=3.0, fov_down_deg=-25.0,
        max_range_m=50.0, beam_elevations_deg=_hdl64_elevations(),
        azimuth_samples=2083, mount_height_m=1.73,
        description="PRBonn/OverlapNet's range-image convention for KITTI HDL-64E",
    ),
}


def get_sensor(name: str | SensorPreset) -> SensorPreset:
    """Return the preset called ``name`` (a preset passes through)."""
    if isinstance(name, SensorPreset):
        return name
    try:
        return SENSORS[name]
    except KeyError:
        raise SensorError(
            f"unknown sensor {name!r}; choose one of: {', '.join(SENSORS)}"
        ) from None
