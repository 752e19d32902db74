"""Retrieval of weights files on a validation world, beside the random control and Scan Context (model selection).

    .venv/bin/python benchmarks/val_retrieval.py --data data/train/val/world_210 --weights runs/x/model.safetensors \
        [--weights ...] [--queries 150] [--conditions clean,sector90,rings_half]

Uses the benchmark's own split, damage and rankings (oreos.evaluation.benchmark) on a world that is not a
benchmark world; prints one Markdown table of recall@1 per condition and the mean. As in the benchmark's
sensors mode, a world of another LiDAR (its simulation.json) loses every other ring of that LiDAR in
rings_half, and a limited field of view's queries keep the heading they were driven at.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation.benchmark import ModelRow, evaluate_world, prepare_world, random_control
from oreos.evaluation.benchmark_report import mean_of
from oreos.evaluation.benchmark_worlds import world_split
from oreos.evaluation.damage import for_beams, get_conditions
from oreos.localization.localizer import load_model
from oreos.training.data import world_lidar


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--weights", type=Path, action="append", default=[])
    ap.add_argument("--shipped", action="store_true", help="Also the shipped oreos-eq.")
    ap.add_argument("--queries", type=int, default=150)
    ap.add_argument("--conditions", default=None)
    ap.add_argument("--rerank", type=int, default=25)
    args = ap.parse_args()
    torch.set_num_threads(1)
    t0 = time.time()
    rows = []
    if args.shipped:
        rows.append(ModelRow("shipped oreos-eq", "oreos-eq", load_model(arch="oreos-eq"), False))
    for p in args.weights:
        rows.append(ModelRow(str(p), "oreos-eq", load_model(p), False))
    rows.append(ModelRow("oreos-eq random-0", "oreos-eq", random_control(rows[0].model, 0), True))
    lidar = world_lidar(args.data, [])
    conds = for_beams(get_conditions(args.conditions.split(",") if args.conditions else None),
                      lidar.beam_elevations())
    split = world_split(args.data, max_queries=args.queries, name=args.data.name)
    sc = ScanContextMethod()
    data = prepare_world(split, conds, sensor="hdl64", max_range_m=80.0, sc=sc, world=f"val-{args.data.name}",
                         headings_deg=None if lidar.full_circle else np.zeros(len(split.query_refs)))
    res = evaluate_world(split, data, rows, sc, conds, rerank_n=args.rerank)
    names = [c.name for c in conds]
    print(f"{args.data} ({lidar.name}): {len(split.map_refs)} map places, {len(split.query_refs)} queries, "
          f"{time.time() - t0:.0f} s")
    print("| row | " + " | ".join(names) + " | mean |")
    print("|---|" + "---|" * (len(names) + 1))
    for name, per in res.items():
        print(f"| {name} | " + " | ".join(f"{100 * per[c]['recall_at_1']:.1f}" for c in names)
              + f" | {100 * mean_of(per):.1f} |")


if __name__ == "__main__":
    main()
