"""What changes between the sessions of one world: parked cars, vegetation and construction.

The static town (:class:`~oreos.sim.town.Town`) keeps where things can be;
:func:`session_parts` draws their look for one session. Session 0 is the
reference. In a later session of change level ``change`` each parking slot is
re-drawn (moved, emptied, newly taken or another car) with probability
``0.7 * change``, the trees' crowns and the bushes grow or thin
(:func:`vegetation`: one growth factor and one foliage pass-through a session,
jittered per tree), a few bushes are cut down, and each construction site is
active with probability ``0.5 * change`` (barriers, a container or a site
fence with cones). Every slot, tree, bush and site has random streams of its
own, keyed by the world's seed, its index and the session, so one session's
draws never shift another's. :func:`add_car` is also what the moving traffic
of a scan is made of (:mod:`oreos.sim.sessions`).
"""

from __future__ import annotations

import numpy as np

from oreos.errors import ConfigError
from oreos.sim.ground import Ground
from oreos.sim.materials import ALBEDO_MEAN, MAT, PASS_THROUGH
from oreos.sim.parts import Parts, PartsBuilder
from oreos.sim.town import Town


def session_parts(town: Town, ground: Ground, seed: int, session: int, change: float) -> Parts:
    """Parked cars, canopies, bushes and construction of session ``session`` at change level ``change``."""
    if not 0.0 <= change <= 1.0:
        raise ConfigError(f"change must be in [0, 1], got {change}")
    b = PartsBuilder()
    ses_rng = np.random.default_rng([seed, 202, session])
    # parked cars
    for k, (x, y, yaw, occ) in enumerate(town.parking):
        r0 = np.random.default_rng([seed, 203, k])
        present = r0.uniform() < occ
        car = r0.uniform(size=4)
        shift = 0.0
        if session > 0 and ses_rng.uniform() < 0.7 * change:
            rs = np.random.default_rng([seed, 204, k, session])
            present = rs.uniform() < occ
            car = rs.uniform(size=4)
            shift = rs.uniform(-1.0, 1.0)
        if present:
            c = np.array([x, y]) + shift * np.array([np.cos(yaw), np.sin(yaw)])
            add_car(b, ground, c, yaw, car)
    # vegetation
    grow, _ = vegetation(seed, session, change)
    for k, (x, y, z, th, tr, cd, ch) in enumerate(town.trees):
        r0 = np.random.default_rng([seed, 205, k])
        jit = r0.uniform(-0.15, 0.15)  # drawn in every session: r0's stream stays aligned
        jitter = 1.0 + (jit * change * ses_rng.uniform() if session else 0.0)
        g = grow * jitter
        b.add("cyl", (x, y, z - 0.1), (2 * tr, 2 * tr, th + 0.1 + ch * 0.3), 0.0, "trunk",
              ALBEDO_MEAN[MAT["trunk"]] + r0.uniform(-0.05, 0.05))
        alb = ALBEDO_MEAN[MAT["foliage"]] + r0.uniform(-0.08, 0.08)
        b.add("ellip", (x, y, z + th - 0.3 * ch * (g - 1)), (cd * g, cd * g * r0.uniform(0.8, 1.0), ch * g),
              r0.uniform(0, np.pi), "foliage", alb, lumpy=r0.uniform(0.2, 0.45))
        for _ in range(int(r0.integers(0, 3))):  # side lobes: irregular crowns
            a = r0.uniform(0, 2 * np.pi)
            off = r0.uniform(0.2, 0.4) * cd * g
            f = r0.uniform(0.45, 0.7)
            b.add("ellip", (x + off * np.cos(a), y + off * np.sin(a), z + th + r0.uniform(0.0, 0.4) * ch * g),
                  (cd * g * f, cd * g * f, ch * g * f), r0.uniform(0, np.pi), "foliage", alb,
                  lumpy=r0.uniform(0.2, 0.45))
    for k, (x, y, z, sx, sy, sz, yaw) in enumerate(town.bushes):
        r0 = np.random.default_rng([seed, 206, k])
        g = grow if session else 1.0
        if session and ses_rng.uniform() < 0.1 * change:
            continue  # cut down
        tpl = "ellip1" if sx < 4 else "box"
        b.add(tpl, (x, y, z), (sx * g, sy * g, sz * g), yaw, "bush",
              ALBEDO_MEAN[MAT["bush"]] + r0.uniform(-0.08, 0.08), lumpy=0.3 if tpl != "box" else 0.0)
    # construction
    for k, (x, y, yaw, side) in enumerate(town.sites):
        active = session > 0 and ses_rng.uniform() < 0.5 * change
        if not active:
            continue
        rs = np.random.default_rng([seed, 207, k, session])
        construction(b, ground, rs, np.array([x, y]), yaw)
    return b.build()


def vegetation(seed: int, session: int, change: float) -> tuple[float, float]:
    """(canopy growth factor, foliage pass-through probability) of a session; session 0 is (1, base)."""
    if session == 0:
        return 1.0, float(PASS_THROUGH[MAT["foliage"]])
    r = np.random.default_rng([seed, 208, session])
    grow = 1.0 + change * r.uniform(-0.35, 0.25)
    thin = change * r.uniform(-0.15, 0.35)
    return float(grow), float(np.clip(PASS_THROUGH[MAT["foliage"]] + thin, 0.05, 0.9))


def add_car(b: PartsBuilder, ground: Ground, c, yaw, u) -> None:
    """A car on the ground at ``c`` heading ``yaw``: body and glass cabin; ``u``, 4 numbers in [0, 1), its look."""
    L = 3.9 + 1.0 * u[0]
    W = 1.7 + 0.2 * u[1]
    Hb = 0.75 + 0.35 * u[2] * (u[0] > 0.7)
    alb = 0.05 + 0.5 * u[3] ** 1.5
    z = float(ground.height(np.array(c).reshape(1, 2))[0])
    b.add("box", (c[0], c[1], z + 0.25), (L, W, Hb), yaw, "car", alb)
    off = np.array([np.cos(yaw), np.sin(yaw)]) * (-0.1 * L)
    b.add("box", (c[0] + off[0], c[1] + off[1], z + 0.25 + Hb), (L * 0.55, W * 0.9, 0.55), yaw, "glass",
          0.1)


def construction(b: PartsBuilder, ground: Ground, rs: np.random.Generator, c, yaw) -> None:
    """One construction site at ``c`` along ``yaw``: barriers, a container or hut, or a site fence with cones."""
    z = float(ground.height(c.reshape(1, 2))[0])
    t = np.array([np.cos(yaw), np.sin(yaw)])
    kind = rs.uniform()
    if kind < 0.4:  # a row of barriers
        for j in range(rs.integers(3, 8)):
            q = c + t * j * 1.3
            b.add("box", (q[0], q[1], z), (1.2, 0.25, 1.0), yaw, "construction", rs.uniform(0.5, 0.9))
    elif kind < 0.7:  # a container or site hut
        b.add("box", (c[0], c[1], z), (6.0, 2.4, 2.6), yaw + rs.normal(0, 0.1), "construction",
              rs.uniform(0.2, 0.6))
    else:  # site fence with cones
        b.add("box", (c[0], c[1], z), (rs.uniform(6, 15), 0.05, 2.0), yaw, "fence", 0.3)
        for j in range(rs.integers(2, 6)):
            q = c + t * (j * 1.5 - 3)
            b.add("cone", (q[0], q[1], z), (0.35, 0.35, 0.7), 0.0, "construction", 0.9)
