"""Throughput, latency p50 / p99 and RSS of ``oreos serve`` on loopback: 1,000 requests a run.

Make the 1,000-place simulated map and its queries first (data/ is ignored by git):

    .venv/bin/oreos simulate --out data/service_sim --trajectory kitti00 --sessions 2 --every 4 --frames 1000 --seed 7
    .venv/bin/oreos build-map data/service_sim/sequences/00 --every-m 0 --out data/service_map1000

then ``.venv/bin/python benchmarks/bench_service.py --docs docs/service.md``.

The server is a real ``oreos serve`` process (``--workers``, ``--queue``);
the clients are threads of this process sending the scan files of session
01 (the same drive with long-term change) as raw bytes with ``X-Filename``:

* ``closed N``: N clients, each sending its next request when its answer
  came (the latency a client sees; N > workers queues requests);
* ``open R/s``: requests sent at a fixed rate R whatever the answers (a
  fleet of robots), latency measured from each request's scheduled time
  (no coordinated omission); beyond capacity they queue, then get 503.

Latency is the client's wall time of one request (upload, queue wait,
read, localization, answer). ``localized`` counts answers with
``success``; ``within 2 m`` those within 2 m and 5 deg of the session's
ground truth. RSS is the server's, sampled every 100 requests. The machine
line gives the core count and the load average before and after (a shared
machine's load makes every number worse).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
from common import machine_line, write_between_markers

MARKERS = "<!-- bench_service:{}:begin -->", "<!-- bench_service:{}:end -->"
"""The page's table of each mode (threads, processes, and either with ``-cache-MB`` for ``--cache-mb``) lies
between these markers; the rest is left as it is."""


@dataclass
class Run:
    name: str
    latencies_ms: list[float] = field(default_factory=list)
    queue_ms: list[float] = field(default_factory=list)
    work_ms: list[float] = field(default_factory=list)
    codes: dict[int, int] = field(default_factory=dict)
    localized: int = 0
    accurate: int = 0
    wall_s: float = 0.0
    server_cpu_s: float = 0.0
    client_cpu_s: float = 0.0
    rss_mb: list[float] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, lat_ms: float, resp: httpx.Response | None, truth: np.ndarray) -> None:
        code = resp.status_code if resp is not None else -1
        with self.lock:
            self.codes[code] = self.codes.get(code, 0) + 1
            if code != 200:
                return
            self.latencies_ms.append(lat_ms)
            timing = dict(re.findall(r"(\w+);dur=([\d.]+)", resp.headers.get("server-timing", "")))
            self.queue_ms.append(float(timing.get("queue", "nan")))
            self.work_ms.append(float(timing.get("localize", "nan")))
            line = resp.json()
            if line["success"]:
                self.localized += 1
                dyaw = (line["yaw_deg"] - truth[2] + 180.0) % 360.0 - 180.0
                if np.hypot(line["x"] - truth[0], line["y"] - truth[1]) < 2.0 and abs(dyaw) < 5.0:
                    self.accurate += 1

    def row(self) -> list[str]:
        ok = len(self.latencies_ms)
        lat = np.array(self.latencies_ms) if ok else np.array([np.nan])
        rss = self.rss_mb or [float("nan")]
        return [self.name, f"{ok} / {sum(self.codes.values())}", str(self.codes.get(503, 0)),
                f"{ok / self.wall_s:.1f}", f"{np.percentile(lat, 50):.0f}", f"{np.percentile(lat, 99):.0f}",
                f"{np.nanmedian(self.queue_ms or [np.nan]):.0f} / {np.nanmedian(self.work_ms or [np.nan]):.0f}",
                f"{1e3 * self.server_cpu_s / max(ok, 1):.0f} / {1e3 * self.client_cpu_s / max(ok, 1):.0f}",
                f"{100 * self.localized / max(ok, 1):.1f}% / {100 * self.accurate / max(ok, 1):.1f}%",
                f"{rss[0]:.0f} -> {rss[-1]:.0f} (max {max(rss):.0f})"]


HEADER = ["run", "answered 200", "503", "localizations/s", "p50 ms", "p99 ms", "queue / work ms (median)",
          "CPU ms a request: server / clients", "localized / within 2 m", "server RSS MB (first -> last)"]


def family(pid: int) -> list[int]:
    """``pid`` and its descendants (the worker processes of ``--processes``)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                todo += [int(c) for c in (task / "children").read_text().split()]
            except OSError:
                pass
    return out


