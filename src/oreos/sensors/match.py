"""Which preset a detected scan is: the presets ranked against a detection, the one that fits, its sensor file.

:func:`rank_presets` scores every preset of :mod:`oreos.sensors` against a
:class:`~oreos.sensors.detect.DetectedSensor` (ring count, then how far its
beams lie from the detected ones; presets and scans without rings by their
fields of view), :func:`fitting_preset` takes the best one that the scan also
fits as ``--sensor`` (:mod:`oreos.sensors.fit`, the decision ``project`` and
the localizer make too), and :func:`detected_sensor` turns a detection into a
sensor for a YAML file (:func:`oreos.sensors.file.write_sensor_file`).
Re-exported by :mod:`oreos.sensors.detect`, where they were first defined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from oreos.sensors.detected import DetectedSensor
from oreos.sensors.fit import FOV_MARGIN_DEG
from oreos.sensors.presets import SENSORS, SensorPreset

FOV_TOLERANCE_DEG = 3.0
"""A preset without rings fits a scan whose azimuth edges lie within this of its own."""


@dataclass(frozen=True)
class PresetFit:
    """How well one preset explains a detection."""

    name: str
    beams: int
    ring_difference: int
    """Preset beams minus detected rings."""
    elevation_error_deg: float
    """Mean distance of each detected ring to the preset's nearest beam and of each beam to the nearest ring."""
    azimuth_ratio: float
    """Detected azimuth samples over the preset's (1: the same resolution)."""
    ring_error_deg: float = 0.0
    """Mean distance of each detected ring to the preset's nearest beam (one way)."""
    unseen_beams: int = 0
    """Preset beams above the top ring or below the bottom ring (beams that saw only sky, say)."""
    field_match: bool | None = None
    """A preset without rings (or a scan without): whether the fields of view match (None: rings decide)."""

    @property
    def fits(self) -> bool:
        """Same ring count and beams within half a degree on average; or every ring on a beam (within
        0.25 deg) and the beams without a ring all beyond the rings' span (no return in this scan).
        Without rings (preset or scan): the fields of view match (:data:`FOV_TOLERANCE_DEG`)."""
        if self.field_match is not None:
            return self.field_match
        if self.ring_difference == 0:
            return self.elevation_error_deg < 0.5
        return 0 < self.ring_difference == self.unseen_beams and self.ring_error_deg < 0.25


def _field_error(det: DetectedSensor, p: SensorPreset) -> tuple[float, bool]:
    """How far the scan's field of view lies from a preset without rings: the mean distance of the azimuth
    edges (a limited one; a full-circle preset needs a scan all round), and whether the scan's elevations lie
    within the preset's (with the margin of :mod:`oreos.sensors.fit`)."""
    if p.full_circle:
        az_err = 0.0 if det.full_circle else 180.0
    else:
        az_err = 0.5 * (abs(det.azimuth_min_deg - p.azimuth_min_deg) + abs(det.azimuth_max_deg - p.azimuth_max_deg))
    inside = det.elevation_max_deg <= p.fov_up_deg + FOV_MARGIN_DEG and det.elevation_min_deg >= p.fov_down_deg - \
        FOV_MARGIN_DEG
    return az_err, inside


def rank_presets(det: DetectedSensor) -> list[PresetFit]:
    """Every preset scored against ``det``, the best first (ring count, then elevation error; ties keep
    the presets' order, so a sensor comes before a convention that copies its beams). Presets without rings
    and scans without rings are scored by their fields of view (:func:`_field_error`): they fit each other
    only when the azimuth edges lie within :data:`FOV_TOLERANCE_DEG`."""
    mine = np.asarray(det.ring_elevations_deg)
    fits = []
    for name, p in SENSORS.items():
        if not p.has_rings or not det.has_rings:
            err, inside = _field_error(det, p)
            match = not p.has_rings and not det.has_rings and inside and err <= FOV_TOLERANCE_DEG
            beams = p.n_beams if p.has_rings else 0
            fits.append(PresetFit(name, beams, beams - det.rings, round(err, 3), 1.0, field_match=match))
            continue
        beams = p.beam_elevations().astype(np.float64)
        ring_err = float(np.abs(mine[:, None] - beams[None]).min(axis=1).mean())
        err = 0.5 * (ring_err + np.abs(beams[:, None] - mine[None]).min(axis=1).mean())
        unseen = int(((beams > mine.max() + 0.3) | (beams < mine.min() - 0.3)).sum())
        samples = p.azimuth_samples or p.cols
        fits.append(PresetFit(name, len(beams), len(beams) - det.rings, round(float(err), 3),
                              round(det.azimuth_samples / samples, 3), round(ring_err, 3), unseen))
    return sorted(fits, key=lambda f: (not f.fits, f.ring_difference != 0, round(f.elevation_error_deg, 2)))


