"""Scans/s of ``oreos build-map`` with the local engine and on a local Ray with 1 and 2 workers, same scans.

Needs the simulated drive of ``benchmarks/bench_service.py`` (data/ is ignored by git)::

    .venv/bin/oreos simulate --out data/service_sim --trajectory kitti00 --sessions 2 --every 4 --frames 1000 --seed 7

then ``.venv/bin/python benchmarks/bench_build.py --docs docs/scale.md`` (``pip install 'oreos[distributed]'``).

Each engine describes the same frames of ``data/service_sim/sequences/00``
(``--frames``, every frame kept) with the shipped oreos-eq, in this process:
``PlaceMap.build`` for the local engine (torch at its default threads, as
``oreos build-map`` runs it), :func:`oreos.distributed.ray_build.build_map_ray`
for Ray (a local Ray of ``--ray-cpus`` CPUs started and shut down for each
run). "pipeline" is from the first scan handed out to the last one back
(Ray: actor start, model copy and dataset opening included); "wall" adds
starting and stopping Ray. The Ray maps are checked against the local one
(same places and clouds, largest ``v`` difference). The section of the page
between its markers is rewritten; the rest of the page is left as it is.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
from common import machine_line

BEGIN, END = "<!-- bench_build:begin -->", "<!-- bench_build:end -->"
HEADING = "## Building a map on Ray"

CLUSTER = """\
On a cluster: start Ray on one machine, join the others to it, and point
`build-map` at it. Every node needs the same oreos installed (`pip install
'oreos[distributed]'`) and the dataset at the same path (a shared file system:
the workers read the scans themselves); the model travels with the job, and
the map is gathered and written on the machine that runs `build-map`.

```bash
ray start --head --port 6379                      # on the head node
ray start --address HEAD:6379                     # on every other node
oreos build-map /shared/kitti/sequences/00 --out maps/k00 --engine ray --address HEAD:6379
oreos build-map /shared/kitti/sequences/00 --out maps/k00 --engine ray --ray-cpus 8   # no cluster: a local Ray
```

One worker a CPU of the cluster by default (`--ray-workers N` for fewer),
each with its own copy of the model and torch at one thread; a worker on a
node with a GPU uses one GPU. Without `--address`, a local Ray of
`--ray-cpus` CPUs (default 2) is started for the build and stopped after it.
The map is the local build's: same places, poses and clouds, descriptors equal
within float rounding (`tests/test_ray_build.py`). The `--address` path was
checked on a one-node cluster on this machine (`ray start --head --port 6391
--num-cpus 2 --block`, then `build-map ... --engine ray --address
127.0.0.1:6391`: 6 scans, 2 workers, the manifest's `build.engine` names the
address); no multi-machine cluster was at hand."""


def run_local(ds, model, frames: str) -> tuple[object, float]:
    from oreos.map.place_map import PlaceMap

    t0 = time.perf_counter()
    pm = PlaceMap.build(ds, model, every_m=None, frames=frames)
    return pm, time.perf_counter() - t0


def run_ray(ds, data: Path, model, frames: str, workers: int, cpus: int) -> tuple[object, float]:
    from oreos.distributed.ray_build import RayBuildOptions, build_map_ray, source_of

    t0 = time.perf_counter()
    pm = build_map_ray(ds, source_of(data, None, None), model, RayBuildOptions(num_cpus=cpus, workers=workers),
                       every_m=None, frames=frames)
    return pm, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("data/service_sim/sequences/00"))
    ap.add_argument("--frames", default="0-239", help="frames described by every engine")
    ap.add_argument("--ray-cpus", type=int, default=2)
    ap.add_argument("--workers", default="1,2", help="Ray runs: worker counts")
    ap.add_argument("--docs", type=Path, help="write the section into this Markdown page (between its markers)")
    args = ap.parse_args()

    import torch

    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import load_model

    model = load_model()
    ds = open_dataset(args.data)
    load_before = os.getloadavg()
    rows = []
    ref, wall = run_local(ds, model, args.frames)
    n = len(ref)
    rows.append(["local (`PlaceMap.build`)", f"{n / ref.info['build_s']:.1f}", f"{n / wall:.1f}", "-", "-"])
    print(" | ".join(rows[-1]), flush=True)
    for w in [int(x) for x in args.workers.split(",") if x]:
        pm, wall = run_ray(ds, args.data, model, args.frames, w, args.ray_cpus)
        same = (np.array_equal(pm.frame_ids, ref.frame_ids) and np.array_equal(pm.cloud_cm, ref.cloud_cm)
                and np.array_equal(pm.poses, ref.poses))
        dv = float(np.abs(pm.v - ref.v).max())
        rows.append([f"Ray, {w} worker{'s' if w > 1 else ''} (local Ray, {args.ray_cpus} CPUs)",
                     f"{n / pm.info['build_s']:.1f}", f"{n / wall:.1f}", "yes" if same else "**no**", f"{dv:.1e}"])
        print(" | ".join(rows[-1]), flush=True)
    load_after = os.getloadavg()
    header = ["engine", "scans/s, pipeline", "scans/s, wall (Ray start and stop included)",
              "same places, poses, clouds as local", "largest abs(v - v_local)"]
    cmd = "python benchmarks/bench_build.py " + " ".join(sys.argv[1:])
    text = "\n".join([
        HEADING, "", BEGIN,
        f"{n} scans of `{args.data}` (simulated HDL-64E, about 120k points each; `--frames {args.frames}`, every "
        "frame a place), shipped oreos-eq, written by `benchmarks/bench_build.py` (its docstring says how to make "
        "the data). The machine is shared with other sessions' work (trainings, tests) while this runs: the load "
        "average below says how busy it was, and every number moves with it.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
        *("| " + " | ".join(r) + " |" for r in rows),
        "",
        f"- {machine_line()} (the local engine's torch threads); Ray workers run torch at 1 thread",
        f"- load average (1, 5, 15 min) before {', '.join(f'{x:.2f}' for x in load_before)}, "
        f"after {', '.join(f'{x:.2f}' for x in load_after)}",
        f"- torch {torch.__version__}, ray {__import__('ray').__version__}",
        f"- command: `{cmd}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())})",
        "",
        CLUSTER,
        END,
    ])
    print(text)
    if args.docs:
        page = args.docs.read_text() if args.docs.exists() else ""
        if BEGIN in page and END in page:
            head, rest = page.split(BEGIN, 1)
            head = head.rstrip()
            if head.endswith(HEADING):
                head = head[: -len(HEADING)]
            page = head.rstrip() + "\n\n" + text + rest.split(END, 1)[1]
        else:
            page = (page.rstrip() + "\n\n" if page.strip() else "") + text + "\n"
        args.docs.write_text(page)
        print(f"wrote {args.docs}")


if __name__ == "__main__":
    main()
