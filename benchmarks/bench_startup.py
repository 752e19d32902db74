"""Start-up: process start to the first localization result, ONNX runtime against torch, maps of 10..10^6 places.

    .venv/bin/python benchmarks/bench_startup.py                          # make the maps (once), then measure
    .venv/bin/python benchmarks/bench_startup.py --sizes 10,1000 --repeats 3 --imports

Each measured run is a fresh process (issue 25's start-up): ``oreos localize MAP SCAN --json`` (``cli``) or
``oreos.Localizer.load(MAP).localize(oreos.read_scan(SCAN))`` (``api``), timed from the spawn to its first
result line on stdout (``first``) and to its exit (``exit``), with the child's CPU time and peak RSS,
measured (CPU from ``os.wait4``'s rusage of that child; peak RSS from its own ``VmHWM``, see :class:`_PeakRss`;
the largest over the runs is reported). Each configuration gets ``--warmup`` untimed runs first (the page cache warm, as for a
service restarted on the same machine), then ``--repeats`` timed ones: median and p90. ``torch`` is the
same run with ``OREOS_RUNTIME=torch`` (the model in torch, as before issue 25). The machine's load averages
(1, 5, 15 min, ``os.getloadavg``) at the start and end of the measurements (after the maps are made) and of
each configuration, and its cores, are printed with the table: on a shared machine the wall times are only
comparable within one run.

The maps (``--dir``, made once and kept): the real places are the shipped oreos-eq's map of KITTI 00
frames 0, 2, 4, 15, 94, 198 (``../shared/data``; without it, a small simulated drive), the query is KITTI
00 frame 1 (about 1 m from place 0). A map of N places holds those real places and N - n synthetic ones
(**synthetic descriptors, only for the size**): random unit ``v``, poses on a far-away grid, all sharing
one decoy scan (random ``w``, a tiny random cloud), so that they are searched but never verified. From
50,000 places the map has its saved IVF index (``index="auto"``), as a real map of that size would; making
the 10^6-place map trains that index once, which takes long on a small machine (``--sizes`` without 1000000
leaves it out).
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
KITTI00 = ROOT.parent / "shared" / "data" / "kitti" / "sequences" / "00"
REAL_FRAMES = "0,2,4,15,94,198"
QUERY_FRAME = 1
API = ("import sys, json, oreos; loc = oreos.Localizer.load(sys.argv[1]); r = loc.localize(oreos.read_scan(sys.argv[2]));"
       " print(json.dumps(r.to_json_dict(sys.argv[2])), flush=True)")
CLI = "import sys; from oreos.cli.main import app; sys.argv[0] = 'oreos'; app()"


def loads() -> list[float]:
    """The load averages over 1, 5 and 15 minutes."""
    return [round(x, 2) for x in os.getloadavg()]


def loads_text(x: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in x)


# --------------------------------------------------------------------------- the maps
def real_map(d: Path) -> tuple[Path, Path]:
    """The map of the real places and the query scan (KITTI 00, else simulated)."""
    from oreos.datasets.factory import open_dataset
    from oreos.map.place_map import PlaceMap
    from oreos.models.loading import load_inference_model

    out = d / "map_real"
    if KITTI00.is_dir():
        data, query = KITTI00, KITTI00 / "velodyne" / f"{QUERY_FRAME:06d}.bin"
    else:  # a fresh clone has no ../shared: a short simulated drive instead
        data = d / "sim" / "sequences" / "00"
        if not data.is_dir():
            subprocess.run([sys.executable, "-c", CLI, "simulate", "--out", str(d / "sim"), "--sessions", "1",
                            "--every", "4", "--frames", "40", "--seed", "7"], check=True)
        query = sorted((data / "velodyne").glob("*.bin"))[1]
    if not (out / "manifest.json").is_file():
        frames = REAL_FRAMES if KITTI00.is_dir() else "0-39:4"
        PlaceMap.build(open_dataset(data), load_inference_model(), frames=frames, every_m=0).save(out)
    return out, query


def sized_map(real: Path, n: int, d: Path) -> Path:
    """A map of ``n`` places: the real ones, then synthetic places sharing one decoy scan (see the docstring)."""
    from oreos.map.place_map import PlaceMap

    out = d / f"map_{n}"
    if (out / "manifest.json").is_file() or n <= 0:
        return out
    pm = PlaceMap.load(real)
    k = len(pm)
    if n <= k:
        return real
    g = np.random.default_rng(n)
    m = n - k
    v_syn = g.standard_normal((m, pm.v.shape[1])).astype(np.float32)
    v_syn /= np.linalg.norm(v_syn, axis=1, keepdims=True)
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    poses[:k] = np.asarray(pm.poses)
    grid = np.arange(m)
    poses[k:, 0, 3] = 10_000.0 + 20.0 * (grid % 1000)
    poses[k:, 1, 3] = 10_000.0 + 20.0 * (grid // 1000)
    w_real = np.asarray(pm.w)
    decoy_w = g.standard_normal((1, *w_real.shape[1:])).astype(np.float32)
    decoy_w -= decoy_w.mean(axis=-1, keepdims=True)
    decoy_w /= np.linalg.norm(decoy_w)
    offsets = np.asarray(pm.cloud_offsets)
    decoy_cloud = g.integers(-2000, 2000, (64, 3)).astype(np.int16)
    big = PlaceMap(
        sensor=pm.sensor, model=pm.model, poses=poses,
        frame_ids=np.r_[np.asarray(pm.frame_ids), 1_000_000 + grid].astype(np.int64),
        v=np.concatenate([np.asarray(pm.v), v_syn]), w=np.concatenate([w_real, decoy_w.astype(np.float16)]),
        cloud_offsets=np.r_[offsets, offsets[-1] + len(decoy_cloud)].astype(np.int64),
        cloud_cm=np.concatenate([np.asarray(pm.cloud_cm), decoy_cloud]), cloud_voxel_m=pm.cloud_voxel_m,
        info={**{key: val for key, val in pm.info.items() if key != "path"}, "synthetic_places": m},
        place_scan=np.r_[np.arange(k), np.full(m, k)].astype(np.int64),
    )
    t0 = time.perf_counter()
    big.save(out)
    print(f"made {out}: {n:,} places ({m:,} synthetic) in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


# --------------------------------------------------------------------------- one run
class _PeakRss:
    """The child's own peak resident memory: ``VmHWM`` of ``/proc/PID/status``, read every 5 ms while it runs.

    Not ``wait4``'s ``ru_maxrss``: Linux keeps the largest RSS a process held across ``exec``, and the child is
    forked (vforked) from this benchmark, so its ``ru_maxrss`` is at least this process's (321 MB for every row
    once a 10^5-place map was made here). ``VmHWM`` is the child's own memory; the last 5 ms before it exits
    are not seen.
    """

    def __init__(self, pid: int) -> None:
        import threading

        self.mb, self._path, self._done = 0.0, f"/proc/{pid}/status", threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._done.is_set():
            try:
                with open(self._path) as fh:
                    for row in fh:
                        if row.startswith("VmHWM:"):
                            self.mb = max(self.mb, int(row.split()[1]) / 1024)
            except (OSError, ValueError, IndexError):
                pass  # not started yet, or exiting
            self._done.wait(0.005)

    def stop(self) -> None:
        self._done.set()
        self._thread.join()


def run_once(mode: str, runtime: str, map_dir: Path, scan: Path) -> dict[str, float | bool]:
    """A fresh process: seconds to its first stdout line and to its exit, its CPU seconds and peak RSS (MB)."""
    code = CLI if mode == "cli" else API
    args = [sys.executable, "-c", code, *(["localize"] if mode == "cli" else []), str(map_dir), str(scan),
            *(["--json"] if mode == "cli" else [])]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    env.pop("OREOS_RUNTIME", None)
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # compiled modules, as an installed package has (the warm-up writes them)
    if runtime == "torch":
        env["OREOS_RUNTIME"] = "torch"
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, text=True)
    peak = _PeakRss(proc.pid)
    line = proc.stdout.readline()
    first = time.perf_counter() - t0
    rest = proc.stdout.read()
    peak.stop()
    _, status, usage = os.wait4(proc.pid, 0)
    exit_s = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    del rest
    ok = bool(line) and bool(json.loads(line).get("success"))
    return {"first_s": first, "exit_s": exit_s, "cpu_s": usage.ru_utime + usage.ru_stime,
            "rss_mb": peak.mb, "success": ok}


def measure(mode: str, runtime: str, map_dir: Path, scan: Path, repeats: int, warmup: int) -> dict[str, object]:
    load_start = loads()
    for _ in range(warmup):
        run_once(mode, runtime, map_dir, scan)
    runs = [run_once(mode, runtime, map_dir, scan) for _ in range(repeats)]
    first = [float(r["first_s"]) for r in runs]
    return {"mode": mode, "runtime": runtime, "median_first_s": statistics.median(first),
            "p90_first_s": float(np.percentile(first, 90)),
            "median_exit_s": statistics.median(float(r["exit_s"]) for r in runs),
            "median_cpu_s": statistics.median(float(r["cpu_s"]) for r in runs),
            "max_rss_mb": max(float(r["rss_mb"]) for r in runs), "all_success": all(r["success"] for r in runs),
            "load_start": load_start, "load_end": loads(), "runs": runs}


def top_imports(map_dir: Path, scan: Path, runtime: str, n: int = 15) -> list[tuple[str, float]]:
    """The slowest top-level imports (cumulative ms, ``-X importtime``) of one ``oreos localize`` run."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), OREOS_RUNTIME=runtime)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    r = subprocess.run([sys.executable, "-X", "importtime", "-c", CLI, "localize", str(map_dir), str(scan), "--json"],
                       capture_output=True, text=True, env=env)
    rows = []
    for line in r.stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( *)(\S+)", line)
        if m and len(m.group(2)) <= 1:
            rows.append((m.group(3), int(m.group(1)) / 1e3))
    return sorted(rows, key=lambda x: -x[1])[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dir", type=Path, default=ROOT / "out" / "startup")
    ap.add_argument("--sizes", default="10,10000,100000,1000000", help="Places of the maps (10 or fewer: the real map).")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--modes", default="cli,api")
    ap.add_argument("--runtimes", default="onnx,torch")
    ap.add_argument("--imports", action="store_true", help="Also list the slowest imports of one CLI run per runtime.")
    args = ap.parse_args()
    args.dir.mkdir(parents=True, exist_ok=True)
    real, scan = real_map(args.dir)
    maps = {int(s): sized_map(real, int(s), args.dir) for s in args.sizes.split(",")}
    start = {"load": loads(), "cores": os.cpu_count(), "utc": time.strftime("%Y-%m-%d %H:%M:%SZ", time.gmtime())}
    rows = []
    for n, map_dir in maps.items():
        for mode in args.modes.split(","):
            for runtime in args.runtimes.split(","):
                row = {"places": n, **measure(mode, runtime, map_dir, scan, args.repeats, args.warmup)}
                rows.append(row)
                print(f"{n:>9,} places {mode} {runtime:5}: first result median {row['median_first_s']:.2f} s, "
                      f"p90 {row['p90_first_s']:.2f} s, exit {row['median_exit_s']:.2f} s, CPU {row['median_cpu_s']:.2f} s, "
                      f"max RSS {row['max_rss_mb']:.0f} MB{'' if row['all_success'] else ', NOT LOCALIZED'} "
                      f"(load {loads_text(row['load_start'])} -> {loads_text(row['load_end'])})", flush=True)
    end = {"load": loads(), "utc": time.strftime("%Y-%m-%d %H:%M:%SZ", time.gmtime())}
    imports = {rt: top_imports(maps[max(maps)], scan, rt) for rt in args.runtimes.split(",")} if args.imports else {}
    result = {"start": start, "end": end, "scan": str(scan), "repeats": args.repeats, "warmup": args.warmup,
              "rows": rows, "imports": imports}
    (args.dir / "startup.json").write_text(json.dumps(result, indent=1))
    print("\n| places | run | runtime | first result median (s) | p90 (s) | exit (s) | CPU (s) | peak RSS (MB) "
          "| load at start, end (1 min) |")
    print("|---:|---|---|---:|---:|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['places']:,} | {r['mode']} | {r['runtime']} | {r['median_first_s']:.2f} | {r['p90_first_s']:.2f} | "
              f"{r['median_exit_s']:.2f} | {r['median_cpu_s']:.2f} | {r['max_rss_mb']:.0f} | "
              f"{r['load_start'][0]:.2f}, {r['load_end'][0]:.2f} |")
    print(f"\n{start['cores']} cores; load average (1, 5, 15 min) {loads_text(start['load'])} at start ({start['utc']}), "
          f"{loads_text(end['load'])} at end ({end['utc']}); {args.warmup} warm-up + {args.repeats} timed runs each; "
          f"peak RSS measured (the child's own VmHWM); query {scan}")
    for rt, top in imports.items():
        print(f"\nslowest top-level imports, oreos localize ({rt}, {max(maps):,} places): "
              + ", ".join(f"{name} {ms:.0f} ms" for name, ms in top))
    print(f"wrote {args.dir / 'startup.json'}")


if __name__ == "__main__":
    main()