def rss_mb(pid: int) -> float:
    """The RSS of the server and its worker processes (shared pages counted once a process)."""
    total = 0.0
    for p in family(pid):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) / 1024
        except OSError:
            pass
    return total


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) used so far by the server and its worker processes."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for p in family(pid):
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            pass
    return total


def start_server(args: argparse.Namespace) -> tuple[subprocess.Popen[str], str, float]:
    cmd = [sys.executable, "-c", "from oreos.cli.main import app; app()", "serve", str(args.map), "--port", "0",
           "--workers", str(args.workers), "--queue", str(args.queue), "--timeout-s", "30",
           "--processes" if args.processes else "--threads",
           *(["--cache-mb", f"{args.cache_mb:g}"] if args.cache_mb is not None else []),
           *(["--preload", str(args.preload)] if args.preload else [])]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    assert proc.stderr is not None
    url = None
    for line in proc.stderr:
        m = re.search(r"on (http://[\d.]+:\d+)", line)
        if m:
            url = m[1]
            break
    if url is None:
        raise SystemExit(f"oreos serve did not start: {proc.wait()}")
    threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()  # keep draining
    while True:
        try:
            if httpx.get(url + "/health").status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None:
            raise SystemExit(f"oreos serve exited with {proc.returncode}")
        time.sleep(0.05)
    return proc, url, time.perf_counter() - t0


