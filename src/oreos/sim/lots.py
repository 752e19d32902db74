"""The built-up side of the street: lots along the road, their buildings and gardens, and the blocks behind.

Each side of the route is cut into lots (:func:`lot_at`; their width from
the district, or from a house type of its catalogue with the repetition
effect). A lot gets a front boundary (hedge, fence or wall), mostly a building
set back from the street front, sometimes a second one behind it, and garden
trees and bushes (:func:`lot`). With the gardens effect the gap to the
neighbouring house is closed first (:func:`oreos.sim.gardens.gap_fill`: a
garage, a tall hedge or a wall). A building (:func:`building`) is a box with
a window pattern and a gable roof, a stepped top or an L-shaped wing, or its
house type's own facade and roof; it shrinks to fit when its place is taken.
:func:`background` fills the space behind the street front with more blocks
and trees, so that the horizon is closed as in a town.
"""

from __future__ import annotations

import numpy as np

from oreos.sim.districts import District
from oreos.sim.gardens import gap_fill
from oreos.sim.placement import TownDraft, rect_points
from oreos.sim.streets import HouseType, pick_house


def lot_at(draft: TownDraft, p: np.ndarray, t: np.ndarray, nrm: np.ndarray, yaw: float, hw: float, sw: float,
           dist: District, catalogue: list[HouseType], gap_rng: np.random.Generator | None) -> float:
    """The lot that starts at route point ``p`` (``t`` along the road, ``nrm`` towards the lot); its width [m].

    ``gap_rng``: the gardens effect's own stream (None: the effect is off, gaps stay open).
    """
    rng = draft.rng
    house = pick_house(dist.kind, catalogue, rng)
    lot_m = house.lot_m * rng.uniform(0.98, 1.02) if house else rng.uniform(*dist.lot_m)
    if gap_rng is not None:
        wf = house.width_frac if house else 0.8
        setback = house.setback_m if house else float(np.mean(dist.setback_m))
        gf = gap_fill(dist.kind, p, t, nrm, hw + sw, lot_m * (1 - wf), setback, gap_rng)
        if gf is not None:
            x, y = gf.center_xy
            L, D, H = gf.size_m
            if gf.kind == "hedge":
                draft.bushes.append((x, y, draft.gz(x, y) - 0.1, L, D, H, gf.yaw))
            else:
                draft.static.add("box", (x, y, draft.gz(x, y) - 0.1), (L, D, H + 0.1), gf.yaw,
                                 "building" if gf.kind == "garage" else "wall", gf.albedo)
    fill_lot(draft, p, t, nrm, yaw, hw, sw, lot_m, dist, house)
    return lot_m


def fill_lot(draft: TownDraft, p, t, nrm, yaw, hw, sw, lot, dist: District, house: HouseType | None = None) -> None:
    """One lot of width ``lot`` from ``p``: front boundary, building(s), garden trees and bushes."""
    st, rng, bushes, gz, tree_at = draft.static, draft.rng, draft.bushes, draft.gz, draft.tree_at
    front = hw + sw
    center_along = p + t * lot / 2
    # front boundary: hedge / fence / wall along the lot (a house type's own, continuous along a row)
    r = rng.uniform()
    acc = 0.0
    fronts = {house.front: 1.0} if house and house.front else ({} if house else dist.front)
    for kind, prob in fronts.items():
        acc += prob
        if r < acc:
            c = center_along + nrm * (front + 0.35)
            L = lot * (0.98 if house else rng.uniform(0.7, 0.95))
            if draft.try_place(c, yaw, L, 0.5, front - 0.1):
                z = gz(*c)
                if kind == "hedge":
                    h = house.front_h_m if house else rng.uniform(0.8, 2.0)
                    bushes.append((c[0], c[1], z - 0.1, L, rng.uniform(0.6, 1.2), h, yaw))
                elif kind == "fence":
                    st.add("box", (c[0], c[1], z), (L, 0.05, house.front_h_m if house else rng.uniform(1.0, 2.0)),
                           yaw, "fence", rng.uniform(0.2, 0.35))
                else:
                    h = house.front_h_m if house else rng.uniform(0.6, 2.5)
                    st.add("box", (c[0], c[1], z - 0.1), (L, 0.3, h), yaw, "wall", rng.uniform(0.2, 0.4))
            break
    # building
    if rng.uniform() < dist.build_prob:
        if house:
            W, D, setback, H = lot * house.width_frac, house.depth_m, house.setback_m, house.height_m
        else:
            row = dist.kind in ("residential", "downtown")
            W = lot * (rng.uniform(0.7, 0.98) if row else rng.uniform(0.5, 0.9))
            D = rng.uniform(*dist.depth_m)
            setback = rng.uniform(*dist.setback_m)
            H = float(np.exp(rng.uniform(np.log(dist.height_m[0]), np.log(dist.height_m[1]))))
        c = center_along + nrm * (front + 1.2 + setback + D / 2)
        byaw = yaw + (0.0 if house else rng.normal(0, 0.04))
        building(draft, c, byaw, W, D, H, front + 0.6, dist, house)
        if rng.uniform() < dist.back_row_prob:
            D2 = rng.uniform(*dist.depth_m)
            c2 = c + nrm * (D / 2 + rng.uniform(3, 12) + D2 / 2)
            building(draft, c2, byaw, lot * rng.uniform(0.5, 0.95), D2, float(rng.uniform(*dist.height_m)),
                     front + 5, dist)
    # garden / park vegetation
    if house:  # the type's own garden
        for along, depth, big in house.garden:
            c = p + t * along * lot + nrm * (front + depth)
            if draft.try_place(c, 0.0, 1.5, 1.5, front + 1.0):
                tree_at(c[0], c[1], big=big)
    else:
        for _ in range(rng.poisson(dist.garden_trees * draft.density * lot / 15)):
            c = p + t * rng.uniform(0, lot) + nrm * (front + rng.uniform(2, 25))
            if draft.try_place(c, 0.0, 1.5, 1.5, front + 1.0):
                tree_at(c[0], c[1], big=rng.uniform(0.8, 1.5))
    n_bush = rng.poisson(0.8 * draft.density * lot / 15)
    for _ in range(n_bush):
        c = p + t * rng.uniform(0, lot) + nrm * (front + rng.uniform(0.8, 12))
        sx, sy = rng.uniform(0.8, 3.0), rng.uniform(0.8, 2.0)
        if draft.try_place(c, yaw, sx, sy, front + 0.3):
            bushes.append((c[0], c[1], gz(*c) - 0.15, sx, sy, rng.uniform(0.5, 1.8), yaw + rng.normal(0, 0.5)))


