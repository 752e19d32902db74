"""Where one ``oreos serve`` request's CPU goes, in-process (no HTTP): payload read, localization by stage, JSON.

Same map and queries as ``benchmarks/bench_service.py`` (its docstring says how to make them), then
``.venv/bin/python benchmarks/profile_service.py [--cache-mb 2000 --preload 1000]``. Each query's bytes go
through the service's own path: :meth:`ScratchDir.read` (written to /dev/shm, read by ``read_scan``),
:meth:`Localizer.localize` (torch at one thread, as a worker), :func:`oreos.localization.result_line.result_line`
and ``json.dumps``. CPU is this thread's (``time.thread_time``) for the read and the JSON, the process's for the localization (its
helper threads prepare map places), by stage from ``LocalizationResult.cpu_ms``; medians after 20 warm-up
queries. The HTTP layer alone (uvicorn + the app's body reading, 2 MB raw body) measured 3-3.5 ms server CPU
a request on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from common import machine_line, write_between_markers


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", type=Path, default=Path("data/service_map1000"))
    ap.add_argument("--queries", type=Path, default=Path("data/service_sim/sequences/01"))
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--cache-mb", type=float)
    ap.add_argument("--preload", type=int, default=0)
    ap.add_argument("--docs", type=Path, help="write the table into this page, between its profile_service markers")
    args = ap.parse_args()

    import torch

    from oreos.service.config import ServiceConfig
    from oreos.localization.result_line import result_line
    from oreos.service.payload import ScanPayload, ScratchDir

    torch.set_num_threads(1)
    from oreos.localization.localizer import Localizer

    cfg = ServiceConfig(map_dir=args.map, cache_mb=args.cache_mb, preload=args.preload)
    loc = Localizer.load(args.map, config=cfg.localizer_config())
    files = sorted((args.queries / "velodyne").glob("*.bin"))[: args.n]
    scratch = ScratchDir()
    cpu: dict[str, list[float]] = {"read payload": [], "localize (process)": [], "JSON": []}
    for i, f in enumerate(files):
        payload = ScanPayload(f.name, f.read_bytes())
        t = time.thread_time()
        points = scratch.read(payload)
        cpu["read payload"].append(time.thread_time() - t)
        t = time.process_time()
        res = loc.localize(points)
        cpu["localize (process)"].append(time.process_time() - t)
        t = time.thread_time()
        json.dumps(result_line(res, f.name))
        cpu["JSON"].append(time.thread_time() - t)
        if i >= 20:
            for stage, ms in res.cpu_ms.items():
                cpu.setdefault(f"  stage {stage}", []).append(ms / 1e3)
    scratch.close()
    lines = [f"| CPU ms a request ({len(files) - 20} queries, median) | |", "|---|---|"]
    for name, values in cpu.items():
        median = float(np.median(values if name.startswith("  ") else values[20:]))
        lines.append(f"| {name.replace('  ', '&nbsp;&nbsp;')} | {1e3 * median:.1f} |")
    cmd = "python benchmarks/profile_service.py " + " ".join(sys.argv[1:])
    lines += ["", f"- {machine_line()}; load average at the end {', '.join(f'{x:.2f}' for x in os.getloadavg())}; "
              f"cache_mb {loc.config.cache_mb:g}, preload {loc.config.preload}",
              f"- command: `{cmd}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})"]
    text = "\n".join(lines)
    print(text)
    if args.docs:
        write_between_markers(args.docs, "<!-- profile_service:begin -->", "<!-- profile_service:end -->", text)


if __name__ == "__main__":
    main()
