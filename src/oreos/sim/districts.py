"""Districts: the kinds of neighbourhood a town is made of, and where each one lies.

Space is split into *districts* on a jittered grid (:class:`DistrictMap`); each
is of one kind (:data:`DISTRICTS`: residential, downtown, villas, park,
industrial, open land, drawn with :data:`DISTRICT_WEIGHTS`) and draws its own
knobs (:class:`District`): road width and sidewalk, lot width, how often a lot
is built, set-backs, building heights and depths, gable roofs, street-tree
spacing, garden trees, parking, pole spacing, the boundaries in front of the
lots, facade albedo and a second row of buildings. So streets differ. With the
repetition effect a district also draws a small catalogue of house types
(:mod:`oreos.sim.streets`) and one style of tree, each from its own stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from oreos.sim.streets import HouseType, draw_catalogue

DISTRICTS: tuple[str, ...] = ("residential", "downtown", "villas", "park", "industrial", "open")
DISTRICT_WEIGHTS = np.array([0.52, 0.17, 0.12, 0.07, 0.08, 0.04])
"""How often each kind of :data:`DISTRICTS` is drawn."""


@dataclass
class District:
    kind: str
    half_width_m: float
    sidewalk_m: float
    lot_m: tuple[float, float]
    build_prob: float
    setback_m: tuple[float, float]
    height_m: tuple[float, float]
    depth_m: tuple[float, float]
    gable_prob: float
    street_tree_m: float  # 0 = none
    garden_trees: float
    park_prob: float
    pole_m: float
    front: dict  # boundary type -> probability
    facade_albedo: float
    back_row_prob: float


def draw_district(kind: str, rng: np.random.Generator) -> District:
    """The knobs of one district of ``kind``, drawn from ``rng``."""
    u = rng.uniform
    if kind == "residential":
        return District(kind, u(5.4, 7.2), u(1.5, 3.0), (9, 20), u(0.88, 0.99), (0.0, 3.0), (7, 18), (9, 16),
                        u(0.2, 0.6), u(8, 14) if u() < 0.7 else 0.0, u(0.6, 1.6), u(0.75, 0.98), u(22, 35),
                        {"hedge": 0.3, "fence": 0.25, "wall": 0.2}, u(0.22, 0.4), 0.6)
    if kind == "downtown":
        return District(kind, u(6.0, 8.5), u(3.0, 5.0), (14, 30), u(0.85, 1.0), (0.0, 1.5), (12, 30), (12, 22),
                        0.0, u(10, 18) if u() < 0.5 else 0.0, 0.1, u(0.5, 0.8), u(20, 30), {"wall": 0.1},
                        u(0.2, 0.45), 0.7)
    if kind == "villas":
        return District(kind, u(3.8, 5.0), u(1.5, 2.5), (18, 30), u(0.55, 0.8), (3.0, 9.0), (4, 9), (9, 14),
                        u(0.5, 0.9), 0.0, u(1.0, 2.5), u(0.2, 0.5), u(35, 50),
                        {"hedge": 0.45, "fence": 0.3, "wall": 0.15}, u(0.28, 0.45), 0.3)
    if kind == "park":
        return District(kind, u(3.5, 4.5), u(2.0, 3.0), (12, 20), 0.03, (8.0, 15.0), (4, 8), (8, 12), 0.2,
                        u(8, 14), u(2.0, 4.0), u(0.0, 0.2), u(30, 45), {"fence": 0.15, "hedge": 0.1},
                        0.3, 0.0)
    if kind == "industrial":
        return District(kind, u(4.5, 6.5), u(1.0, 2.5), (20, 45), u(0.6, 0.85), (3.0, 12.0), (5, 14), (15, 40),
                        0.0, 0.0, u(0.0, 0.4), u(0.1, 0.4), u(30, 45), {"fence": 0.5, "wall": 0.3},
                        u(0.25, 0.5), 0.4)
    return District(kind, u(3.5, 4.5), u(0.0, 1.0), (20, 40), 0.08, (10.0, 25.0), (4, 8), (8, 14), 0.5,
                    0.0, u(0.3, 1.0), u(0.0, 0.1), u(40, 60), {"fence": 0.3}, 0.3, 0.0)


@dataclass
class DistrictMap:
    """The districts of a town: where they lie, their knobs, house types and tree styles."""

    centers: np.ndarray
    """(D, 2) district centres, world xy [m]; a point belongs to the district of the nearest centre."""
    districts: list[District]
    catalogues: list[list[HouseType]]
    """Each district's house types (empty without the repetition effect, or where a kind does not repeat)."""
    tree_styles: list[tuple[float, float, float]]
    """Each district's trees: trunk height, crown diameter, crown aspect (used with the repetition effect)."""
    tree: cKDTree
    """Of :attr:`centers`."""

    @staticmethod
    def draw(lo: np.ndarray, hi: np.ndarray, district_m: float, seed: int, repetition: bool,
             rng: np.random.Generator) -> DistrictMap:
        """Districts on a grid of ``district_m`` over the box ``lo``-``hi``, jittered, kinds and knobs from ``rng``.

        House types and tree styles come from streams of their own, keyed by ``seed`` and the district.
        """
        gx = np.arange(lo[0], hi[0] + district_m, district_m)
        gy = np.arange(lo[1], hi[1] + district_m, district_m)
        centers = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
        centers = centers + rng.uniform(-0.4, 0.4, centers.shape) * district_m
        kinds = rng.choice(len(DISTRICTS), size=len(centers), p=DISTRICT_WEIGHTS)
        districts = [draw_district(DISTRICTS[k], rng) for k in kinds]
        # each district's house types, each from its own stream
        catalogues = [draw_catalogue(d.kind, d.lot_m, d.depth_m, d.height_m, d.setback_m, d.gable_prob, d.front,
                                     d.facade_albedo, d.garden_trees, np.random.default_rng([seed, 111, k]))
                      if repetition else [] for k, d in enumerate(districts)]
        # each neighbourhood's trees: trunk height, crown diameter, crown aspect (with repetition)
        tree_styles = [tuple(np.random.default_rng([seed, 112, k]).uniform([1.8, 3.0, 0.8], [3.5, 7.5, 1.4]))
                       for k in range(len(districts))]
        return DistrictMap(centers, districts, catalogues, tree_styles, cKDTree(centers))
