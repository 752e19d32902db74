"""The roadside: what stands along the road's edge, from the kerb to the sidewalk's back.

Walking along each side of the route, :func:`furnish` places at its own
spacing (a cursor per kind, in metres along the route): kerb stones in 3 m
pieces, parking slots along the kerb (their cars are drawn per session), poles
(street lamps with an arm, sign posts), street trees on wide sidewalks (at a
fixed spacing with the repetition effect), street furniture (bins, bollards,
benches, bike stands, boxes) and the places where construction may appear in a
later session. A district's knobs (:class:`~oreos.sim.districts.District`)
set widths, spacings and densities.
"""

from __future__ import annotations

import numpy as np

from oreos.sim.districts import District
from oreos.sim.materials import ALBEDO_MEAN, MAT
from oreos.sim.placement import TownDraft


def furnish(draft: TownDraft, cursors: dict[str, float], s_acc: float, p: np.ndarray, nrm: np.ndarray,
            yaw: float, side: float, dist: District, hw: float, sw: float) -> None:
    """The roadside objects due at ``s_acc`` metres along the route (point ``p``, ``nrm`` towards this side).

    ``hw`` and ``sw`` are the road's half width and the sidewalk's width there; ``cursors`` says where
    along the route each kind is due next and is moved on.
    """
    st, rng, dens = draft.static, draft.rng, draft.density
    # kerb stones: 3 m pieces
    if s_acc >= cursors["kerb"]:
        cursors["kerb"] = s_acc + 3.0
        c = p + nrm * (hw + 0.12)
        if draft.try_place(c, yaw, 3.0, 0.25, hw - 0.3, grid=draft.occ_kerb):
            st.add("box", (c[0], c[1], draft.gz(*c) - 0.14), (3.05, 0.25, 0.16), yaw, "kerb",
                   ALBEDO_MEAN[MAT["kerb"]] + rng.uniform(-0.03, 0.03))
    # parking slots along the kerb
    if s_acc >= cursors["park"]:
        cursors["park"] = s_acc + rng.uniform(5.0, 6.2)
        if hw >= 4.3 and dist.park_prob > 0.05:
            c = p + nrm * (hw - 1.15)
            if draft.try_place(c, yaw, 4.8, 2.0, hw - 2.3):
                draft.parking.append((c[0], c[1], yaw + (np.pi if rng.uniform() < 0.15 else 0.0),
                                      min(1.0, dist.park_prob * dens)))
    # poles: lamps and signs
    if s_acc >= cursors["pole"]:
        cursors["pole"] = s_acc + dist.pole_m * rng.uniform(0.7, 1.3) / max(dens, 0.2)
        c = p + nrm * (hw + 0.5)
        if draft.try_place(c, yaw, 0.6, 0.6, hw + 0.2):
            z = draft.gz(*c)
            kind = rng.uniform()
            if kind < 0.6:  # street lamp with arm
                h = rng.uniform(5.5, 9.0)
                st.add("cyl", (c[0], c[1], z), (0.22, 0.22, h), 0.0, "pole", 0.3)
                arm = c - nrm * 0.9
                st.add("box", (arm[0], arm[1], z + h - 0.1), (0.25, 1.8, 0.15), yaw, "pole", 0.35)
            else:  # sign post
                h = rng.uniform(2.6, 3.4)
                st.add("cyl", (c[0], c[1], z), (0.1, 0.1, h), 0.0, "pole", 0.3)
                w = rng.uniform(0.5, 0.9)
                st.add("box", (c[0], c[1], z + h - w), (0.04, w, w), yaw, "sign",
                       rng.uniform(0.7, 1.0))
    # street trees on the sidewalk
    if dist.street_tree_m > 0 and sw >= 2.0 and s_acc >= cursors["stree"]:
        cursors["stree"] = s_acc + dist.street_tree_m * (
            rng.uniform(0.97, 1.03) if draft.repetition else rng.uniform(0.8, 1.25)) / max(dens, 0.2)
        c = p + nrm * (hw + sw * 0.6)
        if draft.try_place(c, yaw, 1.2, 1.2, hw + 0.4):
            draft.tree_at(c[0], c[1])
    # street furniture on the sidewalk: bins, bollards, benches, bike stands, boxes
    if sw >= 1.2 and s_acc >= cursors["furn"]:
        cursors["furn"] = s_acc + rng.uniform(4.0, 16.0) / max(dens, 0.2)
        kind = rng.integers(0, 5)
        size = [(0.6, 0.6, 1.1), (0.2, 0.2, 0.9), (1.8, 0.6, 0.8), (2.0, 0.5, 1.0), (0.9, 0.6, 1.4)][kind]
        c = p + nrm * (hw + rng.uniform(0.5, max(sw - 0.4, 0.6)))
        if draft.try_place(c, yaw, size[0], size[1], hw + 0.2):
            st.add("box" if kind != 1 else "cyl", (c[0], c[1], draft.gz(*c)), size, yaw + rng.normal(0, 0.1),
                   "pole" if kind in (1, 3) else "wall", rng.uniform(0.15, 0.5))
    # construction site candidates
    if s_acc >= cursors["site"]:
        cursors["site"] = s_acc + rng.uniform(80, 200)
        c = p + nrm * (hw + sw + 1.5)
        draft.sites.append((c[0], c[1], yaw, side))
