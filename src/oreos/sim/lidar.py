"""One scan of the simulated LiDAR: rays cast into the world and what comes back.

:func:`cast_scan` turns a sensor pose into a point cloud as the real sensor
would: the beams of :class:`~oreos.sim.beams.LidarParams` turned by a
per-scan random azimuth phase (a LiDAR without rings: the rays of its scan
pattern during one frame from a random start, :mod:`oreos.sim.patterns`, so no
two scans share directions) are cast against the scene around the sensor
(:mod:`oreos.sim.scenes`); rays pass through foliage, bushes and fences with
a probability (:mod:`oreos.sim.materials`) and are cast again behind the hit;
windows in facades and car glass swallow most rays and let some through;
moving agents (cars, pedestrians) are cast in a second tiny scene, only in
the azimuth columns they cover; rays that hit the ego vehicle or a blocked
part of the field of view give no point, nor does the sky (a ray that hits
nothing). The returns get random and incidence-dependent dropout (dark,
far surfaces drop more), range noise, volumetric scatter inside crowns and
bushes, and an intensity from the material's albedo and the incidence angle,
quantised like KITTI's.
"""

from __future__ import annotations

import logging

import numpy as np

from oreos.sim.beams import LidarParams, base_rays, ego_mask, pattern_ego_mask
from oreos.sim.materials import LOSS, MAT, PASS_THROUGH
from oreos.sim.parts import Parts, parts_to_mesh
from oreos.sim.patterns import pattern_rays
from oreos.sim.scenes import SceneCache, build_scene, first_hits

log = logging.getLogger(__name__)

LOSS_EXT = np.append(LOSS, np.float32(0.0))
"""Loss probability by material id, with the sky (a miss) at the end: it loses nothing."""


def cast_scan(cache: SceneCache, T_world_sensor: np.ndarray, params: LidarParams, rng: np.random.Generator,
              agents: Parts | None = None, foliage_pass: float | None = None,
              max_passes: int = 3) -> np.ndarray:
    """One revolution of the LiDAR at ``T_world_sensor``: ``(N, 4)`` float32 x y z intensity, sensor frame."""
    R = T_world_sensor[:3, :3]
    o = T_world_sensor[:3, 3]
    phase = float(rng.uniform(0.0, 1.0))
    spinning = params.pattern == "spinning"
    if spinning:
        dirs0, o_s, zoff_beam = base_rays(params)
        a = phase * 2 * np.pi / params.azimuth_samples  # the azimuth phase is a rotation about z
        Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        d_s = _rotate(dirs0, Rz)
        d_w = _rotate(dirs0, R @ Rz)
        origins = np.repeat((o + zoff_beam[:, None] * R[:, 2]).astype(np.float32), params.azimuth_samples, axis=0)
    else:  # the pattern's rays of one frame, from a random start on it
        d_s = pattern_rays(params.pattern, params.points_per_frame, params.points_per_s, params.pattern_fov_deg,
                           phase * 1000.0)
        d_w = _rotate(d_s, R)
        o_s = np.zeros_like(d_s)
        origins = np.tile(o.astype(np.float32), (len(d_s), 1))
    n = len(d_s)
    scene = cache.scene_at(o)
    pass_p = np.append(PASS_THROUGH, np.float32(0.0))  # index SKY: a miss passes nothing
    if foliage_pass is not None:
        pass_p[MAT["foliage"]] = foliage_pass
    t, prim, ng = first_hits(scene, origins, d_w)
    t_acc = np.zeros(n, np.float32)
    lost = np.zeros(n, bool)
    active = np.arange(n)  # rays whose current hit has not been looked at yet
    for k in range(max_passes):
        mat = scene.material[prim[active]]
        p = pass_p[mat]
        u_pass = rng.random(len(active), dtype=np.float32)
        u_loss = rng.random(len(active), dtype=np.float32)
        # windows: part of a facade is glass, which swallows most rays and lets some through
        bsel = np.flatnonzero(mat == MAT["building"])
        if len(bsel):
            bi = active[bsel]
            fac = scene.facade[prim[bi]]
            pts = o + d_w[bi] * (t_acc[bi] + t[bi])[:, None]
            g = ng[bi]
            nz = np.abs(g[:, 2]) / np.maximum(np.sqrt((g * g).sum(1)), 1e-9)
            cf, sf = np.cos(fac[:, 0]), np.sin(fac[:, 0])
            along = pts[:, 0] * cf + pts[:, 1] * sf
            across = -pts[:, 0] * sf + pts[:, 1] * cf
            # the horizontal coordinate that runs along the wall that was hit
            h = np.where(np.abs(g[:, 0] * cf + g[:, 1] * sf) > np.abs(-g[:, 0] * sf + g[:, 1] * cf), across, along)
            spacing = np.maximum(fac[:, 2], 1e-3)
            zrel = pts[:, 2] - fac[:, 1]
            zm = np.mod(zrel, 3.0)
            win = ((fac[:, 3] > 0) & (nz < 0.5) & (zrel > 1.5) & (zm > 0.9) & (zm < 2.3)
                   & (np.mod(h, spacing) < fac[:, 3] * spacing))
            wi = bi[win]
            lost[wi] |= u_loss[bsel[win]] < 0.45
            p[bsel[win]] = np.where(lost[wi], 0.0, 0.5)
        # glass: most rays are lost, some go through
        gl = np.flatnonzero(LOSS_EXT[mat] > 0)
        if len(gl):
            lost[active[gl]] |= u_loss[gl] < LOSS_EXT[mat[gl]]
        through = ~lost[active] & (u_pass < p)
        if k == max_passes - 1 or not through.any():
            break
        idx = active[through]
        t_acc[idx] += t[idx] + 0.05
        t2, p2, n2 = first_hits(scene, origins[idx] + d_w[idx] * t_acc[idx, None], d_w[idx])
        t[idx], prim[idx], ng[idx] = t2, p2, n2
        active = idx
    t_static = t_acc + t
    mat_hit = scene.material[prim]
    alb = scene.albedo[prim]
    # moving agents: a small second scene, cast only with the rays of the columns they cover
    t_final = t_static
    if agents is not None and len(agents):
        dyn = parts_to_mesh(agents)
        cols = _columns_covering(agents, T_world_sensor, params.azimuth_samples, phase if spinning else 0.0)
        if len(cols) and spinning:
            ray_idx = (np.arange(params.n_beams)[:, None] * params.azimuth_samples + cols[None, :]).ravel()
        elif len(cols):  # a pattern: the rays whose azimuth falls in a covered column
            col = np.floor((np.arctan2(d_s[:, 1], d_s[:, 0]) + np.pi) / (2 * np.pi) * params.azimuth_samples)
            ray_idx = np.flatnonzero(np.isin(col.astype(np.int64) % params.azimuth_samples, cols))
        if len(cols):
            dsc = build_scene(dyn, o.copy())
            td, pd, nd = first_hits(dsc, origins[ray_idx], d_w[ray_idx])
            closer = td < t_static[ray_idx]
            ri = ray_idx[closer]
            pi = pd[closer]
            t_final = t_static.copy()
            t_final[ri] = td[closer]
            mat_hit[ri] = dsc.material[pi]
            lost[ri] = rng.random(len(ri), dtype=np.float32) < LOSS_EXT[dsc.material[pi]]
            alb[ri] = dsc.albedo[pi]
            ng[ri] = nd[closer]
    # the ego vehicle (fixed in the sensor frame): rays that hit it give no point
    on_ego = ego_mask(params) if spinning else pattern_ego_mask(params, d_s)
    # returns
    valid = np.isfinite(t_final) & ~lost & ~on_ego
    valid &= (t_final > params.min_range_m) & (t_final < params.max_range_m)
    cos_inc = np.abs((ng * d_w).sum(1)) / np.maximum(np.linalg.norm(ng, axis=1), 1e-9)
    idx = np.flatnonzero(valid)
    ci = cos_inc[idx]
    p_drop = params.dropout + params.grazing_dropout * np.clip((0.12 - ci) / 0.12, 0.0, 1.0)
    p_drop = p_drop + 0.5 * (t_final[idx] / params.max_range_m) ** 2 * (alb[idx] < 0.12)
    idx = idx[rng.random(len(idx), dtype=np.float32) >= p_drop]
    m = len(idx)
    r = t_final[idx] + np.float32(params.range_noise_m) * rng.standard_normal(m, dtype=np.float32)
    # rays enter foliage before they come back: volumetric scatter inside crowns and bushes
    mh = mat_hit[idx]
    leafy = np.flatnonzero((mh == MAT["foliage"]) | (mh == MAT["bush"]))
    r[leafy] += np.minimum(rng.standard_exponential(len(leafy), dtype=np.float32) * np.float32(0.35),
                           np.float32(1.2))
    inten = alb[idx] * (0.9 + 0.5 * cos_inc[idx]) * (
        1.0 + np.float32(params.intensity_noise) * rng.standard_normal(m, dtype=np.float32))
    inten = np.round(np.clip(inten, 0.0, 0.99), 2)
    pts = np.empty((len(idx), 4), np.float32)
    pts[:, :3] = o_s[idx] + d_s[idx] * r[:, None]
    pts[:, 3] = inten
    return pts


