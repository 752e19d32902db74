"""Simulate the training and validation worlds of the shipped oreos-eq weights (issue 12).

Seeds: training 160-165, validation 210 and 220. None is used by the benchmark
(900-902 full, 910-912 quick) or by any earlier training (100-155) or
validation (200-201) or test (300-301) world.

    .venv/bin/python scripts/make_training_worlds.py --out data/train [--workers 1]
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from oreos.sim.sessions import simulate
from oreos.sim.trajectory import LoopSpec

TRAIN = [  # seed, loop length m, change, density
    (160, 500.0, 0.3, 1.0),
    (161, 500.0, 0.5, 1.4),
    (162, 600.0, 0.4, 0.8),
    (163, 500.0, 0.5, 1.6),
    (164, 600.0, 0.3, 1.2),
    (165, 500.0, 0.4, 1.0),
]
VAL = [(210, 400.0, 0.4, 1.2), (220, 1000.0, 0.5, 1.4)]
"""210: model selection of the first robust weights; 220: a harder one (a 1 km loop, change 0.5 between
sessions, maps of 1,000+ places) for choices after it (the range-image gap filling, LocNet)."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("data/train"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--only", type=int, nargs="*", help="Seeds to make (default: all).")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO)
    for kind, worlds in (("train", TRAIN), ("val", VAL)):
        for seed, length, change, density in worlds:
            if args.only and seed not in args.only:
                continue
            out = args.out / kind / f"world_{seed}"
            if (out / "simulation.json").is_file():
                continue
            simulate(out, trajectory="loop", sessions=2, every=2, seed=seed, change=change,
                     loop_spec=LoopSpec(length_m=length, laps=2), density=density, workers=args.workers)


if __name__ == "__main__":
    main()
