"""What the localizer's ambiguity check (``LocalizerConfig.min_distinctness``) costs and buys: the benchmark's
verified-localization queries localized with the check off, on (the default) and on without its extra tries.

The worlds are the full benchmark's (``oreos.evaluation.benchmark_worlds.MODES["full"]``, simulated under
``--data`` unless the same simulator made them there already: ``oreos benchmark --mode full --data DIR`` leaves
them there), with the benchmark's split, queries (100 a condition, spread evenly), damage seeds and headings
and its rule (right: success within 1 m and 5 deg of the truth; wrong: a success outside it). The map is the
benchmark's (every map frame a place, the shipped default model) with every place prepared for ICP first and
one thread, as its ``(places prepared)`` rows; each query is localized under every setting in turn (each
setting first as often), so the settings share the machine's load. Latency: wall time of
``Localizer.localize``, its CPU time beside it.

    .venv/bin/python benchmarks/ambiguity.py --data data/benchmark-full [--worlds dense,change]
    .venv/bin/python benchmarks/ambiguity.py --data data/benchmark-full --worlds kitti00 --conditions sector90 \
        --control 0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from common import machine_line

from oreos.evaluation.benchmark import damaged_query, query_seed, random_control
from oreos.evaluation.benchmark_run import LOCALIZED_DEG, LOCALIZED_M
from oreos.evaluation.benchmark_worlds import MODES, ensure_world, world_split
from oreos.evaluation.damage import get_conditions
from oreos.evaluation.protocols import rotated_query_pose
from oreos.geometry import wrap_deg, yaw_deg_of
from oreos.localization.localizer import Localizer, LocalizerConfig, load_model
from oreos.map.place_map import PlaceMap

SETTINGS: dict[str, dict[str, float]] = {
    "off": {"min_distinctness": 0.0},
    "on (default)": {},
    "on, no extra tries": {"rival_tries": 0},
}
DEFAULT_CONDITIONS = {"dense": "clean,drop30,sector90,rings_half,noise3cm,crop30", "change": "sector90,crop30"}


def run_world(name: str, data: Path, conditions: str, n_queries: int, control: int | None) -> list[str]:
    mode = MODES["full"]
    spec = next(w for w in mode.worlds if w.name == name)
    path, _ = ensure_world(spec, data, workers=1)
    split = world_split(path, max_queries=mode.max_queries, name=name)
    model = load_model() if control is None else random_control(load_model(), control)
    ds = split.datasets[0]
    t0 = time.perf_counter()
    pm = PlaceMap.build(ds, model, frames=[int(ds.frame_ids[i]) for d, i in split.map_refs if d == 0], every_m=None)
    base = Localizer(pm, model, LocalizerConfig(preload=len(pm), cache_mb=1e6, prefetch=False))
    print(f"{name}: map of {len(pm)} places built and prepared in {time.perf_counter() - t0:.0f} s", flush=True)
    model_label = model.config.arch + ("" if control is None else f" random-{control}")
    locs = {label: base.with_config(**changes) for label, changes in SETTINGS.items()}
    qs = np.unique(np.linspace(0, len(split.query_refs) - 1, min(n_queries, len(split.query_refs))).round().astype(int))
    lines = []
    for cond in get_conditions([c for c in conditions.split(",") if c]):
        rec: dict[str, dict[str, list[float]]] = {s: {k: [] for k in ("right", "wrong", "ambiguous", "tries", "ms",
                                                                       "cpu")} for s in SETTINGS}
        for qi in qs:
            pts, heading = damaged_query(split.read(split.query_refs[qi]), cond, query_seed(name, cond.name, int(qi)))
            T_true = rotated_query_pose(split.query_poses[qi], heading)
            order = list(locs)
            for label in order[qi % len(order):] + order[:qi % len(order)]:  # each setting first as often: the
                res = locs[label].localize(pts)  # later ones of a query find its place's cloud in the CPU's cache
                right = res.success and bool(np.hypot(res.x_m - T_true[0, 3], res.y_m - T_true[1, 3]) <= LOCALIZED_M
                                             and abs(wrap_deg(res.yaw_deg - yaw_deg_of(T_true))) <= LOCALIZED_DEG)
                r = rec[label]
                r["right"].append(right)
                r["wrong"].append(res.success and not right)
                r["ambiguous"].append(res.reason.startswith("ambiguous"))
                r["tries"].append(res.icp_tries)
                r["ms"].append(res.timings_ms["total"])
                r["cpu"].append(res.cpu_ms["total"])
        for label, r in rec.items():
            line = (f"| {name} | {model_label} | {cond.name} | {label} | {len(qs)} | {100 * np.mean(r['right']):.1f} | "
                    f"{int(np.sum(r['wrong']))} | {int(np.sum(r['ambiguous']))} | {np.mean(r['tries']):.2f} | "
                    f"{int(np.max(r['tries']))} | {np.median(r['ms']):.1f} | {np.percentile(r['ms'], 90):.1f} | "
                    f"{np.median(r['cpu']):.1f} |")
            print(line, flush=True)
            lines.append(line)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path("data/benchmark-full"), help="the benchmark's world root")
    ap.add_argument("--worlds", default="dense,change", help="full-mode worlds, comma-separated")
    ap.add_argument("--conditions", default=None, help="conditions for every world (default: dense all six, "
                    "change sector90,crop30)")
    ap.add_argument("--queries", type=int, default=MODES["full"].localize_queries)
    ap.add_argument("--control", type=int, default=None, metavar="SEED",
                    help="the default model's random-init control of this seed instead (the benchmark's random-0 rows)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    lines = []
    for name in [w for w in args.worlds.split(",") if w]:
        lines += run_world(name, args.data, args.conditions or DEFAULT_CONDITIONS.get(name, "crop30"),
                           args.queries, args.control)
    print("\n| world | model | condition | ambiguity check | queries | right % | wrong successes | "
          "refused as ambiguous | ICP tries mean | ICP tries max | median ms | p90 ms | median CPU ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print(f"\n{machine_line()}")


if __name__ == "__main__":
    main()
