"""Localization speed per stage (a Table-I-like table), map build throughput, map size, 1M-place search.

Run: ``.venv/bin/python benchmarks/bench_localize.py`` (about 5 minutes on 2
cores; ``--big 0`` skips the 1,000,000-place search, ``--big-index ivf,hnsw``
adds the slow HNSW build, measured: build 619 s, recall@1 0.15-0.32 at 1M
random 128-d descriptors with M 16, efSearch 32-96, against IVF's 0.83-0.99).

* **Per stage**: the real KITTI 08 reverse loop from ``../shared/data``: the map
  holds frame 720 plus 4,999 filler places (random unit descriptors, copies of
  720's cloud, so that the search runs over 5,000 places); the query is frame
  1500 (126k points, HDL-64E) turned to a random heading each repeat. Median
  of ``--repeats`` after warm-up; the model is the shipped one of ``--arch``
  (an untrained one of the same architecture if none is shipped yet: the
  timing is the same, the accuracy is not).
* **Build throughput**: ``PlaceMap.build`` over the real KITTI 00 frames (11
  scans), read + project + describe + downsample, batch 16.
* **Size per place**: on disk, in memory as stored, and the prepared
  registration target (covariances, voxel map, kd-tree; RSS growth).
* **1M-place search**: random unit descriptors of the model's size; exact
  numpy brute force against faiss IVF and HNSW, per query at batch 1, with
  recall@1 against exact search for near-duplicate queries (a database entry
  plus noise, like a revisit) and for purely random queries.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import machine_line, print_table

from oreos.geometry import rotate_points_yaw, wrap_deg, yaw_deg_of
from oreos.localization.localizer import STAGES, Localizer, LocalizerConfig, load_model
from oreos.map.place_map import DescriptorIndex, PlaceMap
from oreos.registration import RegistrationConfig, prepare_target

SHARED = Path(os.environ.get("OREOS_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
REF_T_M = np.array([-1.785, -1.713])
REF_YAW_DEG = -148.62


WEIGHTS: str | None = None


def get_model(arch: str):
    from oreos.errors import WeightsError

    if WEIGHTS:
        return load_model(WEIGHTS), f"weights {Path(WEIGHTS).name}"
    try:
        return load_model(arch=arch), "shipped weights"
    except WeightsError:
        from oreos.models.base import ModelConfig
        from oreos.models.registry import build_model

        torch.manual_seed(0)
        return build_model(ModelConfig(arch=arch)).eval(), "UNTRAINED (no shipped weights yet): timing only"


def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def padded_map(real: PlaceMap, n: int, seed: int = 0) -> PlaceMap:
    """``real`` plus filler places up to ``n``: random unit v, rolled copies of w, copies of the clouds."""
    g = np.random.default_rng(seed)
    extra = n - len(real)
    if extra <= 0:
        return real
    v = g.standard_normal((extra, real.v.shape[1])).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    src = g.integers(0, len(real), extra)
    w = real.w[src]
    if w.ndim == 3:
        w = np.stack([np.roll(x, int(s), axis=-1) for x, s in zip(w, g.integers(0, w.shape[-1], extra))])
    sizes = np.diff(real.cloud_offsets)[src]
    clouds = [real.cloud_cm[real.cloud_offsets[i]:real.cloud_offsets[i + 1]] for i in src]
    poses = np.tile(np.eye(4), (extra, 1, 1))
    poses[:, :2, 3] = g.uniform(-2000, 2000, (extra, 2))
    return PlaceMap(
        sensor=real.sensor, model=real.model,
        poses=np.concatenate([real.poses, poses]),
        frame_ids=np.concatenate([real.frame_ids, -1 - np.arange(extra)]),
        v=np.concatenate([real.v, v]), w=np.concatenate([real.w, w]),
        cloud_offsets=np.r_[real.cloud_offsets, real.cloud_offsets[-1] + np.cumsum(sizes)].astype(np.int64),
        cloud_cm=np.concatenate([real.cloud_cm, *clouds]), cloud_voxel_m=real.cloud_voxel_m, info=real.info,
    )


def bench_stages(arch: str, places: int, repeats: int, k: int) -> None:
    from oreos.datasets.factory import open_dataset
    from oreos.io.readers import read_scan

    seq = SHARED / "kitti" / "sequences" / "08"
    if not (seq / "velodyne" / "001500.bin").is_file():
        print(f"[stages] skipped: the KITTI 08 pair is not at {seq}")
        return
    model, note = get_model(arch)
    ds = open_dataset(seq)
    real = PlaceMap.build(ds, model, frames="720", every_m=None)
    pm = padded_map(real, places)
    query = read_scan(seq / "velodyne" / "001500.bin")
    T_720 = ds.poses[ds.frame_ids.index(720)]
    ref_xy = (T_720 @ np.array([*REF_T_M, 0.0, 1.0]))[:2]  # the GICP reference of 1500, world frame

    def run(threads: int) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[str, list[float]]]:
        torch.set_num_threads(threads)
        loc = Localizer(pm, model, LocalizerConfig(k=k, preload=8, registration=RegistrationConfig(num_threads=threads)))
        g = np.random.default_rng(1)
        for _ in range(5):  # warm-up (also prepares the candidates' targets)
            loc.localize(rotate_points_yaw(query, float(g.uniform(0, 360))))
        wall = {s: [] for s in STAGES}
        cpu = {s: [] for s in STAGES}
        err: dict[str, list[float]] = {"ok": [], "pos": [], "yaw": [], "yaw_model": []}
        for _ in range(repeats):
            a = float(g.uniform(0, 360))
            res = loc.localize(rotate_points_yaw(query, a))
            for s in STAGES:
                wall[s].append(res.timings_ms.get(s, 0.0))
                cpu[s].append(res.cpu_ms.get(s, 0.0))
            ref_yaw = yaw_deg_of(T_720) + REF_YAW_DEG - a  # the scan was turned by +a
            err["ok"].append(float(res.success))
            if res.success:
                err["pos"].append(float(np.hypot(res.x_m - ref_xy[0], res.y_m - ref_xy[1])))
                err["yaw"].append(abs(float(wrap_deg(res.yaw_deg - ref_yaw))))
            if res.candidate == 0:
                err["yaw_model"].append(abs(float(wrap_deg(res.yaw_estimate_deg - ref_yaw))))
        return wall, cpu, err

    wall1, cpu1, err = run(1)
    wall2, _, _ = run(2)
    torch.set_num_threads(1)
    rows = [[s, statistics.median(wall1[s]), float(np.percentile(wall1[s], 90)), min(wall1[s]),
             statistics.median(cpu1[s]), statistics.median(wall2[s])] for s in STAGES]
    print_table(
        f"Localization per stage, {arch} ({note}); map of {len(pm)} places; query KITTI 08 frame 1500 "
        f"({len(query)} points) at {repeats} random headings; k={k}",
        ["stage", "wall median, 1 thread [ms]", "wall p90 [ms]", "wall min [ms]", "CPU median [ms]",
         "wall median, 2 threads [ms]"], rows)

    def med(x: list[float]) -> float:
        return statistics.median(x) if x else float("nan")

    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: on a shared machine the "
          "wall times are inflated by other processes; the minimum is the closest to an idle machine, and the "
          "1-thread CPU time excludes waiting (not cache and memory contention).")
    print(f"paper (Table I, GTX 980 Ti): 39-41 ms total. success {int(sum(err['ok']))}/{repeats}; pose error vs the "
          f"GICP reference: median {med(err['pos']):.3f} m, {med(err['yaw']):.3f} deg; model yaw error before ICP: "
          f"median {med(err['yaw_model']):.2f} deg\n")


def bench_build_and_size(arch: str) -> None:
    from oreos.datasets.factory import open_dataset

    seq = SHARED / "kitti" / "sequences" / "00"
    if not (seq / "velodyne").is_dir():
        print(f"[build] skipped: no KITTI 00 frames at {seq}")
        return
    model, note = get_model(arch)
    ds = open_dataset(seq)
    PlaceMap.build(ds, model, every_m=None, frames="0-1")  # warm-up
    rates = []
    for _ in range(3):
        t0 = time.perf_counter()
        pm = PlaceMap.build(ds, model, every_m=None)
        rates.append(len(pm) / (time.perf_counter() - t0))
    with tempfile.TemporaryDirectory() as tmp:
        out = pm.save(Path(tmp) / "map")
        disk = sum(p.stat().st_size for p in out.iterdir())
        t0 = time.perf_counter()
        PlaceMap.load(out)
        load_ms = 1e3 * (time.perf_counter() - t0)
    nb = pm.nbytes()
    n = len(pm)
    clouds = [pm.cloud(i) for i in range(n)]
    before = rss_bytes()
    t0 = time.perf_counter()
    targets = [prepare_target(c, downsampled=True) for c in clouds * 5]
    prep_ms = 1e3 * (time.perf_counter() - t0) / len(targets)
    prepared = (rss_bytes() - before) / len(targets)
    del targets
    rows = [
        ["build throughput (read, project, describe, downsample)", f"{statistics.median(rates):.1f} scans/s"],
        ["points per place cloud (voxel 0.75 m)", f"{np.diff(pm.cloud_offsets).mean():.0f}"],
        ["on disk per place", f"{disk / n / 1024:.1f} KiB"],
        ["  of which cloud (int16 cm)", f"{nb['cloud_cm'] / n / 1024:.1f} KiB"],
        ["  of which w (float16)", f"{nb['w'] / n / 1024:.1f} KiB ({pm.w.shape[1:]})"],
        ["  of which v (float32)", f"{nb['v'] / n:.0f} B ({pm.v.shape[1]} floats)"],
        ["in memory as stored, per place", f"{sum(nb.values()) / n / 1024:.1f} KiB"],
        ["prepared ICP target per place (RSS growth)", f"{prepared / 1024:.0f} KiB"],
        ["time to prepare one ICP target", f"{prep_ms:.2f} ms"],
        ["map load (verify checksums)", f"{load_ms:.1f} ms for {n} places"],
    ]
    print_table(f"Map build and size, {arch} ({note}), KITTI 00 ({n} scans)", ["what", "value"], rows)
    print()


def bench_big_search(dim: int, n: int, kinds: list[str], n_queries: int = 100) -> None:
    import faiss

    faiss.omp_set_num_threads(2)
    g = np.random.default_rng(0)
    v = g.standard_normal((n, dim)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    near_q = v[g.integers(0, n, n_queries)] + 0.05 * g.standard_normal((n_queries, dim)).astype(np.float32)
    near_q /= np.linalg.norm(near_q, axis=1, keepdims=True)
    rand_q = g.standard_normal((n_queries, dim)).astype(np.float32)
    rand_q /= np.linalg.norm(rand_q, axis=1, keepdims=True)
    exact = DescriptorIndex(v, "exact")

    def per_query(index: DescriptorIndex, qs: np.ndarray) -> tuple[float, np.ndarray]:
        index.search(qs[0], 1)
        ts, out = [], []
        for q in qs:
            t0 = time.perf_counter()
            i, _ = index.search(q, 1)
            ts.append(1e3 * (time.perf_counter() - t0))
            out.append(i[0])
        return statistics.median(ts), np.asarray(out)

    t_exact, _ = per_query(exact, near_q[:30])

    def batched(qs: np.ndarray) -> np.ndarray:  # the same exact answer, faster than one by one
        return np.concatenate([exact.search(qs[i:i + 20], 1)[0][:, 0] for i in range(0, len(qs), 20)])

    gt_near_all, gt_rand = batched(near_q), batched(rand_q)
    rows = [["exact (numpy brute force)", "-", t_exact, 1.0, 1.0]]
    settings = []
    if "ivf" in kinds:
        settings += [("ivf", dict(nlist=1024, nprobe=p, codec="flat"), f"IVF-Flat nlist 1024 nprobe {p}") for p in (8, 16, 32)]
    if "hnsw" in kinds:
        settings += [("hnsw", dict(hnsw_m=16, ef_search=e, ef_construction=40), f"HNSW M 16 efSearch {e}") for e in (32, 96)]
    built: dict[tuple, DescriptorIndex] = {}
    for kind, kw, label in settings:
        key = (kind, kw.get("nlist"), kw.get("hnsw_m"))
        t0 = time.perf_counter()
        if key not in built:
            built[key] = DescriptorIndex(v, kind, **kw)
        index = built[key]
        build_s = time.perf_counter() - t0
        if kind == "ivf":
            index._faiss.nprobe = kw["nprobe"]
        else:
            index._faiss.hnsw.efSearch = kw["ef_search"]
        t, got_near = per_query(index, near_q)
        _, got_rand = per_query(index, rand_q)
        rows.append([label, f"{build_s:.0f}", t, float((got_near == gt_near_all).mean()), float((got_rand == gt_rand).mean())])
    print_table(f"Search in a {n:,}-place map ({dim}-d random unit descriptors), per query at batch 1",
                ["index", "build [s]", "median [ms]", "recall@1 vs exact (revisit queries)", "recall@1 vs exact (random queries)"],
                rows)
    print()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", default="oreos-eq", choices=["oreos-eq", "oreos"])
    ap.add_argument("--places", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--k", type=int, default=5)
    ap.add_argument("--big", type=int, default=1_000_000, help="places of the big search test (0: skip)")
    ap.add_argument("--big-index", default="ivf", help="ivf and/or hnsw (HNSW takes ~10 min to build at 1M here)")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: stages,build,big")
    ap.add_argument("--weights", default=None, help="weights file instead of the shipped model of --arch")
    args = ap.parse_args()
    global WEIGHTS
    WEIGHTS = args.weights
    torch.set_num_threads(2)
    skip = set(filter(None, args.skip.split(",")))
    print(machine_line(), f"| affinity: {len(os.sched_getaffinity(0))} cores | load: {os.getloadavg()[0]:.1f}\n")
    if "stages" not in skip:
        bench_stages(args.arch, args.places, args.repeats, args.k)
    if "build" not in skip:
        bench_build_and_size(args.arch)
    if args.big and "big" not in skip:
        model, _ = get_model(args.arch)
        bench_big_search(int(model.config.place_dim), args.big, args.big_index.split(","))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
