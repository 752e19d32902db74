"""Placing objects without overlap: the town as it is being built (:class:`TownDraft`).

While a town is built (:mod:`oreos.sim.town`), every object is placed through
:meth:`TownDraft.try_place`: its footprint, a rectangle sampled every 0.5 m
(:func:`rect_points`), must lie inside the world, on free cells of a 0.5 m
occupancy grid (kerb stones have a grid of their own), and keep a clearance
from the road's centre line; then its cells are taken. The draft also holds
what has been placed so far: the static parts, and the parking slots, trees,
bushes and construction sites whose look is drawn per session
(:mod:`oreos.sim.session_changes`); :meth:`TownDraft.tree_at` plants a tree
(with the repetition effect: in its neighbourhood's style).
"""

from __future__ import annotations

import numpy as np

from oreos.sim.districts import DistrictMap
from oreos.sim.ground import Ground
from oreos.sim.parts import PartsBuilder

OCC_RES_M = 0.5
"""Cell size of the occupancy grids."""


def rect_points(cxy, yaw: float, length: float, width: float, step: float = 0.5) -> np.ndarray:
    """Points every ``step`` over a ``length`` x ``width`` rectangle at ``cxy`` turned by ``yaw``, ``(N, 2)``."""
    u = np.arange(-length / 2, length / 2 + 1e-6, step)
    v = np.arange(-width / 2, width / 2 + 1e-6, step)
    if len(u) < 2:
        u = np.array([-length / 2, length / 2])
    if len(v) < 2:
        v = np.array([-width / 2, width / 2])
    U, V = np.meshgrid(u, v, indexing="ij")
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([cxy[0] + c * U.ravel() - s * V.ravel(), cxy[1] + s * U.ravel() + c * V.ravel()], 1)


class TownDraft:
    """What the town builder has placed so far, on ``ground`` among ``districts``; ``rng`` is the town's stream."""

    def __init__(self, ground: Ground, districts: DistrictMap, route_district: np.ndarray,
                 rng: np.random.Generator, *, density: float, repetition: bool, extent_m: float) -> None:
        self.ground = ground
        self.districts = districts
        self.route_district = route_district
        self.rng = rng
        self.density = density
        self.repetition = repetition
        self.extent_m = extent_m
        lo, hi = ground.bbox
        shape = np.ceil((hi - lo) / OCC_RES_M).astype(int) + 1
        self.occ = np.zeros(tuple(shape), bool)
        self.occ_kerb = np.zeros(tuple(shape), bool)
        self.static = PartsBuilder()
        self.parking: list[tuple] = []  # (x, y, yaw, base_occupied_prob)
        self.trees: list[tuple] = []  # (x, y, z, trunk_h, trunk_r, canopy_d, canopy_h)
        self.bushes: list[tuple] = []  # (x, y, z, sx, sy, sz, yaw)
        self.sites: list[tuple] = []  # construction sites (x, y, yaw, side)

    def gz(self, x, y) -> float:
        """The ground's height at one point."""
        return float(self.ground.height(np.array([[x, y]]))[0])

    def tree_at(self, x, y, big=1.0) -> None:
        """A tree at ``(x, y)``, scaled by ``big`` (its crown and trunk are drawn per session)."""
        rng = self.rng
        trunk_h = rng.uniform(1.8, 3.5)
        canopy_d = rng.uniform(3.0, 7.5)
        trunk_r = rng.uniform(0.12, 0.3)
        aspect = rng.uniform(0.8, 1.4)
        if self.repetition:  # a neighbourhood's trees are of one kind and age: its style, +-10 %
            th, cd, asp = self.districts.tree_styles[int(self.districts.tree.query([x, y])[1])]
            trunk_h = th * (0.9 + 0.2 * (trunk_h - 1.8) / 1.7)
            canopy_d = cd * (0.9 + 0.2 * (canopy_d - 3.0) / 4.5)
            aspect = asp * (0.9 + 0.2 * (aspect - 0.8) / 0.6)
        self.trees.append((x, y, self.gz(x, y), trunk_h * big, trunk_r * big, canopy_d * big,
                           canopy_d * big * aspect))

    def _cells(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((pts - self.ground.bbox[0]) / OCC_RES_M).astype(int)
        ij[:, 0] = np.clip(ij[:, 0], 0, self.occ.shape[0] - 1)
        ij[:, 1] = np.clip(ij[:, 1], 0, self.occ.shape[1] - 1)
        return ij[:, 0], ij[:, 1]

    def try_place(self, cxy, yaw: float, length: float, width: float, road_clear_m: float,
                  mark: bool = True, grid: np.ndarray | None = None) -> bool:
        """Whether a ``length`` x ``width`` footprint at ``cxy`` is free and ``road_clear_m`` off the road.

        If so (and ``mark``) its cells are taken, in ``grid`` (default: :attr:`occ`).
        """
        grid = self.occ if grid is None else grid
        pts = rect_points(cxy, yaw, length, width)
        lo, hi = self.ground.bbox
        if np.any(pts < lo) or np.any(pts > hi):
            return False
        ci, cj = self._cells(pts)
        if grid[ci, cj].any():
            return False
        if road_clear_m > 0:
            d, _ = self.ground.tree.query(pts, distance_upper_bound=road_clear_m)
            if np.isfinite(d).any():
                return False
        if mark:
            grid[ci, cj] = True
        return True