def _columns_covering(parts: Parts, T_world_sensor: np.ndarray, n_az: int, phase: float) -> np.ndarray:
    """Azimuth columns whose rays can hit ``parts`` (the azimuth span of each part's bounding box)."""
    c, s_ = np.cos(parts.yaw), np.sin(parts.yaw)
    sx, sy, sz = parts.size[:, 0] / 2, parts.size[:, 1] / 2, parts.size[:, 2]
    ux = np.array([-1, 1, 1, -1] * 2)[None, :] * sx[:, None]
    uy = np.array([-1, -1, 1, 1] * 2)[None, :] * sy[:, None]
    uz = np.array([0] * 4 + [1] * 4)[None, :] * sz[:, None]
    corners = np.stack([parts.center[:, 0:1] + c[:, None] * ux - s_[:, None] * uy,
                        parts.center[:, 1:2] + s_[:, None] * ux + c[:, None] * uy,
                        parts.center[:, 2:3] + uz], -1)  # (K, 8, 3)
    v = (corners - T_world_sensor[:3, 3]) @ T_world_sensor[:3, :3]
    az = np.arctan2(v[..., 1], v[..., 0])
    ref = az[:, :1]
    rel = (az - ref + np.pi) % (2 * np.pi) - np.pi
    lo = ref[:, 0] + rel.min(1)
    hi = ref[:, 0] + rel.max(1)
    step = 2 * np.pi / n_az
    mask = np.zeros(n_az, bool)
    for a0, a1 in zip(lo, hi):
        c0 = int(np.floor((a0 + np.pi) / step - phase)) - 1
        c1 = int(np.ceil((a1 + np.pi) / step - phase)) + 1
        mask[np.arange(c0, c1 + 1) % n_az] = True
    return np.flatnonzero(mask)


def _rotate(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``v @ M.T`` for many float32 vectors, without BLAS (whose threads stall on a busy machine)."""
    M = M.astype(np.float32)
    out = v[:, 0:1] * M[:, 0]
    out += v[:, 1:2] * M[:, 1]
    out += v[:, 2:3] * M[:, 2]
    return out
