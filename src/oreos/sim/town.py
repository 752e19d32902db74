"""The town builder: everything that stands along the road, placed from one random stream.

:func:`build_town` walks the route once on each side (left and right of the
direction of travel) and, at every route point, places what is due there: the
roadside first (:mod:`oreos.sim.roadside`: kerbs, parking slots, poles and
signs, street trees, furniture, construction sites), then the next lot
(:mod:`oreos.sim.lots`: its front, buildings, garden), through one
:class:`~oreos.sim.placement.TownDraft` that rejects anything overlapping the
road or another object. The blocks behind the street front follow
(:func:`oreos.sim.lots.background`). The result, a :class:`Town`, holds the
parts that never change and the lists whose look is drawn per session
(:mod:`oreos.sim.session_changes`). Everything comes from the town's stream
in a fixed order (the gardens effect has a stream of its own), so a seed makes
the same town every time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from oreos.sim.districts import DistrictMap
from oreos.sim.ground import Ground
from oreos.sim.lots import background, lot_at
from oreos.sim.parts import Parts
from oreos.sim.placement import TownDraft
from oreos.sim.roadside import furnish


@dataclass
class Town:
    """What a town builder placed (world coordinates, metres, radians)."""

    static: Parts
    """Buildings, walls, fences, poles, signs, kerbs, street furniture: the same in every session."""
    parking: np.ndarray
    """(P, 4) parking slots: x, y, yaw, probability that a car stands there."""
    trees: np.ndarray
    """(T, 7) trees: x, y, ground z, trunk height, trunk radius, crown diameter, crown height."""
    bushes: np.ndarray
    """(B, 7) bushes and hedges: x, y, z, size x, y, z, yaw."""
    sites: np.ndarray
    """(S, 4) places where construction may appear: x, y, yaw, side of the road (+1 left, -1 right)."""


def build_town(ground: Ground, districts: DistrictMap, route_district: np.ndarray, rng: np.random.Generator, *,
               seed: int, density: float, repetition: bool, gardens: bool, extent_m: float) -> Town:
    """The town along ``ground``'s road; ``route_district`` is the district of every route point.

    ``density`` multiplies how many objects stand, ``repetition`` and ``gardens`` are the realism
    effects (:mod:`oreos.sim.streets`, :mod:`oreos.sim.gardens`), ``extent_m`` how far from the road
    anything is built.
    """
    draft = TownDraft(ground, districts, route_district, rng, density=density, repetition=repetition,
                      extent_m=extent_m)
    R = ground.route
    M = len(R)
    side_rng = np.random.default_rng([seed, 121])  # the gardens effect's own stream
    for side in (+1.0, -1.0):
        cursors = {"kerb": 0.0, "park": 0.0, "pole": rng.uniform(0, 20), "stree": rng.uniform(0, 8),
                   "lot": 0.0, "site": rng.uniform(0, 150), "furn": rng.uniform(0, 10)}
        s_acc = 0.0
        for i in range(M):
            if i > 0:
                s_acc += float(np.linalg.norm(R[i, :2] - R[i - 1, :2]))
            p = R[i, :2]
            t = ground.route_tangent[i]
            nrm = np.array([-t[1], t[0]]) * side
            yaw = float(np.arctan2(t[1], t[0]))
            dist = districts.districts[route_district[i]]
            hw, sw = ground.half_width[i], ground.sidewalk[i]
            furnish(draft, cursors, s_acc, p, nrm, yaw, side, dist, hw, sw)
            if s_acc >= cursors["lot"]:
                lot_m = lot_at(draft, p, t, nrm, yaw, hw, sw, dist, districts.catalogues[route_district[i]],
                               side_rng if gardens else None)
                cursors["lot"] = s_acc + lot_m
    background(draft)
    return Town(draft.static.build(), np.array(draft.parking, float).reshape(-1, 4),
                np.array(draft.trees, float).reshape(-1, 7), np.array(draft.bushes, float).reshape(-1, 7),
                np.array(draft.sites, float).reshape(-1, 4))