def building(draft: TownDraft, c, yaw, W, D, H, clear, dist: District, house: HouseType | None = None) -> bool:
    """A building of footprint ``W`` x ``D`` and height ``H`` at ``c``, ``clear`` off the road (smaller if need be)."""
    st, rng = draft.static, draft.rng
    if not draft.try_place(c, yaw, W, D, clear):
        if W * D < 60:
            return False
        return building(draft, c, yaw, W * 0.7, D * 0.7, H, clear, dist)
    corners = rect_points(c, yaw, W, D, step=max(W, D))
    z = float(draft.ground.height(corners).min()) - 0.3
    if house:  # a row house: its type's facade, windows and roof; no wings
        st.add("box", (c[0], c[1], z), (W, D, H + 0.3), yaw, "building", house.albedo, window=house.window)
        if house.gable:
            ryaw = yaw if W >= D else yaw + np.pi / 2
            L, Wd = (W, D) if W >= D else (D, W)
            st.add("gable", (c[0], c[1], z + H + 0.3), (L + 0.6, Wd + 0.6, house.roof_m), ryaw, "roof", 0.22)
        return True
    alb = float(np.clip(dist.facade_albedo + rng.normal(0, 0.06), 0.08, 0.7))
    window = (rng.uniform(2.0, 4.0), rng.uniform(0.2, 0.6)) if rng.uniform() < 0.8 else (0.0, 0.0)
    st.add("box", (c[0], c[1], z), (W, D, H + 0.3), yaw, "building", alb, window=window)
    if rng.uniform() < dist.gable_prob and H < 14:
        rh = rng.uniform(2.0, 4.5)
        ryaw = yaw if W >= D else yaw + np.pi / 2
        L, Wd = (W, D) if W >= D else (D, W)
        st.add("gable", (c[0], c[1], z + H + 0.3), (L + 0.6, Wd + 0.6, rh), ryaw, "roof",
               rng.uniform(0.15, 0.3))
    elif rng.uniform() < 0.35:
        # stepped block / wing: a second box on top or beside
        f = rng.uniform(0.4, 0.8)
        st.add("box", (c[0], c[1], z + H + 0.3), (W * f, D * f, rng.uniform(2.5, 8.0)), yaw, "building", alb)
    if rng.uniform() < 0.3:
        # an L-shaped wing towards the back
        off = np.array([np.cos(yaw), np.sin(yaw)]) * rng.uniform(-0.3, 0.3) * W
        back = np.array([-np.sin(yaw), np.cos(yaw)])
        route = draft.ground.route
        sgn = 1.0 if (c - route[draft.ground.tree.query(c)[1], :2]) @ back > 0 else -1.0
        c2 = c + off + back * sgn * (D / 2 + D * 0.3)
        if draft.try_place(c2, yaw, W * 0.4, D * 0.6, clear + 2):
            st.add("box", (c2[0], c2[1], z), (W * 0.4, D * 0.6, H * rng.uniform(0.5, 1.0) + 0.3), yaw,
                   "building", alb, window=window)
    return True


def background(draft: TownDraft) -> None:
    """Blocks and trees behind the street front, so that the horizon is closed as in a town."""
    ground, districts, rng = draft.ground, draft.districts, draft.rng
    lo, hi = ground.bbox
    n = int(np.prod(hi - lo) / 70.0 * draft.density)
    pts = rng.uniform(lo, hi, (n, 2))
    d, i = ground.tree.query(pts)
    front = ground.half_width[i] + ground.sidewalk[i]
    ok = (d > front + 10.0) & (d < draft.extent_m - 5.0)
    _, di = districts.tree.query(pts)
    for k in np.flatnonzero(ok):
        dist = districts.districts[di[k]]
        t = ground.route_tangent[i[k]]
        yaw = float(np.arctan2(t[1], t[0])) + (np.pi / 2 if rng.uniform() < 0.3 else 0.0) + rng.normal(0, 0.1)
        r = rng.uniform()
        if r < dist.build_prob * 0.55:
            house = pick_house(dist.kind, districts.catalogues[di[k]], rng)
            if house:  # the district's own designs behind its street front too
                W, D, H = house.lot_m * house.width_frac, house.depth_m, house.height_m
            else:
                W, D = rng.uniform(8, 28), rng.uniform(*dist.depth_m)
                H = float(np.exp(rng.uniform(np.log(dist.height_m[0]), np.log(dist.height_m[1]))))
            building(draft, pts[k], yaw, W, D, H, front[k] + 6.0, dist, house)
        elif r < dist.build_prob * 0.55 + 0.45 + 0.1 * dist.garden_trees:
            if draft.try_place(pts[k], 0.0, 2.0, 2.0, front[k] + 2.0):
                draft.tree_at(pts[k][0], pts[k][1], big=rng.uniform(1.0, 1.9))
