"""What a real street does to a scan, as pure functions of the points.

Each function takes an ``(N, >=3)`` float32 scan in its sensor frame (z up) and
a numpy random generator, and returns a new array (the input is never
modified). They are the damaged conditions of the benchmark
(:mod:`oreos.evaluation.benchmark`):

* :func:`drop_points` — a share of the points lost at random (rain, dark or
  specular surfaces, packet loss);
* :func:`occlude_sector` — a contiguous azimuth sector blocked (a truck or a
  wall right beside the sensor);
* :func:`remove_rings` — every other laser ring missing (a sensor of half the
  beams, or a failing laser block);
* :func:`range_noise` — Gaussian noise along each ray;
* :func:`crop_range` — nothing beyond a radius (fog, a shorter-range sensor).

:data:`CONDITIONS` names them as the benchmark reports them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from oreos.errors import ConfigError

Damage = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def drop_points(points: np.ndarray, rng: np.random.Generator, share: float = 0.3) -> np.ndarray:
    """Keep each point with probability ``1 - share``."""
    if not 0.0 <= share < 1.0:
        raise ConfigError(f"drop share must be in [0, 1), got {share}")
    keep = rng.random(len(points)) >= share
    return points[keep].copy()


def azimuth_deg(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise azimuth from +x of each point, in [0, 360)."""
    return np.mod(np.degrees(np.arctan2(points[:, 1], points[:, 0])), 360.0)


def occlude_sector(points: np.ndarray, rng: np.random.Generator, width_deg: float = 90.0) -> np.ndarray:
    """Remove every point in one azimuth sector of ``width_deg`` starting at a random azimuth."""
    if not 0.0 < width_deg < 360.0:
        raise ConfigError(f"sector width must be in (0, 360) deg, got {width_deg}")
    start = rng.uniform(0.0, 360.0)
    inside = np.mod(azimuth_deg(points) - start, 360.0) < width_deg
    return points[~inside].copy()


def ring_of(points: np.ndarray, beam_elevations_deg: np.ndarray) -> np.ndarray:
    """Index of the beam (laser ring) whose elevation is nearest each point's elevation."""
    r_xy = np.hypot(points[:, 0], points[:, 1])
    elev = np.degrees(np.arctan2(points[:, 2], np.maximum(r_xy, 1e-9)))
    beams = np.asarray(beam_elevations_deg, dtype=np.float64)
    order = np.argsort(beams)
    pos = np.clip(np.searchsorted(beams[order], elev), 1, len(beams) - 1)
    lo, hi = beams[order][pos - 1], beams[order][pos]
    nearest = np.where(elev - lo < hi - elev, pos - 1, pos)
    return order[nearest]


def remove_rings(points: np.ndarray, rng: np.random.Generator, beam_elevations_deg: np.ndarray | None = None,
                 keep_every: int = 2) -> np.ndarray:
    """Keep only every ``keep_every``-th laser ring (by beam elevation; the offset is random)."""
    if beam_elevations_deg is None:
        from oreos.sensors.lookup import get_sensor

        beam_elevations_deg = get_sensor("hdl64").beam_elevations()
    if keep_every < 2:
        raise ConfigError(f"keep_every must be >= 2, got {keep_every}")
    ring = ring_of(points, beam_elevations_deg)
    offset = int(rng.integers(keep_every))
    return points[(ring % keep_every) == offset].copy()


def range_noise(points: np.ndarray, rng: np.random.Generator, sigma_m: float = 0.03) -> np.ndarray:
    """Move each point along its ray by Gaussian noise of ``sigma_m``."""
    out = points.copy()
    r = np.linalg.norm(points[:, :3], axis=1)
    scale = 1.0 + rng.normal(0.0, sigma_m, len(points)) / np.maximum(r, 1e-6)
    out[:, :3] = points[:, :3] * scale[:, None].astype(points.dtype)
    return out


def crop_range(points: np.ndarray, rng: np.random.Generator, max_range_m: float = 30.0) -> np.ndarray:
    """Remove every point farther than ``max_range_m`` from the sensor (``rng`` unused)."""
    del rng
    r = np.linalg.norm(points[:, :3], axis=1)
    return points[r <= max_range_m].copy()


@dataclass(frozen=True)
class Condition:
    """A named damage applied to every query of a benchmark world."""

    name: str
    description: str
    apply: Damage


def _identity(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    del rng
    return points


CONDITIONS: dict[str, Condition] = {c.name: c for c in (
    Condition("clean", "the scan as simulated", _identity),
    Condition("drop30", "30 % of the points dropped at random", lambda p, g: drop_points(p, g, 0.3)),
    Condition("sector90", "a 90 deg azimuth sector occluded", lambda p, g: occlude_sector(p, g, 90.0)),
    Condition("rings_half", "every other laser ring removed", lambda p, g: remove_rings(p, g)),
    Condition("noise3cm", "3 cm Gaussian range noise", lambda p, g: range_noise(p, g, 0.03)),
    Condition("crop30", "nothing beyond 30 m", lambda p, g: crop_range(p, g, 30.0)),
)}
"""The benchmark's conditions, in report order. Every condition is applied at a random heading."""


def get_conditions(names: list[str] | tuple[str, ...] | None) -> list[Condition]:
    """The named conditions (all when ``names`` is None), refusing unknown names."""
    if names is None:
        return list(CONDITIONS.values())
    unknown = [n for n in names if n not in CONDITIONS]
    if unknown:
        raise ConfigError(f"unknown condition(s) {unknown}; choose from {', '.join(CONDITIONS)}")
    return [CONDITIONS[n] for n in names]


def for_beams(conditions: list[Condition], beam_elevations_deg: np.ndarray) -> list[Condition]:
    """``conditions`` with ``rings_half`` removing every other ring of these beams (a world's own sensor; the
    default is the HDL-64E's). For a non-repetitive sensor the "rings" are the rows of its own image."""
    beams = np.asarray(beam_elevations_deg, dtype=np.float64)
    return [Condition(c.name, c.description, lambda p, g, _b=beams: remove_rings(p, g, _b))
            if c.name == "rings_half" else c for c in conditions]