def best_preset(det: DetectedSensor) -> PresetFit | None:
    """The preset that fits ``det`` (see :attr:`PresetFit.fits`), if any."""
    best = rank_presets(det)[0]
    return best if best.fits else None


def fitting_preset(points: np.ndarray, det: DetectedSensor) -> PresetFit | None:
    """The best preset that fits ``det`` *and* that ``points`` fit as ``--sensor`` (:func:`oreos.sensors.fit.
    does_not_fit`, the decision of ``project`` and of the localizer): what ``sensor detect`` says fits."""
    from oreos.sensors.fit import does_not_fit

    return next((f for f in rank_presets(det) if f.fits and not does_not_fit(points, SENSORS[f.name])[1]), None)


def detected_sensor(det: DetectedSensor, name: str, *, cols: int | None = None, source: str = "",
                    fit: PresetFit | None | bool = True) -> SensorPreset:
    """A sensor with the detected rings (one image row each), for a YAML sensor file.

    ``cols`` defaults to the fitting preset's image columns, else the detected azimuth samples. The
    maximum range is the scan's farthest return rounded up to 10 m; a beams' origin off the scan frame's
    is kept as every beam's ``beam_z_offsets_m``. ``fit``: the preset that fits (default: :func:`best_preset`;
    ``sensor detect`` passes :func:`fitting_preset`'s). A scan without rings gives the fitting preset's
    field and pattern, or (none fits) its own field of view in 0.5 deg pixels.
    """
    from dataclasses import replace

    from oreos.sensors.presets import rows_centred_fov

    fit = best_preset(det) if fit is True else fit or None
    where = f" of {source}" if source else ""
    if not det.has_rings:
        return _field_sensor(det, name, cols, fit, where)
    width = cols or (SENSORS[fit.name].cols if fit is not None else det.azimuth_samples)
    beams = _strictly_decreasing(det.ring_elevations_deg)
    like = f", like preset {fit.name}" if fit is not None else ""
    if fit is not None and fit.unseen_beams:  # the preset's beams, those this scan's returns did not show included
        beams = tuple(float(b) for b in SENSORS[fit.name].beam_elevations())
        like += f" ({fit.unseen_beams} of its beams had no return in the scan)"
    up, down = rows_centred_fov(beams, len(beams))
    sensor = SensorPreset(
        name=name, rows=len(beams), cols=int(width), fov_up_deg=up, fov_down_deg=down,
        max_range_m=float(10 * math.ceil(det.max_range_m / 10.0)), min_range_m=0.0, beam_elevations_deg=beams,
        azimuth_samples=det.azimuth_samples,
        description=f"detected by oreos sensor detect from one scan{where}{like}"[:200],
        platform="car" if fit is None else SENSORS[fit.name].platform,
        mount_height_m=SENSORS[fit.name].mount_height_m if fit is not None else 1.73,
        beam_z_offsets_m=(float(det.origin_height_m),) * len(beams) if det.origin_height_m else (),
    )
    return sensor if det.full_circle else replace(sensor, azimuth_min_deg=det.azimuth_min_deg,
                                                  azimuth_max_deg=det.azimuth_max_deg)


def _field_sensor(det: DetectedSensor, name: str, cols: int | None, fit: PresetFit | None, where: str) -> SensorPreset:
    """The sensor file of a scan without rings: the fitting preset's definition, or its own field of view."""
    from dataclasses import replace

    if fit is not None:
        p = SENSORS[fit.name]
        return replace(p, name=name, cols=int(cols or p.cols),
                       description=f"detected by oreos sensor detect from one scan{where}, like preset {p.name}"[:200])
    up, down = det.elevation_max_deg + 0.5, det.elevation_min_deg - 0.5
    span = 360.0 if det.full_circle else det.azimuth_max_deg - det.azimuth_min_deg
    return SensorPreset(
        name=name, rows=max(8, int(round((up - down) / 0.5))), cols=int(cols or max(8, round(span / 0.5))),
        fov_up_deg=round(up, 2), fov_down_deg=round(down, 2), max_range_m=float(10 * math.ceil(det.max_range_m / 10.0)),
        min_range_m=0.0, azimuth_min_deg=-180.0 if det.full_circle else det.azimuth_min_deg,
        azimuth_max_deg=180.0 if det.full_circle else det.azimuth_max_deg, scan_pattern="non-repetitive",
        points_per_s=max(1000, 10 * det.points), azimuth_samples=max(8, round(360.0 / 0.5)),
        description=f"detected by oreos sensor detect from one scan{where} (no rings; points_per_s assumes 10 Hz)"[:200],
        platform="small")


def _strictly_decreasing(values: tuple[float, ...]) -> tuple[float, ...]:
    """Top first, each at least 0.001 deg below the one above (a sensor file refuses equal beams)."""
    out: list[float] = []
    for v in sorted(values, reverse=True):
        out.append(round(min(v, out[-1] - 0.001), 3) if out else v)
    return tuple(out)
