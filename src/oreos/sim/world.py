"""Procedural towns laid along a road, deterministic from a seed: the :class:`World`.

A :class:`World` is built around a road centre line (the route of a
:class:`~oreos.sim.trajectory.Trajectory`) from one random stream, in this
order: the districts (:mod:`oreos.sim.districts`: residential, downtown,
villas, park, industrial, open land, each with its own road width, sidewalk,
building sizes and set-backs, tree and parking density, so that streets
differ), the ground (:mod:`oreos.sim.ground`: the road's heights spread into a
smooth field, terrain waves), then the town (:mod:`oreos.sim.town`: kerbs,
parking slots, poles and signs, street trees and furniture along both sides of
the road, :mod:`oreos.sim.roadside`; lots with buildings of varied footprint
and height, gaps, gardens, hedges, fences and walls, :mod:`oreos.sim.lots`;
nothing may overlap the road or another object, :mod:`oreos.sim.placement`).

Geometry is kept as *parts* (:mod:`oreos.sim.parts`): instances of a few unit
templates with a centre, size, yaw, material (:mod:`oreos.sim.materials`) and
albedo. What does not change between sessions (buildings, walls, poles, kerbs,
ground) is in :attr:`World.static`; parked cars, trees, bushes and
construction objects are drawn per session by :meth:`World.session_parts`
(:mod:`oreos.sim.session_changes`). The ground is a height field on a 1 m
lattice made per tile by :meth:`World.ground_tile`. The LiDAR casts against
the triangles of both, tile by tile (:mod:`oreos.sim.scenes`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from oreos.errors import ConfigError
from oreos.sim import session_changes
from oreos.sim.districts import DistrictMap
from oreos.sim.ground import Ground, draw_waves
from oreos.sim.parts import MeshChunk, Parts
from oreos.sim.town import build_town

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WorldConfig:
    """Knobs of the town builder (the seed picks everything else)."""

    seed: int = 0
    tile_m: float = 40.0
    ground_res_m: float = 1.0
    extent_m: float = 90.0
    """Ground and objects are made up to this distance from the road."""
    density: float = 1.0
    """Multiplier of object density (trees, poles, parked cars, bushes)."""
    district_m: float = 110.0
    mount_height_m: float = 1.73
    """Height of the route above the road (the trajectory's nominal sensor height)."""
    repetition: bool = True
    """Realism: districts repeat a few house types and plant street trees at a fixed spacing (``sim.streets``)."""
    gardens: bool = True
    """Realism: hedges and garden walls between the lots of built-up districts (``sim.gardens``)."""

    def validate(self) -> None:
        if not 10.0 <= self.tile_m <= 500.0:
            raise ConfigError(f"world tile_m must be in [10, 500] m, got {self.tile_m}")
        if not 0.25 <= self.ground_res_m <= 5.0:
            raise ConfigError(f"world ground_res_m must be in [0.25, 5] m, got {self.ground_res_m}")
        if not 0.0 <= self.density <= 5.0:
            raise ConfigError(f"world density must be in [0, 5], got {self.density}")


class World:
    """A static town around ``route_xyz`` (``(M, 3)``, ~1 m spacing, z = route height over the road)."""

    def __init__(self, route_xyz: np.ndarray, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self.config.validate()
        route_xyz = np.asarray(route_xyz, np.float64)
        if route_xyz.ndim != 2 or route_xyz.shape[1] != 3 or len(route_xyz) < 2:
            raise ConfigError(f"world route must be (M>=2, 3) points, got shape {route_xyz.shape}")
        self.seed = int(self.config.seed)
        cfg = self.config
        self.route = route_xyz.copy()
        self.route[:, 2] -= cfg.mount_height_m
        self.tree = cKDTree(self.route[:, :2])
        # one road height where passes overlap: ground-truth heights of revisits disagree
        # (KITTI 00: 0.35 m median, 1 m at worst), average them within 6 m
        nb = self.tree.query_ball_point(self.route[:, :2], r=6.0)
        z = self.route[:, 2].copy()
        self.route[:, 2] = [z[ix].mean() for ix in nb]
        rng = np.random.default_rng([self.seed, 101])
        lo = self.route[:, :2].min(0) - cfg.extent_m - 60
        hi = self.route[:, :2].max(0) + cfg.extent_m + 60
        self.bbox = (lo, hi)
        # districts on a jittered grid, each with its house types and tree style
        self.district_map = DistrictMap.draw(lo, hi, cfg.district_m, self.seed, cfg.repetition, rng)
        self.district_centers = self.district_map.centers
        self.districts = self.district_map.districts
        self.catalogues = self.district_map.catalogues
        self.tree_styles = self.district_map.tree_styles
        _, self.route_district = self.district_map.tree.query(self.route[:, :2])
        self.half_width = np.array([self.districts[d].half_width_m for d in self.route_district])
        self.sidewalk = np.array([self.districts[d].sidewalk_m for d in self.route_district])
        # smooth the road width along the route so it does not jump at district borders
        k = np.ones(21) / 21
        self.half_width = np.convolve(np.pad(self.half_width, 10, mode="edge"), k, "valid")
        self.sidewalk = np.convolve(np.pad(self.sidewalk, 10, mode="edge"), k, "valid")
        # the road's heights spread over the world, and terrain undulation: plane waves
        self.ground = Ground(self.route, self.tree, self.bbox, self.half_width, self.sidewalk, draw_waves(rng),
                             self.seed, tile_m=cfg.tile_m, res_m=cfg.ground_res_m, extent_m=cfg.extent_m)
        self.route_tangent = self.ground.route_tangent
        self.town = build_town(self.ground, self.district_map, self.route_district, rng, seed=self.seed,
                               density=cfg.density, repetition=cfg.repetition, gardens=cfg.gardens,
                               extent_m=cfg.extent_m)
        self.static = self.town.static
        self.parking = self.town.parking
        self.trees = self.town.trees
        self.bushes = self.town.bushes
        self.sites = self.town.sites
        log.info("world seed %d: %d static parts, %d parking slots, %d trees, %d bushes, %d sites",
                 self.seed, len(self.static), len(self.parking), len(self.trees), len(self.bushes),
                 len(self.sites))

    # ------------------------------------------------------------------ ground
    def road_info(self, xy: np.ndarray):
        """Distance to the road centre line, nearest route index."""
        d, i = self.tree.query(xy)
        return d, i

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height [m] at the points ``xy`` (``(N, 2)``)."""
        return self.ground.height(xy)

    def ground_tile(self, tx: int, ty: int) -> MeshChunk:
        """Height-field triangles of tile ``(tx, ty)``, or none when the tile is beyond the world's extent."""
        return self.ground.tile(tx, ty)

    def tile_of(self, xy: np.ndarray) -> np.ndarray:
        return np.floor(np.asarray(xy, np.float64) / self.config.tile_m).astype(np.int64)

    # ------------------------------------------------------------------ per session
    def session_parts(self, session: int, change: float) -> Parts:
        """Parked cars, canopies, bushes and construction of session ``session`` at change level ``change``.

        Session 0 is the reference. In later sessions each parking slot is
        re-drawn (moved / emptied / newly taken / another car) with probability
        ``0.7 * change``, vegetation grows or thins by up to ``35% * change``
        and each construction site is active with probability ``0.5 * change``.
        """
        return session_changes.session_parts(self.town, self.ground, self.seed, session, change)

    def vegetation(self, session: int, change: float) -> tuple[float, float]:
        """(canopy growth factor, foliage pass-through probability) of a session; session 0 is (1, base)."""
        return session_changes.vegetation(self.seed, session, change)

    def summary(self) -> dict:
        kinds: dict[str, int] = {}
        for d in self.route_district:
            kinds[self.districts[d].kind] = kinds.get(self.districts[d].kind, 0) + 1
        return {"seed": self.seed, "route_m": int(len(self.route)), "static_parts": int(len(self.static)),
                "parking_slots": int(len(self.parking)), "trees": int(len(self.trees)),
                "bushes": int(len(self.bushes)), "construction_sites": int(len(self.sites)),
                "districts_along_route_m": kinds, "tile_m": self.config.tile_m,
                "density": self.config.density}
