"""What one scan tells of its LiDAR: :class:`DetectedSensor`, made by :func:`oreos.sensors.detect.detect_sensor`
and read by the preset ranking (:mod:`oreos.sensors.match`); re-exported by :mod:`oreos.sensors.detect`."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DetectedSensor:
    """What one scan tells of its LiDAR (angles in degrees, top ring first; no rings: ``rings`` 0)."""

    rings: int
    ring_elevations_deg: tuple[float, ...]
    ring_points: tuple[int, ...]
    """Points seen by each ring (top first)."""
    azimuth_step_deg: float
    azimuth_samples: int
    """Azimuth samples a turn (``360 / azimuth_step_deg``): the natural image columns."""
    max_range_m: float
    min_range_m: float
    origin_height_m: float
    """Height of the beams' origin above the scan frame's origin (0 for a scan in the sensor's frame)."""
    ring_source: str
    """How rings were told apart: ``laser ids``, ``point ordering`` or ``elevation histogram`` (``none``: no rings)."""
    points: int
    azimuth_min_deg: float = -180.0
    azimuth_max_deg: float = 180.0
    """The azimuths the returns span (counter-clockwise from +x; -180..180 when they go all around)."""
    elevation_max_deg: float = 90.0
    elevation_min_deg: float = -90.0
    """The elevations the returns span (0.5 and 99.5 percentiles; the points of a rosette's petal tips aside)."""

    @property
    def has_rings(self) -> bool:
        return self.rings > 0

    @property
    def full_circle(self) -> bool:
        return self.azimuth_max_deg - self.azimuth_min_deg >= 360.0

    @property
    def fov_up_deg(self) -> float:
        return self.ring_elevations_deg[0] if self.rings else self.elevation_max_deg

    @property
    def fov_down_deg(self) -> float:
        return self.ring_elevations_deg[-1] if self.rings else self.elevation_min_deg

    def summary(self) -> str:
        """One line for people."""
        h = self.origin_height_m
        origin = (f", the beams' origin {abs(h):.2f} m {'above' if h > 0 else 'below'} the scan frame's origin"
                  if h else "")
        ranges = f"ranges {self.min_range_m:.1f}..{self.max_range_m:.1f} m{origin}"
        if not self.rings:
            return (f"no rings (a non-repetitive scan pattern), a field of view of {self.azimuth_min_deg:+.1f}.."
                    f"{self.azimuth_max_deg:+.1f} deg in azimuth and {self.fov_up_deg:+.1f}..{self.fov_down_deg:+.1f} "
                    f"deg in elevation, {ranges}")
        return (f"{self.rings} rings {self.fov_up_deg:+.2f}..{self.fov_down_deg:+.2f} deg (from the {self.ring_source}), "
                f"{self.azimuth_samples} azimuth samples a turn ({self.azimuth_step_deg:.3f} deg), {ranges}")
