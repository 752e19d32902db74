"""Recall@1 and yaw error of a trained model on held-out simulated worlds, per query rotation.

The protocol of ``oreos train``'s validation (:func:`oreos.training.trainer.validate`):
per world, map = first session, queries = the other session's scans at least
3 m apart with a map scan within 1.5 m; a query counts as recalled when its
nearest map descriptor lies within 1.5 m; the yaw error is that of the yaw
estimate between the query and its true nearest map scan. Each query is
rotated (exact column roll) by the given angles, or at random.
Run: ``.venv/bin/python benchmarks/eval_model_sim.py --data WORLD [--weights W.safetensors]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from oreos.models.weights import load_default, load_weights
from oreos.training.data import load_worlds
from oreos.training.trainer import make_config, validate


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, nargs="+", required=True, help="world folder(s) (KITTI root with sequences/)")
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--arch", default="oreos")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--rotations", type=float, nargs="*", default=[0, 45, 90, 135, 180])
    ap.add_argument("--max-queries", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_weights(args.weights) if args.weights else load_default(args.arch)
    seqs, _ = load_worlds(args.data, model.config.sensor, args.cache)
    cfg = make_config({"arch": model.config.arch, "val_max_queries": args.max_queries})
    print(f"model {args.weights or args.arch} on {', '.join(p.name for p in args.data)}")
    print("| query rotation [deg] | queries | recall@1 [%] | mean yaw error [deg] | median yaw error [deg] |")
    print("|---|---|---|---|---|")
    for rot in [None, *args.rotations]:
        r = validate(model, seqs, cfg, query_rotation_deg=rot)
        print(f"| {'random' if rot is None else f'{rot:g}'} | {int(r['val_queries'])} | {100 * r['val_recall_at_1']:.1f} | "
              f"{r['val_mean_yaw_error_deg']:.2f} | {r['val_median_yaw_error_deg']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
