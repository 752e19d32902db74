"""Whether ICP's best alignment is a localization: the localizer's verdict, as pure functions.

:func:`judge_alignment` checks the best alignment alone (fitness, how far ICP moved, a finite pose, the
slide test of :func:`oreos.registration.slide_ratio`). :func:`strongest_rival` and :func:`ambiguity_reason`
compare it with the other alignments of the same query: one at a pose far from it that fits nearly as
well means the scan matches two places (a street of repeated houses, a scan that sees too little to tell
them apart), and the localizer refuses rather than pick one.

The thresholds come from the caller's config (:class:`oreos.localization.config.LocalizerConfig`, which documents and
measures them); this module imports nothing of the layers above it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class AlignmentLimits(Protocol):
    """What :func:`judge_alignment` reads of the localizer's config."""

    min_fitness: float
    max_correction_m: float
    max_slide_ratio: float
    slide_m: float


@dataclass(frozen=True)
class Alignment:
    """One ICP try of a query, in the map's world frame."""

    place: int
    """Index of the map place it was aligned to."""
    fitness: float
    T_world: np.ndarray
    """(4, 4) pose of the query in the world it gives."""

    def distance_m(self, other: Alignment) -> float:
        """Horizontal distance between the two poses (NaN when either is not finite)."""
        return float(np.hypot(*(self.T_world[:2, 3] - other.T_world[:2, 3])))


def judge_alignment(fitness: float, correction_m: float, T_world: np.ndarray, place: int, tries: int,
                    config: AlignmentLimits, slide: float | None = None) -> str:
    """Why ICP's best alignment is not a localization (``""``: it is one). ``slide``: its
    :func:`~oreos.registration.slide_ratio` (None: not measured)."""
    if not fitness >= config.min_fitness:  # also NaN
        return (f"no candidate verified: best ICP fitness {fitness:.2f} < {config.min_fitness:.2f} "
                f"(place {place}, {tries} tries)")
    if correction_m > config.max_correction_m:
        return f"ICP moved {correction_m:.1f} m from place {place}, more than {config.max_correction_m:g} m"
    if not np.isfinite(T_world).all():
        return f"the pose is not finite (NaN or inf in the map's pose of place {place}?)"
    if slide is not None and not slide < config.max_slide_ratio:  # also NaN
        return (f"the alignment on place {place} is not unique: slid {config.slide_m:g} m it fits "
                f"{slide:.2f} times as well (at most {config.max_slide_ratio:g}; a straight street seen "
                f"only near by?)")
    return ""


def strongest_rival(best: Alignment, tries: Iterable[Alignment], min_distance_m: float) -> Alignment | None:
    """The best-fitting of ``tries`` whose pose lies more than ``min_distance_m`` from ``best``'s (None: none
    does). A try that converged onto (nearly) the same pose from another place agrees with ``best``: no rival."""
    rival = None
    for a in tries:
        if a is best or not np.isfinite(a.fitness) or not a.distance_m(best) > min_distance_m:
            continue
        if rival is None or a.fitness > rival.fitness:
            rival = a
    return rival


def distinctness(best: Alignment, rival: Alignment) -> float:
    """The share of the query's points that ``rival`` leaves unexplained (outside its fitness) and ``best``
    explains: ``(f_best - f_rival) / (1 - f_rival)``; 1 where the rival fits nothing, 0 where both fit as
    well, negative where the rival fits better. Not a plain gap or ratio of fitness: any place explains a share
    of a scan (its ground, a facade; most of a scan cropped near by), and what tells two places apart is how
    much of the rest only one of them explains."""
    return (best.fitness - rival.fitness) / max(1.0 - rival.fitness, 1e-9)


def ambiguity_reason(best: Alignment, rival: Alignment | None, min_distinctness: float) -> str:
    """Why ``best`` is ambiguous (``""``: it is not): its :func:`distinctness` from ``rival``
    (:func:`strongest_rival`) is below ``min_distinctness`` (0: never ambiguous)."""
    if rival is None or not min_distinctness > 0:
        return ""
    d = distinctness(best, rival)
    if d >= min_distinctness:
        return ""
    return (f"ambiguous: place {best.place} fits {best.fitness:.2f}, but place {rival.place} fits {rival.fitness:.2f} "
            f"at a pose {best.distance_m(rival):.1f} m away (distinctness {d:.2f} < {min_distinctness:g}: "
            f"look-alike places?)")