def run(url: str, pid: int, name: str, files: list[Path], truth: np.ndarray, requests: int,
        clients: int = 0, rate: float = 0.0) -> Run:
    """``requests`` requests, closed loop with ``clients`` threads or open loop at ``rate`` per second."""
    out = Run(name)
    counter = iter(range(requests))
    lock = threading.Lock()
    t_start = time.perf_counter()
    cpu0, ccpu0 = cpu_s(pid), time.process_time()

    def send(http: httpx.Client, i: int, t_sched: float) -> None:
        path = files[i % len(files)]
        data = path.read_bytes()
        try:
            resp = http.post("/localize", content=data, headers={"X-Filename": path.name})
        except httpx.HTTPError:
            resp = None
        out.add(1e3 * (time.perf_counter() - t_sched), resp, truth[i % len(files)])
        if (i + 1) % 100 == 0:
            with out.lock:
                out.rss_mb.append(rss_mb(pid))

    def closed() -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            while True:
                with lock:
                    i = next(counter, None)
                if i is None:
                    return
                send(http, i, time.perf_counter())

    def open_loop(worker: int, n_workers: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            for i in range(worker, requests, n_workers):
                t_sched = t_start + i / rate
                pause = t_sched - time.perf_counter()
                if pause > 0:
                    time.sleep(pause)
                send(http, i, t_sched)

    if rate > 0:  # enough senders that one slow answer never holds the schedule back
        n = 32
        threads = [threading.Thread(target=open_loop, args=(w, n)) for w in range(n)]
    else:
        threads = [threading.Thread(target=closed) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out.wall_s = time.perf_counter() - t_start
    out.server_cpu_s, out.client_cpu_s = cpu_s(pid) - cpu0, time.process_time() - ccpu0
    return out


def shutdown_time(proc: subprocess.Popen[str], url: str, files: list[Path]) -> float:
    """Seconds from SIGTERM to the process's exit while 4 clients keep sending."""
    stop = threading.Event()

    def hammer() -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            while not stop.is_set():
                try:
                    http.post("/localize", content=files[0].read_bytes(), headers={"X-Filename": files[0].name})
                except httpx.HTTPError:
                    return

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    time.sleep(1.0)
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGTERM)
    rc = proc.wait(30)
    dt = time.perf_counter() - t0
    stop.set()
    for t in threads:
        t.join()
    if rc != 0:
        print(f"warning: oreos serve exited with {rc} after SIGTERM", file=sys.stderr)
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", type=Path, default=Path("data/service_map1000"))
    ap.add_argument("--queries", type=Path, default=Path("data/service_sim/sequences/01"))
    ap.add_argument("--requests", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--queue", type=int, default=8)
    ap.add_argument("--clients", default="2,4", help="closed-loop runs: client counts")
    ap.add_argument("--rates", default="60", help="open-loop runs: requests per second")
    ap.add_argument("--processes", action="store_true", help="oreos serve --processes (else --threads)")
    ap.add_argument("--cache-mb", type=float, help="oreos serve --cache-mb (default: the localizer's, 200)")
    ap.add_argument("--preload", type=int, default=0, help="oreos serve --preload")
    ap.add_argument("--docs", type=Path, help="write the table into this Markdown page (between its markers)")
    args = ap.parse_args()

    from oreos.datasets.factory import open_dataset
    from oreos.geometry import yaw_deg_of
    from oreos.map.place_map import PlaceMap

    places = PlaceMap.read_manifest(args.map)["num_places"]
    ds = open_dataset(args.queries)
    files = [Path(p) for p in ds.paths]
    truth = np.array([[T[0, 3], T[1, 3], yaw_deg_of(T)] for T in ds.poses])
    load_before = os.getloadavg()
    proc, url, ready_s = start_server(args)
    rss_ready = rss_mb(proc.pid)
    runs = []
    try:
        warm = run(url, proc.pid, "warm-up", files, truth, 40, clients=args.workers)
        del warm
        for c in [int(x) for x in args.clients.split(",") if x]:
            runs.append(run(url, proc.pid, f"closed, {c} clients", files, truth, args.requests, clients=c))
            print(" | ".join(runs[-1].row()), flush=True)
        for r in [float(x) for x in args.rates.split(",") if x]:
            runs.append(run(url, proc.pid, f"open, {r:g}/s", files, truth, args.requests, rate=r))
            print(" | ".join(runs[-1].row()), flush=True)
        stop_s = shutdown_time(proc, url, files)
    finally:
        if proc.poll() is None:
            proc.kill()
    load_after = os.getloadavg()

    cmd = "python benchmarks/bench_service.py " + " ".join(sys.argv[1:])
    lines = [
        f"`oreos serve {'--processes' if args.processes else '--threads'}"
        f"{f' --cache-mb {args.cache_mb:g}' if args.cache_mb is not None else ''}"
        f"{f' --preload {args.preload}' if args.preload else ''}` with {args.workers} workers, "
        f"queue {args.queue}, on a {places:,}-place simulated HDL-64E map "
        f"(`{args.map}`); {args.requests:,} requests a run, scans of `{args.queries}` (about 120k points, "
        "2 MB each) as raw bytes on loopback.",
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
        *("| " + " | ".join(r.row()) + " |" for r in runs),
        "",
        f"- start to ready (process start, imports, model, map, {args.preload} places prepared): "
        f"{ready_s:.1f} s; server RSS when ready {rss_ready:.0f} MB",
        f"- SIGTERM to exit under load (4 clients sending): {stop_s:.2f} s",
        f"- {machine_line()}; load average (1, 5, 15 min) before {', '.join(f'{x:.2f}' for x in load_before)}, "
        f"after {', '.join(f'{x:.2f}' for x in load_after)}",
        f"- command: `{cmd}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})",
    ]
    text = "\n".join(lines)
    print(text)
    if args.docs:
        mode = ("processes" if args.processes else "threads") + (f"-cache-{args.cache_mb:g}" if args.cache_mb else "")
        write_between_markers(args.docs, *(m.format(mode) for m in MARKERS), text)


if __name__ == "__main__":
    main()
