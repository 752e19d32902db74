"""Repetition in street fronts: the few house types a district is built from.

Real streets repeat themselves: a residential street is a row of houses of
two or three designs on lots of the same width, behind the same hedge or
fence, with street trees planted at a fixed spacing. Drawing every lot's
house independently makes every place of a simulated town unique, which
flatters descriptors that recognise places by their layout (Scan Context's
distance between different places was 0.55 in simulation against 0.50 on real
KITTI 00 frames, see ``docs/realism.md``). A district draws a small
*catalogue* of :class:`HouseType` once; its lots pick from it. Neighbourhoods
of one style are also larger than the 110 m districts of the town without
the effect: :data:`NEIGHBOURHOOD_M`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REPEATING_DISTRICTS: dict[str, float] = {"residential": 1.0, "downtown": 0.95, "villas": 0.9, "industrial": 0.8}
"""District kind -> share of its lots built from its catalogue (the rest are one-offs)."""
NEIGHBOURHOOD_M = 300.0
"""District spacing with the repetition effect (without it: ``WorldConfig.district_m``, 110 m)."""


@dataclass(frozen=True)
class HouseType:
    """One design of a district: lot, footprint, height, set-back, roof, windows, front boundary."""

    lot_m: float
    width_frac: float
    depth_m: float
    height_m: float
    setback_m: float
    gable: bool
    roof_m: float
    window: tuple[float, float]
    """(spacing [m], glass fraction) of the facade, (0, 0) for none."""
    albedo: float
    front: str
    """'hedge', 'fence', 'wall' or '' (none)."""
    front_h_m: float
    garden: tuple[tuple[float, float, float], ...] = ()
    """Trees of the type's garden: (position along the lot 0-1, depth behind the street front [m], size)."""


def draw_catalogue(kind: str, lot_m: tuple[float, float], depth_m: tuple[float, float],
                   height_m: tuple[float, float], setback_m: tuple[float, float], gable_prob: float,
                   front: dict[str, float], facade_albedo: float, garden_trees: float,
                   rng: np.random.Generator) -> list[HouseType]:
    """One or two house types of a district (an empty list for districts that do not repeat)."""
    if kind not in REPEATING_DISTRICTS:
        return []
    types = []
    for _ in range(int(rng.integers(1, 3))):
        r = rng.uniform()
        acc, kind_front = 0.0, ""
        for k, p in front.items():
            acc += p
            if r < acc:
                kind_front = k
                break
        h = float(np.exp(rng.uniform(np.log(height_m[0]), np.log(height_m[1]))))
        lot = float(rng.uniform(*lot_m))
        garden = tuple((float(rng.uniform(0.1, 0.9)), float(rng.uniform(2.0, 25.0)), float(rng.uniform(0.8, 1.5)))
                       for _ in range(int(rng.poisson(garden_trees * lot / 15))))
        types.append(HouseType(
            lot_m=lot, width_frac=float(rng.uniform(0.7, 0.95)),
            depth_m=float(rng.uniform(*depth_m)), height_m=h, setback_m=float(rng.uniform(*setback_m)),
            gable=bool(rng.uniform() < gable_prob and h < 14), roof_m=float(rng.uniform(2.0, 4.5)),
            window=(float(rng.uniform(2.0, 4.0)), float(rng.uniform(0.2, 0.6))) if rng.uniform() < 0.8 else (0.0, 0.0),
            albedo=float(np.clip(facade_albedo + rng.normal(0, 0.06), 0.08, 0.7)), front=kind_front,
            front_h_m=float(rng.uniform(0.8, 2.0)), garden=garden))
    return types


def pick_house(kind: str, catalogue: list[HouseType], rng: np.random.Generator) -> HouseType | None:
    """A lot's design: one of the catalogue's (most lots of a repeating district) or None (a one-off)."""
    if not catalogue or rng.uniform() >= REPEATING_DISTRICTS.get(kind, 0.0):
        return None
    return catalogue[int(rng.integers(len(catalogue)))]
