"""Simulate the training and validation worlds of the shipped oreos-eq weights (issues 12 and 28).

Seeds: training 160-165 (HDL-64E) and 170-177 (the other sensors, issue 28), validation 210 and 220
(HDL-64E) and 230-233 (one a sensor family). None is used by the benchmark (900-902 full, 910-912 quick,
950-953 / 960-963 sensors, 920-931 paper) or by any earlier training (100-155) or validation (200-201) or
test (300-301) world.

    .venv/bin/python scripts/make_training_worlds.py --out data/train [--workers 1] [--only SEED ...]
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from oreos.sim.sessions import simulate
from oreos.sim.trajectory import LoopSpec

TRAIN = [  # seed, loop length m, change, density, sensor
    (160, 500.0, 0.3, 1.0, "hdl64"),
    (161, 500.0, 0.5, 1.4, "hdl64"),
    (162, 600.0, 0.4, 0.8, "hdl64"),
    (163, 500.0, 0.5, 1.6, "hdl64"),
    (164, 600.0, 0.3, 1.2, "hdl64"),
    (165, 500.0, 0.4, 1.0, "hdl64"),
    (170, 300.0, 0.3, 1.0, "vlp16"),
    (171, 300.0, 0.4, 1.2, "os1-64"),
    (172, 300.0, 0.3, 1.4, "os0-64"),
    (173, 300.0, 0.4, 1.0, "avia"),
    (174, 300.0, 0.5, 1.2, "hdl32"),
    (175, 300.0, 0.3, 1.0, "mid360"),
    (176, 300.0, 0.5, 0.8, "vlp16"),
    (177, 300.0, 0.3, 1.2, "os1-128"),
]
VAL = [(210, 400.0, 0.4, 1.2, "hdl64"), (220, 1000.0, 0.5, 1.4, "hdl64"),
       (230, 300.0, 0.4, 1.2, "vlp16"), (231, 300.0, 0.4, 1.2, "os1-64"),
       (232, 300.0, 0.4, 1.2, "os0-64"), (233, 300.0, 0.4, 1.2, "avia")]
"""210: model selection of the first robust weights; 220: a harder one (a 1 km loop, change 0.5 between
sessions, maps of 1,000+ places) for choices after it (the range-image gap filling, LocNet); 230-233: the
selection of the every-LiDAR weights, one world a sensor family of the benchmark's sensors mode."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("data/train"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--only", type=int, nargs="*", help="Seeds to make (default: all).")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO)
    for kind, worlds in (("train", TRAIN), ("val", VAL)):
        for seed, length, change, density, sensor in worlds:
            if args.only and seed not in args.only:
                continue
            out = args.out / kind / f"world_{seed}"
            if (out / "simulation.json").is_file():
                continue
            simulate(out, trajectory="loop", sessions=2, every=2, seed=seed, change=change, sensor=sensor,
                     loop_spec=LoopSpec(length_m=length, laps=2), density=density, workers=args.workers)


if __name__ == "__main__":
    main()
