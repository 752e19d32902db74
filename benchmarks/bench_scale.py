"""Maps that scale: disk, start-up, memory, search and localization from 10^3 to 10^6 places.

Needs the 1,000-place simulated map and its second session (``data/`` is ignored by git)::

    .venv/bin/oreos simulate --out data/service_sim --trajectory kitti00 --sessions 2 --every 4 --frames 1000 --seed 7
    .venv/bin/oreos build-map data/service_sim/sequences/00 --every-m 0 --out data/service_map1000

Then, in this order (each step writes JSON under ``--dir``, default ``out/scale``; ``--weights FILE``
when the shipped weights changed since the map was built)::

    .venv/bin/python benchmarks/bench_scale.py real      # localization on the real map, session 01 as queries
    .venv/bin/python benchmarks/bench_scale.py make      # the tiled maps of 10^3..10^6 places, and query descriptors
    .venv/bin/python benchmarks/bench_scale.py run       # each map in a fresh process: start-up, RSS, search, queries
    .venv/bin/python benchmarks/bench_scale.py report    # the tables into docs/scale.md (between its markers)

* **real**: ``Localizer.load`` of the real map, then every ``--every``-th scan of
  session 01 (a second drive of the same route, another day: changed
  world) localized in driving order; a success is *right* when within 2 m and
  5 deg of the ground truth. Latency median / p90 / max, ICP tries, RSS.
* **make**: maps of N places built from the real one without describing a
  scan: tile t holds the 1,000 real places moved by (t mod 32, t div 32) x 10 km
  with their ``v`` turned by a random rotation R_t (tile 0: none), so that
  every place is distinct and search is as hard in every tile. Up to 10^5
  places every place stores its own ``w`` and cloud (copies); the 10^6 map
  shares the 1,000 real scans between tiles (``place_scan``), since 10^6 own
  clouds (about 51 GB) do not fit this disk: its disk size is not a real
  10^6 map's (the table says so and gives the real bytes per place).
* **run**: per map, a fresh process: ``Localizer.load`` time and RSS, descriptor
  search time for revisit queries (real session-01 descriptors turned by the
  R_t of a random tile) and recall@1 of the map's index against exact search,
  then ``--queries`` localizations of session-01 scans (they match tile 0)
  and the RSS after them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIZES = (1_000, 10_000, 100_000, 1_000_000)
SHARED_FROM = 1_000_000
"""From this many places the tiled map shares the real scans instead of copying them."""


def status_mb() -> dict[str, float]:
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssFile", "VmHWM"):
            out[key] = int(val.split()[0]) / 1024
    return out


def load_line() -> str:
    return f"load average {os.getloadavg()[0]:.2f} / {os.getloadavg()[1]:.2f} (1 / 5 min), {os.cpu_count()} cores"


def rotation(t: int, dim: int) -> np.ndarray:
    if t == 0:
        return np.eye(dim, dtype=np.float32)
    q, r = np.linalg.qr(np.random.default_rng(1000 + t).standard_normal((dim, dim)))
    return (q * np.sign(np.diag(r))).astype(np.float32)


def pct(x: list[float], p: float) -> float:
    return float(np.percentile(np.asarray(x), p)) if x else float("nan")


# --------------------------------------------------------------------------- real
def cmd_real(args: argparse.Namespace) -> None:
    import torch

    from oreos.datasets.factory import open_dataset
    from oreos.geometry import wrap_deg, yaw_deg_of
    from oreos.localization.localizer import Localizer, LocalizerConfig

    torch.set_num_threads(1)
    ds = open_dataset(args.queries)
    t0 = time.perf_counter()
    cfg = LocalizerConfig(**json.loads(args.config)) if args.config else LocalizerConfig()
    loc = Localizer.load(args.map, config=cfg, weights=args.weights)
    start_s = time.perf_counter() - t0
    rss_start = status_mb()
    rows = []
    for pos in range(0, len(ds), args.every):
        pts = ds.read_points(pos)
        res = loc.localize(pts)
        gt = ds.poses[pos]
        row = {"pos": pos, "success": res.success, "status": res.status, "tries": res.icp_tries,
               "ms": res.timings_ms, "fitness": res.fitness,
               "conf": [c.yaw_confidence for c in res.candidates], "cand_fit": [c.fitness for c in res.candidates]}
        if res.success:
            row["err_m"] = float(np.hypot(res.x_m - gt[0, 3], res.y_m - gt[1, 3]))
            row["err_deg"] = abs(float(wrap_deg(res.yaw_deg - yaw_deg_of(gt))))
        rows.append(row)
    total = [r["ms"]["total"] for r in rows]
    ok = [r for r in rows if r["success"]]
    wrong = [r for r in ok if r["err_m"] > 2.0 or r["err_deg"] > 5.0]
    summary = {"map": str(args.map), "queries": len(rows), "config": args.config or "default",
               "start_s": start_s, "rss_start_mb": rss_start, "rss_end_mb": status_mb(),
               "cache_mb": loc.cache_bytes / 1e6, "cached_places": len(loc._targets),
               "median_ms": statistics.median(total), "p90_ms": pct(total, 90), "max_ms": max(total),
               "stage_median_ms": {s: statistics.median(r["ms"].get(s, 0.0) for r in rows)
                                   for s in ("project", "describe", "search", "yaw", "icp")},
               "localized": len(ok), "wrong": len(wrong), "tries_mean": float(np.mean([r["tries"] for r in rows])),
               "tries_max": max(r["tries"] for r in rows), "load": load_line(), "utc": time.strftime("%H:%M:%SZ", time.gmtime())}
    out = Path(args.dir) / (args.name or "real")
    out.parent.mkdir(parents=True, exist_ok=True)
    Path(f"{out}.json").write_text(json.dumps({"summary": summary, "rows": rows}, indent=1))
    print(json.dumps(summary, indent=1))


# --------------------------------------------------------------------------- make
def cmd_make(args: argparse.Namespace) -> None:
    import torch

    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import Localizer
    from oreos.map.index import DescriptorIndex
    from oreos.map.ops import Part, compose
    from oreos.map.place_map import PlaceMap

    torch.set_num_threads(1)
    real = PlaceMap.load(args.map)
    d = Path(args.dir)
    d.mkdir(parents=True, exist_ok=True)
    qv = d / "query_v.npy"
    if not qv.is_file():  # real revisit descriptors: session 01's scans described by the map's model
        loc = Localizer.load(args.map, weights=args.weights)
        ds = open_dataset(args.queries)
        from oreos.map.place_map import describe_images, scan_to_input

        vs = [describe_images(loc.model, scan_to_input(ds.read_points(p), real.sensor,
                                                       float(loc.model.config.max_range_m))[None])[0][0]
              for p in range(0, len(ds), max(1, len(ds) // args.search_queries))]
        np.save(qv, np.stack(vs).astype(np.float32))
    n_real = len(real)
    for n in [int(x) for x in args.sizes.split(",")]:
        out = d / f"map_{n}"
        if (out / "manifest.json").is_file():
            print(f"{out}: exists, kept")
            continue
        tiles = n // n_real
        t0 = time.perf_counter()
        v_real = np.asarray(real.v)
        poses_real = np.asarray(real.poses)

        src = _tiled_source(real, tiles, v_real, poses_real, shared=n >= SHARED_FROM)
        parts = [Part(src, np.arange(n, dtype=np.int64), {t: t for t in range(tiles)})]
        sessions = [{"id": t, "name": f"tile {t}", "num_places": n_real} for t in range(tiles)]
        compose(out, parts, sessions, index=lambda v: DescriptorIndex(v, "auto"),
                info={**{k: v for k, v in real.info.items() if k != "path"}, "tiled_from": str(args.map), "tiles": tiles})
        size = sum(p.stat().st_size for p in out.iterdir())
        print(f"{out}: {n:,} places, {size / 1e9:.2f} GB, written in {time.perf_counter() - t0:.0f} s ({load_line()})")


def _tiled_source(real, tiles: int, v_real: np.ndarray, poses_real: np.ndarray, shared: bool):
    """An object with the PlaceMap attributes :func:`oreos.map.ops.compose` reads, for ``tiles`` tiles."""
    from types import SimpleNamespace

    n_real = len(real)
    n = tiles * n_real
    dim = v_real.shape[1]

    class TileRows:
        def __init__(self, make, shape):
            self.make, self.shape = make, shape

        def __len__(self):
            return self.shape[0]

        def __getitem__(self, key):
            if isinstance(key, slice):
                rows = np.arange(*key.indices(self.shape[0]))
            else:
                rows = np.asarray(key)
            out = []
            for t in np.unique(rows // n_real):
                sel = rows[rows // n_real == t] % n_real
                out.append(self.make(int(t), sel))
            return np.concatenate(out)

    def poses(t, sel):
        p = poses_real[sel].copy()
        p[:, 0, 3] += 10_000.0 * (t % 32)
        p[:, 1, 3] += 10_000.0 * (t // 32)
        return p

    offs = np.asarray(real.cloud_offsets)
    if shared:
        scans = n_real
        w, cloud_offsets, cloud_cm = real.w, offs, real.cloud_cm
        place_scan = np.tile(np.arange(n_real), tiles)
    else:
        scans = n
        w = TileRows(lambda t, sel: np.asarray(real.w[sel]), (n, *real.w.shape[1:]))
        m = int(offs[-1])
        cloud_offsets = np.r_[0, (np.arange(tiles)[:, None] * m + offs[None, 1:]).ravel()].astype(np.int64)
        cloud_cm = TiledCloud(real.cloud_cm, m, tiles)
        place_scan = None
    src = SimpleNamespace(
        model=real.model, sensor=real.sensor, cloud_voxel_m=real.cloud_voxel_m, path=None,
        poses=TileRows(poses, (n, 4, 4)),
        frame_ids=TileRows(lambda t, sel: np.asarray(real.frame_ids[sel]) + 100_000 * t, (n,)),
        v=TileRows(lambda t, sel: v_real[sel] @ rotation(t, dim).T, (n, dim)),
        w=w, cloud_offsets=cloud_offsets, cloud_cm=cloud_cm,
        sessions=[], scan_of=lambda p: p if place_scan is None else place_scan[p],
        session_ids=lambda: np.repeat(np.arange(tiles, dtype=np.int32), n_real),
    )
    del scans
    return src


class TiledCloud:
    """The real map's cloud points repeated ``tiles`` times (slices only)."""

    def __init__(self, cloud_cm, m: int, tiles: int) -> None:
        self.cloud_cm, self.m, self.shape = cloud_cm, m, (m * tiles, 3)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key: slice) -> np.ndarray:
        a, b, _ = key.indices(self.shape[0])
        out = []
        while a < b:
            t, r = divmod(a, self.m)
            e = min(b, (t + 1) * self.m)
            out.append(np.asarray(self.cloud_cm[r:r + (e - a)]))
            a = e
        return np.concatenate(out) if out else np.zeros((0, 3), np.int16)


