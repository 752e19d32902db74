"""What a sensor's rig blocks, measured on its real scans (the ``rig`` realism effect's ranges).

A part of the field of view that never returns a point in any real frame, while
the rest of the same laser does in most frames, is blocked by the vehicle or
the mount (a radar beside the LiDAR, the roof and bonnet ahead of it, a camera
bar, an antenna). :func:`blocked_field` turns that into the
``(azimuth_from, azimuth_to, elevation_from, elevation_to)`` ranges of
:attr:`oreos.sensors.SensorPreset.blocked_fov_deg`; ``scripts/measure_rig.py``
prints them for the real frames of ``../shared/data``, and the presets carry
exactly what it prints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from oreos.sensors.presets import SensorPreset

Rect = tuple[float, float, float, float]


def beam_of(points: np.ndarray, preset: SensorPreset) -> tuple[np.ndarray, np.ndarray]:
    """Each point's laser (nearest beam elevation, seen from that laser's origin) and azimuth [deg, -180..180)."""
    elev = preset.beam_elevations().astype(np.float64)
    zoff = np.asarray(preset.beam_z_offsets_m or (0.0,) * len(elev), np.float64)
    p = np.asarray(points, np.float64)
    rxy = np.hypot(p[:, 0], p[:, 1])
    best = np.zeros(len(p), np.int64)
    err = np.full(len(p), np.inf)
    for k, (e, z0) in enumerate(zip(elev, zoff)):
        d = np.abs(np.degrees(np.arctan2(p[:, 2] - z0, rxy)) - e)
        better = d < err
        best[better], err[better] = k, d[better]
    az = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    return best, az


def coverage(scans: Sequence[np.ndarray], preset: SensorPreset, az_step_deg: float = 1.0) -> np.ndarray:
    """``(beams, 360 / az_step_deg)``: the share of ``scans`` with a return in each laser x azimuth bin."""
    n_bins = int(round(360.0 / az_step_deg))
    acc = np.zeros((preset.n_beams, n_bins))
    for s in scans:
        pts = np.asarray(s, np.float64)[:, :3]
        pts = pts[np.isfinite(pts).all(1) & (np.linalg.norm(pts, axis=1) > 0.1)]
        beam, az = beam_of(pts, preset)
        col = np.floor((az + 180.0) / az_step_deg).astype(np.int64) % n_bins
        hit = np.zeros_like(acc, bool)
        hit[beam, col] = True
        acc += hit
    return acc / max(len(scans), 1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs ``[start, end)`` of True in a circular 1-D mask, each at most once, not crossing the end."""
    n = len(mask)
    if mask.all():
        return [(0, n)]
    out, i = [], 0
    while i < n:
        if mask[i]:
            j = i
            while j < n and mask[j]:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def blocked_field(scans: Sequence[np.ndarray], preset: SensorPreset, *, az_step_deg: float = 1.0,
                  min_width_deg: float = 3.0, row_seen: float = 0.5, merge_deg: float = 2.0) -> tuple[Rect, ...]:
    """The ranges of the field of view that no scan returns in, where the laser sees most other azimuths.

    A laser takes part when its median azimuth bin has a return in at least ``row_seen`` of the scans
    (an upward laser that sees mostly sky says nothing about its rig). Its bins with no return in any
    scan form runs; runs narrower than ``min_width_deg`` are dropped (a dark car seen once). Runs of
    lasers next to each other whose ends lie within ``merge_deg`` are one range (their union), from the
    elevation half-way to the laser above to half-way to the laser below (the outermost lasers: to
    +-90 deg). Azimuths are rounded outwards to whole bins.
    """
    cov = coverage(scans, preset, az_step_deg)
    elev = preset.beam_elevations().astype(np.float64)
    order = np.argsort(-elev)  # top laser first
    e_sorted = elev[order]
    mids = (e_sorted[:-1] + e_sorted[1:]) / 2
    upper = np.concatenate([[90.0], mids])
    lower = np.concatenate([mids, [-90.0]])
    min_bins = int(np.ceil(min_width_deg / az_step_deg - 1e-9))
    open_rects: list[list[float]] = []  # [a0, a1, e_lo, e_hi, last_row]
    done: list[list[float]] = []
    for pos, k in enumerate(order):
        runs = []
        if np.median(cov[k]) >= row_seen:
            runs = [(a, b) for a, b in _runs(cov[k] == 0) if b - a >= min_bins]
        still = []
        for a, b in runs:
            a0, a1 = -180.0 + a * az_step_deg, -180.0 + b * az_step_deg
            for r in open_rects:
                if r[4] == pos - 1 and abs(r[0] - a0) <= merge_deg and abs(r[1] - a1) <= merge_deg:
                    r[0], r[1], r[2], r[4] = min(r[0], a0), max(r[1], a1), float(lower[pos]), pos
                    still.append(r)
                    break
            else:
                still.append([a0, a1, float(lower[pos]), float(upper[pos]), pos])
        done += [r for r in open_rects if all(r is not s for s in still)]
        open_rects = still
    done += open_rects
    rects = [(round(r[0], 3), round(r[1], 3), round(r[2], 3), round(r[3], 3)) for r in done]
    return tuple(sorted(rects, key=lambda r: (-r[3], r[0])))


def blocked_share(preset: SensorPreset, rects: Sequence[Rect], az_step_deg: float = 1.0) -> float:
    """The share of laser x azimuth bins inside ``rects`` (bin centres)."""
    elev = preset.beam_elevations().astype(np.float64)
    az = -180.0 + (np.arange(int(round(360.0 / az_step_deg))) + 0.5) * az_step_deg
    E, A = np.meshgrid(elev, az, indexing="ij")
    hit = np.zeros(E.shape, bool)
    for a0, a1, e0, e1 in rects:
        hit |= (A >= a0) & (A <= a1) & (E >= e0) & (E <= e1)
    return float(hit.mean())
