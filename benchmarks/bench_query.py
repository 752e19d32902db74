"""The query path of issue 25: whole localizations on a simulated KITTI 00 replay map, the default path.

    .venv/bin/python benchmarks/bench_query.py [--places 1000] [--queries 500] [--one-core] [--data data/bench_query]

* **World**: the real KITTI 00 poses driven twice through a simulated town (``oreos simulate --trajectory kitti00
  --sessions 2 --every 4 --seed 7``, cut at ``--places`` frames a session; made under ``--data`` unless the same
  simulator made it there already).
* **Map**: every frame of session 00 a place (``oreos build-map --every-m 0``), saved and loaded as a user's map is
  (``Localizer.load``, the default config: nothing prepared for ICP beforehand, so each query pays for the places
  it is the first to use).
* **Queries**: session 01 (another drive of the same route), ``--queries`` scans spread evenly, in driving order;
  a success is *right* within 2 m and 5 deg of the truth, else a *wrong* success.
* **Methods**, each query through each in turn (each first as often): the localizer (``oreos``), optionally the
  same map with its stored spectra hidden (``--layout2``: a map made before them), or with its stored covariances
  hidden (``--layout3``: each place's covariances estimated when it is prepared), and Scan Context + the same ICP
  (``scancontext+icp``: Scan Context's top candidate and yaw, then the localizer's own target preparation, cache and
  VGICP from that yaw, one try, a success at the localizer's ``min_fitness``; its own cache, so that neither method
  finds places the other prepared).
* **Reported**: wall and CPU time per localization (median, p90, max), successes, wrong successes, ICP tries a
  query, RSS and peak RSS, ``os.getloadavg()`` at start and end, the cores the process may use, and the medians
  per stage of the localizer.

The network runs in the default runtime of ``Localizer.load`` (``--runtime auto``: the torch-free ONNX runtime for
the shipped model; ``torch`` for the torch model, as before issue 25), at one thread either way; the report names the
runtime that ran. ``--one-core`` pins the process to one core (``os.sched_setaffinity``): the target of the issue is
measured so. On a machine other processes load, the wall times are inflated; say so with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np
from common import machine_line

LOCALIZED_M, LOCALIZED_DEG = 2.0, 5.0


def rss_mb() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process in MB."""
    out = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(("VmRSS:", "VmHWM:")):
                out[line.split(":")[0]] = int(line.split()[1]) / 1024
    return out.get("VmRSS", float("nan")), out.get("VmHWM", float("nan"))


def make_world(data: Path, places: int) -> tuple[Path, Path]:
    from oreos.evaluation.benchmark_worlds import WorldSpec, ensure_world

    spec = WorldSpec(f"kitti00-replay-{places}", "KITTI 00 poses driven twice, simulated town", "kitti00", 7, 2, 4,
                     0.3, max_frames=places)
    path, _ = ensure_world(spec, data, workers=2)
    return path / "sequences" / "00", path / "sequences" / "01"


def make_map(seq0: Path, out: Path) -> Path:
    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import load_model
    from oreos.map.place_map import PlaceMap

    if (out / "manifest.json").is_file():
        return out
    t0 = time.perf_counter()
    pm = PlaceMap.build(open_dataset(seq0), load_model(), every_m=None)
    pm.save(out)
    print(f"map of {len(pm)} places built in {time.perf_counter() - t0:.0f} s: {out}", flush=True)
    return out


