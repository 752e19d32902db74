"""Damage augmentation of cached range images: what a real street does to a scan, in image space.

The trainer's inputs are cached uint16 range images (:mod:`oreos.training.cache`),
so the damage of :mod:`oreos.evaluation.damage` (which acts on points) is
applied here to the image a damaged scan would project to:

* ``drop``: each pixel emptied with probability 0.3 (points lost at random);
* ``sector``: a contiguous quarter of the columns emptied (a 90 deg occlusion);
* ``rings``: the rows of every other laser beam emptied (the beams' rows come
  from projecting each beam's elevation with the image's projection; the beams are
  those of the scan's own LiDAR, which the model may see through another projection:
  :func:`beam_rows`, the ``beam_rows`` argument of :meth:`DamageAugment.__call__`);
* ``noise``: Gaussian range noise of 3 cm on every return;
* ``crop``: every return beyond 30 m emptied.

Only anchors (the queries) are damaged, with probability ``prob``: the map a
query is matched against holds clean scans, as in the benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.errors import ConfigError
from oreos.sensors.presets import SensorPreset

KINDS: tuple[str, ...] = ("drop", "sector", "rings", "noise", "crop")


def beam_rows(sensor: SensorPreset, image: SensorPreset | None = None) -> np.ndarray:
    """Image row of each beam of ``sensor`` (top beam first) in ``image``'s projection (default: the sensor's
    own); -1 for a beam outside that image's vertical field. A non-repetitive sensor's "beams" are the rows of
    its own image, as the benchmark's ``rings_half`` has them (:func:`oreos.evaluation.damage.for_beams`)."""
    from oreos.sensors.projection import _pixel_coordinates

    image = image or sensor
    elev = np.radians(sensor.beam_elevations().astype(np.float64))
    r = 10.0
    az = np.radians(0.5 * (image.azimuth_min_deg + image.azimuth_max_deg))  # inside a limited image's columns
    pts = np.stack([r * np.cos(elev) * np.cos(az), r * np.cos(elev) * np.sin(az), r * np.sin(elev)],
                   axis=1).astype(np.float32)
    flat, _rng, keep = _pixel_coordinates(pts, image)
    rows = np.full(len(elev), -1, np.int64)
    rows[np.flatnonzero(keep)] = flat // image.cols
    return rows


@dataclass(frozen=True)
class DamageAugment:
    """Image-space damage of anchors; see the module docstring."""

    prob: float
    max_range_m: float
    beam_rows: np.ndarray
    kinds: tuple[str, ...] = KINDS
    drop_share: float = 0.3
    sector_share: float = 0.25
    noise_m: float = 0.03
    crop_m: float = 30.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.prob <= 1.0:
            raise ConfigError(f"damage probability must be in [0, 1], got {self.prob}")
        unknown = set(self.kinds) - set(KINDS)
        if unknown or not self.kinds:
            raise ConfigError(f"unknown damage kind(s) {sorted(unknown)}; choose from {', '.join(KINDS)}")

    @classmethod
    def for_sensor(cls, sensor: SensorPreset, prob: float, kinds: tuple[str, ...] = KINDS) -> DamageAugment:
        return cls(prob=prob, max_range_m=sensor.max_range_m, beam_rows=beam_rows(sensor), kinds=tuple(kinds))

    def apply_one(self, image_u16: np.ndarray, kind: str, rng: np.random.Generator,
                  beam_rows: np.ndarray | None = None) -> np.ndarray:
        """One ``(rows, cols)`` uint16 image with damage ``kind`` (a new array); ``beam_rows``: the image rows of
        its own LiDAR's beams (default :attr:`beam_rows`)."""
        img = image_u16.copy()
        rows, cols = img.shape
        if kind == "drop":
            img[rng.random(img.shape) < self.drop_share] = 0
        elif kind == "sector":
            width = int(round(self.sector_share * cols))
            start = int(rng.integers(cols))
            img[:, (start + np.arange(width)) % cols] = 0
        elif kind == "rings":
            rows_of = self.beam_rows if beam_rows is None else np.asarray(beam_rows)
            offset = int(rng.integers(2))
            beams = np.arange(len(rows_of))
            kept = set(rows_of[(beams % 2) == offset].tolist())
            removed = [r for r in set(rows_of[(beams % 2) != offset].tolist()) if r >= 0 and r not in kept]
            img[removed, :] = 0
        elif kind == "noise":
            scale = 65535.0 / self.max_range_m
            hit = img > 0
            noisy = img[hit].astype(np.float64) + rng.normal(0.0, self.noise_m * scale, int(hit.sum()))
            img[hit] = np.clip(np.round(noisy), 1, 65535).astype(np.uint16)
        elif kind == "crop":
            img[img > np.uint16(round(self.crop_m / self.max_range_m * 65535.0))] = 0
        else:  # pragma: no cover - guarded by __post_init__
            raise ConfigError(f"unknown damage kind {kind!r}")
        return img

    def __call__(self, images_u16: np.ndarray, rng: np.random.Generator,
                 beam_rows: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Damage each image with probability ``prob`` (one kind drawn uniformly); returns images and kinds.

        ``kinds[i]`` is the index into :attr:`kinds` of image ``i``'s damage, -1 when it is clean.
        ``beam_rows[i]``: image ``i``'s own LiDAR's beam rows (scans of several LiDARs; default :attr:`beam_rows`).
        """
        out = np.array(images_u16, copy=True)
        chosen = np.full(len(out), -1, np.int64)
        for i in range(len(out)):
            if rng.random() < self.prob:
                chosen[i] = int(rng.integers(len(self.kinds)))
                out[i] = self.apply_one(out[i], self.kinds[chosen[i]], rng,
                                        None if beam_rows is None else beam_rows[i])
        return out, chosen
