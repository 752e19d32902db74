"""Recall@1 and yaw error of a trained model on held-out simulated worlds, per query rotation.

The protocol of ``oreos train``'s validation (:func:`oreos.training.validation.validate`):
per world, map = first session, queries = the other session's scans at least
3 m apart with a map scan within 1.5 m; a query counts as recalled when its
nearest map descriptor lies within 1.5 m; the yaw error is that of the yaw
estimate between the query and its true nearest map scan. Each query is
rotated (exact column roll) by the given angles, or at random.
Run: ``.venv/bin/python benchmarks/eval_model_sim.py --data WORLD [--weights W.safetensors] [--plot OUT.png]``;
``--plot`` draws recall@1 and the yaw errors against the query rotation.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from oreos.models.weights import load_default, load_weights
from oreos.training.config import make_config
from oreos.training.data import load_worlds
from oreos.training.validation import validate


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, nargs="+", required=True, help="world folder(s) (KITTI root with sequences/)")
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--arch", default="oreos")
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--rotations", type=float, nargs="*", default=[0, 45, 90, 135, 180])
    ap.add_argument("--max-queries", type=int, default=300)
    ap.add_argument("--plot", type=Path, default=None, help="PNG of recall@1 and yaw error against the rotation")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_weights(args.weights) if args.weights else load_default(args.arch)
    seqs, _ = load_worlds(args.data, model.config.sensor, args.cache)
    cfg = make_config({"arch": model.config.arch, "val_max_queries": args.max_queries})
    print(f"model {args.weights or args.arch} on {', '.join(p.name for p in args.data)}")
    print("| query rotation [deg] | queries | recall@1 [%] | mean yaw error [deg] | median yaw error [deg] |")
    print("|---|---|---|---|---|")
    rows = {}
    for rot in [None, *args.rotations]:
        r = rows[rot] = validate(model, seqs, cfg, query_rotation_deg=rot)
        print(f"| {'random' if rot is None else f'{rot:g}'} | {int(r['val_queries'])} | {100 * r['val_recall_at_1']:.1f} | "
              f"{r['val_mean_yaw_error_deg']:.2f} | {r['val_median_yaw_error_deg']:.2f} |")
    if args.plot is not None:
        title = f"{args.weights.name if args.weights else args.arch} on {', '.join(p.name for p in args.data)}"
        plot(rows, args.plot, title)
        print(f"figure: {args.plot}")
    return 0


def plot(rows: dict[float | None, dict[str, float]], path: Path, title: str) -> None:
    """Recall@1 and mean / median yaw error against the fixed rotations; the random-heading row dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rots = sorted(k for k in rows if k is not None)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(rots, [100 * rows[k]["val_recall_at_1"] for k in rots], "o-", color="C2", label="fixed rotation")
    ax[1].plot(rots, [rows[k]["val_mean_yaw_error_deg"] for k in rots], "o-", color="C3", label="mean")
    ax[1].plot(rots, [rows[k]["val_median_yaw_error_deg"] for k in rots], "s--", color="C4", label="median")
    if None in rows:
        ax[0].axhline(100 * rows[None]["val_recall_at_1"], ls=":", color="C2", label="random heading")
        ax[1].axhline(rows[None]["val_mean_yaw_error_deg"], ls=":", color="C3", label="mean, random heading")
    ax[0].set_ylabel("recall@1 [%]"), ax[1].set_ylabel("yaw error [deg]")
    ax[0].set_ylim(0, 100), ax[1].set_ylim(bottom=0)
    for a in ax:
        a.set_xlabel("query rotation [deg]"), a.grid(alpha=0.3), a.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
