"""The scan patterns of LiDARs without rings: where their rays point during one frame.

A spinning LiDAR fires the same grid of beams and azimuths every turn
(:meth:`oreos.sim.beams.LidarParams.directions`). The Livox sensors do not
repeat: their rays trace a pattern that goes on drawing new lines, so a scan
covers more of the field of view the longer it accumulates, and no two scans
see the same directions. :func:`pattern_rays` gives the ``points_per_frame``
ray directions of the frame that starts at time ``t0_s`` on that pattern
(one ray a return, ``1 / points_per_s`` apart):

- ``rosette`` (Livox Avia): two wedge prisms turning at unequal speeds, the
  sum of two circles (``u = (e^{i w1 t} + e^{-i w2 t}) / 2``, the rose petals
  of the Avia's manual) traced by six emitters a sixth of a turn apart, scaled
  to the field of view (70.4 x 77.2 deg): the petals turn a little each pass,
  so the frame's petals never fall on the last frame's;
- ``non-repetitive`` (Livox Mid-360): a 2-D low-discrepancy sequence (Roberts'
  R2, the plastic number) over azimuth and elevation, continued across frames:
  every return lands between the earlier ones, and a longer frame fills the
  360 x 59 deg field evenly.

These are models of the patterns' kind (never repeating, filling the field of
view over time, denser where the petals cross for the rosette), not the
vendors' exact prism speeds; the return model (dropout, noise, intensity) is
the one of :mod:`oreos.sim.lidar`.
"""

from __future__ import annotations

import math

import numpy as np

ROSETTE_EMITTERS = 6
"""Lasers of the rosette, their patterns a sixth of a turn apart (FAST-LIO's Avia setting: ``scan_line: 6``)."""
ROSETTE_HZ: tuple[float, float] = (117.0, 117.0 * (1.0 + math.sqrt(5.0)) / 2.0)
"""Turns a second of the two prisms: an irrational ratio (golden), so the petals never close on themselves."""
_R2 = 1.324717957244746  # the plastic number: x^3 = x + 1


def pattern_rays(pattern: str, n: int, points_per_s: float, fov_deg: tuple[float, float, float, float],
                 t0_s: float) -> np.ndarray:
    """Unit ray directions ``(n, 3)`` float32 (sensor frame, z up) of the ``n`` returns from ``t0_s`` on.

    ``fov_deg``: ``(azimuth_min, azimuth_max, elevation_min, elevation_max)`` in degrees.
    """
    az_min, az_max, el_min, el_max = (math.radians(a) for a in fov_deg)
    k = np.arange(n, dtype=np.float64)
    if pattern == "rosette":
        t = t0_s + k / float(points_per_s)
        emitter = (np.arange(n) % ROSETTE_EMITTERS) * (2.0 * math.pi / ROSETTE_EMITTERS)
        w1, w2 = (2.0 * math.pi * f for f in ROSETTE_HZ)
        ux = 0.5 * (np.cos(w1 * t + emitter) + np.cos(-w2 * t))
        uy = 0.5 * (np.sin(w1 * t + emitter) + np.sin(-w2 * t))
        az = 0.5 * (az_max + az_min) + 0.5 * (az_max - az_min) * ux
        el = 0.5 * (el_max + el_min) + 0.5 * (el_max - el_min) * uy
    elif pattern == "non-repetitive":
        index = np.round(t0_s * float(points_per_s)) + k  # the sequence goes on from frame to frame
        a1, a2 = 1.0 / _R2, 1.0 / (_R2 * _R2)
        x = np.mod(0.5 + index * a1, 1.0)
        y = np.mod(0.5 + index * a2, 1.0)
        az = az_min + (az_max - az_min) * x
        # even over the sphere's band: uniform in sin(elevation)
        el = np.arcsin(math.sin(el_min) + (math.sin(el_max) - math.sin(el_min)) * y)
    else:
        raise ValueError(f"no pattern {pattern!r}")
    ce = np.cos(el)
    return np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], -1).astype(np.float32)