# --------------------------------------------------------------------------- run
def cmd_child(args: argparse.Namespace) -> None:
    """One map in this (fresh) process; prints one JSON line."""
    t_imp = time.perf_counter()
    import torch

    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import Localizer
    from oreos.map.index import DescriptorIndex

    torch.set_num_threads(1)
    import_s = time.perf_counter() - t_imp
    rss_imports = status_mb()
    t0 = time.perf_counter()
    loc = Localizer.load(args.map, weights=args.weights)
    start_s = time.perf_counter() - t0
    rss_start = status_mb()
    pm = loc.map
    n = len(pm)
    tiles = max(1, n // 1000)
    qv = np.load(Path(args.dir) / "query_v.npy")
    g = np.random.default_rng(0)
    tq = g.integers(0, tiles, len(qv))
    dim = qv.shape[1]
    rot = {int(t): rotation(int(t), dim) for t in np.unique(tq)}
    queries = np.stack([rot[int(t)] @ q for q, t in zip(qv, tq)]).astype(np.float32)
    index = loc._index
    for q in queries[:5]:
        index.search(q, 50)
    times = []
    for q in queries:
        t1 = time.perf_counter()
        index.search(q, 50)
        times.append(1e3 * (time.perf_counter() - t1))
    ds = open_dataset(args.queries)
    lat, ok = [], 0
    step = max(1, len(ds) // args.queries_n)
    stages: dict[str, list[float]] = {s: [] for s in ("project", "describe", "search", "yaw", "icp")}
    for pos in list(range(0, len(ds), step))[: args.queries_n]:
        res = loc.localize(ds.read_points(pos))
        lat.append(res.timings_ms["total"])
        for s in stages:
            stages[s].append(res.timings_ms.get(s, 0.0))
        ok += bool(res.success)
    rss_end = status_mb()  # before the exact search of the recall check below (a benchmark's cost, not the map's)
    recall, sweep = None, []
    if index.kind != "exact":
        import faiss

        exact = DescriptorIndex(pm.v, "exact")
        sub = queries[: args.recall_queries]
        e = np.concatenate([exact.search(sub[i:i + 8], 1)[0] for i in range(0, len(sub), 8)])
        a, _ = index.search(sub, 1)
        recall = float((a[:, 0] == e[:, 0]).mean())
        ivf = faiss.extract_index_ivf(index._faiss)
        saved = ivf.nprobe
        for nprobe in (16, 32, 64, 128):
            ivf.nprobe = nprobe
            a, _ = index.search(sub, 1)
            ts = []
            for q in sub:
                t1 = time.perf_counter()
                index.search(q, 50)
                ts.append(1e3 * (time.perf_counter() - t1))
            sweep.append({"nprobe": nprobe, "recall_at_1": float((a[:, 0] == e[:, 0]).mean()),
                          "search_median_ms": statistics.median(ts)})
        ivf.nprobe = saved
        del exact
    print(json.dumps({
        "places": n, "disk_bytes": sum(p.stat().st_size for p in Path(args.map).iterdir()),
        "shared_scans": pm.place_scan is not None, "index": index.describe(), "import_s": import_s,
        "start_s": start_s, "rss_imports_mb": rss_imports, "rss_start_mb": rss_start, "rss_end_mb": rss_end,
        "stage_median_ms": {s: statistics.median(v) for s, v in stages.items()},
        "search_median_ms": statistics.median(times), "search_p90_ms": pct(times, 90), "recall_at_1": recall,
        "nprobe_sweep": sweep, "queries": len(lat), "localized": ok, "median_ms": statistics.median(lat), "p90_ms": pct(lat, 90),
        "cache_mb": loc.cache_bytes / 1e6, "load": load_line(), "utc": time.strftime("%H:%M:%SZ", time.gmtime()),
    }))


def cmd_run(args: argparse.Namespace) -> None:
    d = Path(args.dir)
    results = []
    for n in [int(x) for x in args.sizes.split(",")]:
        cmd = [sys.executable, __file__, "child", "--map", str(d / f"map_{n}"), "--dir", str(d),
               "--queries", str(args.queries), "--queries-n", str(args.queries_n),
               "--recall-queries", str(args.recall_queries)] + (["--weights", str(args.weights)] if args.weights else [])
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            print(proc.stderr[-3000:])
            raise SystemExit(proc.returncode)
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        print(json.dumps(results[-1]))
        (d / "scale.json").write_text(json.dumps(results, indent=1))


# --------------------------------------------------------------------------- report
BEGIN, END = "<!-- bench_scale: begin -->", "<!-- bench_scale: end -->"


def cmd_report(args: argparse.Namespace) -> None:
    d = Path(args.dir)
    scale = json.loads((d / "scale.json").read_text())
    real_runs = sorted(d.glob("real*.json"))
    real_bytes = None
    lines = ["| places | disk | bytes / place | start-up (`Localizer.load`) | RSS after start-up | RSS after queries "
             "(anon + file) | search median / p90 | index | recall@1 vs exact | localize median / p90 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in scale:
        bpp = r["disk_bytes"] / r["places"]
        if r["places"] == 1000:
            real_bytes = bpp
        disk = f"{r['disk_bytes'] / 1e9:.2f} GB" + (" (1,000 scans shared: not a real map's size)"
                                                   if r["shared_scans"] else "")
        end = r["rss_end_mb"]
        recall = "-" if r["recall_at_1"] is None else f"{r['recall_at_1']:.3f}"
        lines.append(
            f"| {r['places']:,} | {disk} | {bpp / 1e3:.1f} kB | {r['start_s'] * 1e3:.0f} ms | "
            f"{r['rss_start_mb']['VmRSS']:.0f} MB | {end['VmRSS']:.0f} MB ({end['RssAnon']:.0f} + {end['RssFile']:.0f}) | "
            f"{r['search_median_ms']:.2f} / {r['search_p90_ms']:.2f} ms | {r['index']} | "
            f"{recall} | "
            f"{r['median_ms']:.1f} / {r['p90_ms']:.1f} ms ({r['localized']}/{r['queries']} localized) |")
    lines += ["", "Localization stages, median ms (project / describe / search incl. re-ranking / yaw / icp incl. "
              "preparing the candidate's cloud):", "", "| places | stages |", "|---|---|"]
    for r in scale:
        st = r.get("stage_median_ms", {})
        lines.append(f"| {r['places']:,} | " + " / ".join(f"{st.get(k, float('nan')):.1f}" for k in
                                                         ("project", "describe", "search", "yaw", "icp")) + " |")
    for r in scale:
        if r.get("nprobe_sweep"):
            lines += ["", f"IVF at {r['places']:,} places, {args.recall_queries} revisit queries, recall@1 against "
                      "exact search and search time (k = 50) by lists probed:", "",
                      "| nprobe | recall@1 | search median |", "|---|---|---|"]
            lines += [f"| {x['nprobe']} | {x['recall_at_1']:.3f} | {x['search_median_ms']:.2f} ms |"
                      for x in r["nprobe_sweep"]]
    loads = sorted({r["load"] for r in scale})
    lines += ["", f"Machine load during the runs: {'; '.join(loads)}. Imports (torch, oreos) before "
              f"`Localizer.load`: {scale[0]['import_s']:.1f} s, RSS {scale[0]['rss_imports_mb']['VmRSS']:.0f} MB."]
    if real_bytes:
        lines.append(f"A map that stores every place's own scan takes {real_bytes / 1e3:.1f} kB a place: "
                     f"{real_bytes * 1e6 / 1e9:.0f} GB at 10^6 places.")
    lines += ["", "Localization on the real 1,000-place map (session 01 as queries, driving order):", "",
              "| run | config | queries | localized | wrong | median | p90 | p90 / median | max | ICP tries mean / max | "
              "stages (median ms) | start-up | RSS end | cache | load |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in real_runs:
        s = json.loads(p.read_text())["summary"]
        lines.append(f"| {p.stem} | `{s['config']}` | {s['queries']} | {s['localized']} | {s['wrong']} | "
                     f"{s['median_ms']:.1f} ms | {s['p90_ms']:.1f} ms | {s['p90_ms'] / s['median_ms']:.2f} | "
                     f"{s['max_ms']:.0f} ms | {s['tries_mean']:.2f} / {s['tries_max']} | "
                     f"{' / '.join(f'{v:.1f}' for v in s['stage_median_ms'].values())} | {s['start_s'] * 1e3:.0f} ms | "
                     f"{s['rss_end_mb']['VmRSS']:.0f} MB | {s['cache_mb']:.0f} MB | {s['load']} |")
    block = "\n".join([BEGIN, *lines, END])
    doc = Path(args.doc)
    text = doc.read_text() if doc.is_file() else ""
    text = re.sub(re.escape(BEGIN) + ".*?" + re.escape(END), lambda _: block, text, flags=re.S) if BEGIN in text \
        else text + "\n" + block + "\n"
    doc.write_text(text)
    print(block)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("step", choices=["real", "make", "run", "child", "report"])
    ap.add_argument("--map", type=Path, default=ROOT / "data" / "service_map1000")
    ap.add_argument("--queries", type=Path, default=ROOT / "data" / "service_sim" / "sequences" / "01")
    ap.add_argument("--dir", type=Path, default=ROOT / "out" / "scale")
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--every", type=int, default=1, help="real: every n-th query scan")
    ap.add_argument("--config", default="", help="real: LocalizerConfig fields as JSON")
    ap.add_argument("--name", default="", help="real: result name (real*.json)")
    ap.add_argument("--search-queries", type=int, default=1000)
    ap.add_argument("--recall-queries", type=int, default=200)
    ap.add_argument("--queries-n", type=int, default=1000, help="run: localizations per map")
    ap.add_argument("--weights", type=Path, default=None,
                    help="the weights the map was built with, if the shipped ones changed since")
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "scale.md")
    args = ap.parse_args()
    {"real": cmd_real, "make": cmd_make, "run": cmd_run, "child": cmd_child, "report": cmd_report}[args.step](args)


if __name__ == "__main__":
    main()