class ScanContextICP:
    """Scan Context's top candidate and yaw, then one VGICP try through a localizer's target cache."""

    def __init__(self, loc, seq0: Path) -> None:
        from oreos.baselines.scancontext import ScanContextMethod
        from oreos.datasets.factory import open_dataset

        self.loc, self.sc = loc, ScanContextMethod()
        ds = open_dataset(seq0)
        frame_pos = {int(f): i for i, f in enumerate(ds.frame_ids)}
        order = [frame_pos[int(f)] for f in np.asarray(loc.map.frame_ids)]
        self.sc.build_map([self.sc.describe(ds.read_points(i)) for i in order], lambda i: None)

    def localize(self, points: np.ndarray) -> dict:
        from oreos.geometry import rot_z
        from oreos.registration import prepare_source, register

        cfg = self.loc.config
        q = self.sc.describe(points)
        place = int(self.sc.retrieve(q, 1).indices[0])
        yaw = float(self.sc.estimate_yaw(q, place))
        source = prepare_source(points, cfg.registration)
        res = register(self.loc._target(place), source, rot_z(yaw), cfg.registration)
        T = np.asarray(self.loc.map.poses[place], dtype=np.float64) @ res.T_target_source
        ok = res.fitness >= cfg.min_fitness and float(np.hypot(*res.T_target_source[:2, 3])) <= cfg.max_correction_m
        return {"success": ok, "T": T, "tries": 1}


def run(args: argparse.Namespace) -> dict:
    import sys

    from oreos.datasets.factory import open_dataset
    from oreos.geometry import wrap_deg, yaw_deg_of
    from oreos.localization.localizer import STAGES, Localizer
    from oreos.models.onnx_runtime import is_onnx, set_inference_threads

    set_inference_threads(1)  # the network at one thread, ONNX Runtime or torch
    seq0, seq1 = make_world(args.data, args.places)
    map_dir = make_map(seq0, args.data / f"map-{args.places}")
    if args.one_core:  # the world and the map are made with every core; the queries run on one
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    loc = Localizer.load(map_dir, runtime=args.runtime)
    start_s = time.perf_counter() - t0
    runtime = f"{'onnx' if is_onnx(loc.model) else 'torch'} ({type(loc.model).__name__})"
    methods = {"oreos": loc.localize}
    if args.layout2:
        old = Localizer.load(map_dir, runtime=args.runtime)
        old.map.w_rfft = None  # a map made before layout 3
        methods["oreos, no stored spectra"] = old.localize
    if args.layout3:
        no_normals = Localizer.load(map_dir, runtime=args.runtime)
        no_normals.map.cloud_normals = None  # a map made before layout 4: covariances estimated per place
        methods["oreos, no stored covariances"] = no_normals.localize
    sc = ScanContextICP(Localizer.load(map_dir, runtime=args.runtime), seq0)
    methods["scancontext+icp"] = sc.localize
    queries = open_dataset(seq1)
    picks = np.unique(np.linspace(0, len(queries) - 1, min(args.queries, len(queries))).round().astype(int))
    rec = {m: {"ms": [], "cpu": [], "right": [], "wrong": [], "tries": []} for m in methods}
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    stages_cpu: dict[str, list[float]] = {s: [] for s in STAGES}
    names = list(methods)
    for qi, pos in enumerate(picks):
        pts = queries.read_points(int(pos))
        truth = np.asarray(queries.poses[int(pos)])
        for name in names[qi % len(names):] + names[:qi % len(names)]:
            w0, c0 = time.perf_counter(), time.process_time()
            res = methods[name](pts)
            wall, cpu = 1e3 * (time.perf_counter() - w0), 1e3 * (time.process_time() - c0)
            if isinstance(res, dict):
                ok, T, tries = res["success"], res["T"], res["tries"]
            else:
                ok, T, tries = res.success, res.T_world_scan, res.icp_tries
                if name == "oreos":
                    for s in STAGES:
                        stages[s].append(res.timings_ms.get(s, 0.0))
                        stages_cpu[s].append(res.cpu_ms.get(s, 0.0))
            right = bool(ok) and float(np.hypot(*(T[:2, 3] - truth[:2, 3]))) <= LOCALIZED_M and \
                abs(float(wrap_deg(yaw_deg_of(T) - yaw_deg_of(truth)))) <= LOCALIZED_DEG
            r = rec[name]
            r["ms"].append(wall)
            r["cpu"].append(cpu)
            r["right"].append(right)
            r["wrong"].append(bool(ok) and not right)
            r["tries"].append(tries)
        if (qi + 1) % 50 == 0:
            print(f"{qi + 1}/{len(picks)} queries", flush=True)
    rss, hwm = rss_mb()

    def pct(x: list[float], q: float) -> float:
        return float(np.percentile(x, q)) if x else float("nan")

    return {
        "places": len(loc.map), "queries": len(picks), "load_start": load_start, "load_end": os.getloadavg(),
        "runtime": runtime, "torch_imported": "torch" in sys.modules,
        "cores": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)), "start_s": start_s,
        "rss_mb": rss, "peak_rss_mb": hwm, "cache_mb": loc.cache_bytes / 1e6, "cached_places": len(loc._targets),
        "disk_kb_per_place": sum(p.stat().st_size for p in map_dir.iterdir()) / len(loc.map) / 1e3,
        "methods": {m: {"median_ms": statistics.median(r["ms"]), "p90_ms": pct(r["ms"], 90), "max_ms": max(r["ms"]),
                        "median_cpu_ms": statistics.median(r["cpu"]), "p90_cpu_ms": pct(r["cpu"], 90),
                        "max_cpu_ms": max(r["cpu"]), "right": int(sum(r["right"])), "wrong": int(sum(r["wrong"])),
                        "tries_mean": float(np.mean(r["tries"])), "tries_max": int(max(r["tries"]))}
                    for m, r in rec.items()},
        "oreos_stage_median_ms": {s: statistics.median(v) for s, v in stages.items()},
        "oreos_stage_median_cpu_ms": {s: statistics.median(v) for s, v in stages_cpu.items()},
    }


