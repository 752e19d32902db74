"""Speed of the LiDAR simulator: one scan, world building excluded.

    .venv/bin/python benchmarks/bench_sim.py [--repeats 20] [--sensor hdl64] [--trajectory kitti00] [--without all]

Builds the world around the trajectory once, warms the scene cache up, then
renders ``--repeats`` consecutive scans (every 5th KITTI 00 pose, so the tile
scene is rebuilt when the sensor crosses a tile border, as in real use) and
prints the median wall time and CPU time per scan, the rays and returns per
scan, and the median time of the pure Embree cast of all rays of one scan.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from oreos.sim.patterns import pattern_rays
from oreos.sim.realism import Realism
from oreos.sim.scenes import first_hits
from oreos.sim.sessions import SessionRenderer, build_world, make_trajectory, session_specs
from oreos.sim.trajectory import LoopSpec, route_of


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--sensor", default="hdl64")
    ap.add_argument("--trajectory", default="kitti00", choices=["kitti00", "loop"])
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--start", type=int, default=0, help="first pose (after --every)")
    ap.add_argument("--compare-trimesh", action="store_true", help="also time trimesh's Embree ray queries")
    ap.add_argument("--without", default="", help="realism effects left out (comma-separated, or all)")
    a = ap.parse_args()
    realism = Realism.parse(a.without)

    t0 = time.perf_counter()
    traj = make_trajectory(a.trajectory, loop_spec=LoopSpec(length_m=800, laps=2))
    world = build_world(route_of(traj), seed=0, **realism.world_kwargs())
    sub = traj.subsample(a.every)
    specs = session_specs(world, [sub], a.sensor, 0.3, 0, realism=realism)
    rend = SessionRenderer(world, specs)
    rend.cache(0)
    t_world = time.perf_counter() - t0

    idx = list(range(a.start, min(a.start + a.warmup + a.repeats, len(sub))))
    wall, cpu, npts = [], [], []
    for k, i in enumerate(idx):
        w0, c0 = time.perf_counter(), time.process_time()
        pts = rend.render(0, i)
        w1, c1 = time.perf_counter(), time.process_time()
        if k >= a.warmup:
            wall.append(w1 - w0)
            cpu.append(c1 - c0)
            npts.append(len(pts))
    cache = rend.cache(0)
    # the bare Embree cast of every ray of one scan (no sensor model)
    T = specs[0].poses[idx[-1]]
    scene = cache.scene_at(T[:3, 3])
    par = specs[0].params
    d0 = par.directions() if par.pattern == "spinning" else pattern_rays(  # a scan pattern: one frame's rays
        par.pattern, par.points_per_frame, par.points_per_s, par.pattern_fov_deg, 0.0)
    d = (d0.astype(np.float64) @ T[:3, :3].T).astype(np.float32)
    o = np.broadcast_to(T[:3, 3], d.shape)
    casts = []
    for _ in range(a.repeats):
        c0 = time.perf_counter()
        first_hits(scene, o, d)
        casts.append(time.perf_counter() - c0)
    # the same rays through trimesh's Embree wrapper (what the issue suggests), for the choice
    tm = []
    if a.compare_trimesh:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        chunk, _, _ = cache.block_chunk(cache.block_of(T[:3, 3]))
        mesh = trimesh.Trimesh(chunk.vertices - scene.origin, chunk.faces, process=False)
        inter = RayMeshIntersector(mesh)
        od = (o - scene.origin).astype(np.float64)
        inter.intersects_first(od, d)  # builds its scene
        for _ in range(max(3, a.repeats // 4)):
            c0 = time.perf_counter()
            inter.intersects_first(od, d)
            tm.append(time.perf_counter() - c0)
    load = os.getloadavg()[0]
    print(f"# bench_sim  sensor={a.sensor} trajectory={a.trajectory} every={a.every} "
          f"cores={os.cpu_count()} load1={load:.1f}")
    print(f"world build + first scene: {t_world:.2f} s  ({world.summary()['static_parts']} static parts)")
    print("| what | median | min | max |")
    print("|---|---|---|---|")
    print(f"| scan wall time [s] | {statistics.median(wall):.3f} | {min(wall):.3f} | {max(wall):.3f} |")
    print(f"| scan CPU time, all threads [s] | {statistics.median(cpu):.3f} | {min(cpu):.3f} | {max(cpu):.3f} |")
    print(f"| Embree cast of all rays [s] | {statistics.median(casts):.3f} | {min(casts):.3f} | {max(casts):.3f} |")
    if tm:
        print(f"| trimesh RayMeshIntersector.intersects_first, same rays [s] | {statistics.median(tm):.3f} | "
              f"{min(tm):.3f} | {max(tm):.3f} |")
    print(f"| returns per scan | {int(statistics.median(npts))} | {min(npts)} | {max(npts)} |")
    print(f"rays per scan: {len(d)}, triangles in the scene: {scene.n_triangles}, "
          f"scene rebuilds: {cache.rebuilds} over {len(idx)} scans")


if __name__ == "__main__":
    main()
