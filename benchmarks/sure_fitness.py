"""What ``LocalizerConfig.sure_fitness`` costs and buys: the same queries localized with it at 0.7 (the default)
and at 0.55 (= accept_fitness: the first fit ends the search, as before f7528e1).

A two-session simulated world (default: the benchmark's quick ``change`` world, ``oreos benchmark --mode quick``
makes it): map = session 00 (every place), queries = every n-th scan of session 01 turned to a random heading,
damaged by a benchmark condition, every map place prepared for ICP first (one thread). Right: success within 1 m and 5 deg of the truth (the benchmark's rule).

    .venv/bin/python benchmarks/sure_fitness.py [--world data/benchmark-quick/change] [--queries 60]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from common import machine_line  # noqa: E402

from oreos.datasets.factory import open_dataset  # noqa: E402
from oreos.evaluation.damage import get_conditions  # noqa: E402
from oreos.geometry import rotate_points_yaw, wrap_deg, yaw_deg_of  # noqa: E402
from oreos.localization.localizer import Localizer, LocalizerConfig, load_model  # noqa: E402
from oreos.map.place_map import PlaceMap  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--world", type=Path, default=Path("data/benchmark-quick/change"))
    ap.add_argument("--queries", type=int, default=60)
    ap.add_argument("--conditions", default="clean,crop30")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    seqs = sorted((args.world / "sequences").iterdir())
    if len(seqs) < 2:
        raise SystemExit(f"{args.world}: needs two sessions (sequences/00, 01)")
    map_ds, q_ds = open_dataset(seqs[0]), open_dataset(seqs[1])
    model = load_model()
    t0 = time.perf_counter()
    pm = PlaceMap.build(map_ds, model, every_m=1.0)
    print(f"map: {len(pm)} places of {seqs[0]} in {time.perf_counter() - t0:.0f} s")
    picks = np.linspace(0, len(q_ds) - 1, args.queries).round().astype(int)
    rng = np.random.default_rng(5)
    headings = rng.uniform(-180, 180, len(picks))
    # every place prepared first (as the benchmark's "places prepared" rows): both settings see the same warm cache
    base = Localizer(pm, model, LocalizerConfig(preload=len(pm), cache_mb=1e6, prefetch=False))
    print(f"| condition | sure_fitness | queries | right | failed | wrong success | ICP tries mean | "
          f"median ms | p90 ms |\n|---|---|---|---|---|---|---|---|---|")
    for cond in get_conditions([c for c in args.conditions.split(",") if c]):
        scans = [cond.apply(rotate_points_yaw(q_ds.read_points(int(i)), float(h)), np.random.default_rng(int(i)))
                 for i, h in zip(picks, headings)]
        for sure in (0.55, 0.7):
            loc = base.with_config(sure_fitness=sure)
            right = failed = wrong = 0
            tries, ms = [], []
            for i, h, pts in zip(picks, headings, scans):
                res = loc.localize(pts)
                tries.append(res.icp_tries)
                ms.append(res.timings_ms["total"])
                if not res.success:
                    failed += 1
                    continue
                T = q_ds.poses[int(i)]
                ok = (np.hypot(res.x_m - T[0, 3], res.y_m - T[1, 3]) <= 1.0
                      and abs(wrap_deg(res.yaw_deg - (yaw_deg_of(T) - h))) <= 5.0)
                right, wrong = right + ok, wrong + (not ok)
            print(f"| {cond.name} | {sure:g} | {len(picks)} | {right} | {failed} | **{wrong}** | {np.mean(tries):.2f} | "
                  f"{np.median(ms):.1f} | {np.percentile(ms, 90):.1f} |")
    print(f"\n{machine_line()}")


if __name__ == "__main__":
    main()