def report(s: dict) -> str:
    lines = [f"### Localization on a {s['places']}-place simulated KITTI 00 replay map, {s['queries']} queries, "
             f"default path, the network in {s['runtime']}", "",
             "| method | median ms | p90 ms | max ms | median CPU ms | p90 CPU ms | right | wrong | ICP tries mean / max |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m, r in s["methods"].items():
        lines.append(f"| {m} | {r['median_ms']:.1f} | {r['p90_ms']:.1f} | {r['max_ms']:.1f} | {r['median_cpu_ms']:.1f} "
                     f"| {r['p90_cpu_ms']:.1f} | {r['right']} | {r['wrong']} | {r['tries_mean']:.2f} / {r['tries_max']} |")
    st, sc = s["oreos_stage_median_ms"], s["oreos_stage_median_cpu_ms"]
    lines += ["", "oreos per stage, median wall / CPU ms: " + ", ".join(f"{k} {st[k]:.1f} / {sc[k]:.1f}" for k in st),
              f"map: {s['disk_kb_per_place']:.1f} kB a place on disk; load {1e3 * s['start_s']:.0f} ms; RSS "
              f"{s['rss_mb']:.0f} MB at the end (peak {s['peak_rss_mb']:.0f}), cache {s['cache_mb']:.0f} MB "
              f"({s['cached_places']} places)",
              f"load average at start {', '.join(f'{x:.1f}' for x in s['load_start'])}, at the end "
              f"{', '.join(f'{x:.1f}' for x in s['load_end'])}; {s['usable_cores']} of {s['cores']} cores usable",
              f"torch {'imported (the map was built with it here)' if s['torch_imported'] else 'never imported'}; "
              + machine_line()]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("data/bench_query"), help="where the world and map are made")
    ap.add_argument("--places", type=int, default=1000, help="frames a session: the map's places")
    ap.add_argument("--queries", type=int, default=500)
    ap.add_argument("--one-core", action="store_true", help="pin the process to one core")
    ap.add_argument("--layout2", action="store_true", help="also the same map with its stored spectra hidden")
    ap.add_argument("--layout3", action="store_true", help="also the same map with its stored covariances hidden")
    ap.add_argument("--runtime", choices=("auto", "onnx", "torch"), default="auto",
                    help="the network's runtime (auto: ONNX for the shipped model)")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()
    summary = run(args)
    print(report(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")


if __name__ == "__main__":
    main()
