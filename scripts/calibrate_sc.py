"""Calibrate the simulator against published real results: loop closure on the simulated KITTI 00 replay.

    .venv/bin/python scripts/calibrate_sc.py [--every 1] [--seeds 940,941,942] [--without EFFECTS]
        [--compare-without all] [--models oreos-eq,oreos] [--docs docs/realism.md] [--json out/calibration.json]

Simulates one session of the real KITTI 00 drive (every ``--every``-th pose,
in the worlds of ``--seeds``: no training, validation or benchmark world uses 940-949)
with the realism effects but ``--without`` (and, with ``--compare-without``, once more without those),
into ``data/calibration/``, then runs loop closure on it (:mod:`oreos.evaluation.loop_closure`) for
Scan Context and the shipped models under two protocols, and prints F1 max beside the published real
KITTI 00 figures (Scan Context 0.835, OverlapNet 0.865, OverlapTransformer 0.877):

* Scan Context's own (``sc``): every frame a query against all frames older than 5 s, a match within
  5 m is true;
* OverlapNet's (``overlap``), the one those published figures were measured with: frames older than
  10 s, a match is true when it lies within 30 m and overlaps the query by more than 0.3 (the
  overlaps are computed once a world and kept beside it).

``--docs`` rewrites the calibration section of that page (between its ``<!-- calibration -->``
markers); ``--json`` keeps the numbers.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation import loop_closure as lc
from oreos.evaluation.pages import write_between_markers
from oreos.sim.realism import Realism
from oreos.sim.version import simulator_digest as full_simulator_digest

MARK_START, MARK_END = "<!-- calibration:start -->", "<!-- calibration:end -->"


def simulator_digest() -> str:
    return full_simulator_digest()[:16]


def make_world(data: Path, every: int, seed: int, realism: Realism, workers: int) -> Path:
    """The simulated replay (made again unless the folder holds this simulator's run of the same settings)."""
    from oreos.sim.sessions import simulate

    want = {"every": every, "seed": seed, "realism": realism.as_dict(), "simulator": simulator_digest()}
    stamp = data.parent / f"{data.name}.stamp.json"  # beside the world: a simulated root holds only oreos' files
    if stamp.is_file() and json.loads(stamp.read_text()) == want:
        return data
    t0 = time.perf_counter()
    simulate(data, trajectory="kitti00", sessions=1, every=every, seed=seed, change=0.0, workers=workers,
             realism=realism, force=True)
    stamp.parent.mkdir(parents=True, exist_ok=True)
    stamp.write_text(json.dumps(want))
    print(f"simulated {data} in {time.perf_counter() - t0:.0f} s", flush=True)
    return data


PROTOCOLS: dict[str, str] = {
    "sc": "Scan Context's protocol (a match within 5 m is true; frames older than 5 s)",
    "overlap": "OverlapNet's protocol (a match within 30 m overlapping by more than 0.3 is true; frames older "
               "than 10 s), under which the published figures were measured",
}


_JOB: tuple = ()


def _overlap_chunk(frames: np.ndarray) -> list[np.ndarray]:
    scans, poses, ends = _JOB
    return lc.overlap_positives(scans, poses, ends, lc.OverlapProtocol(), frames=frames)


def overlaps_in_parallel(scans: list[np.ndarray], poses: np.ndarray, ends: np.ndarray,
                         workers: int) -> list[np.ndarray]:
    """:func:`oreos.evaluation.loop_closure.overlap_positives` of every frame, in ``workers`` forked processes."""
    global _JOB
    import multiprocessing as mp

    frames = np.arange(len(ends))
    if workers < 2:
        return lc.overlap_positives(scans, poses, ends, lc.OverlapProtocol())
    _JOB = (scans, poses, ends)
    chunks = [frames[k::workers * 8] for k in range(workers * 8)]  # interleaved: even loads
    with mp.get_context("fork").Pool(workers) as pool:
        parts = pool.map(_overlap_chunk, chunks)
    out: list[np.ndarray] = [np.zeros(0, np.int64)] * len(frames)
    for chunk, res in zip(chunks, parts):
        for i, p in zip(chunk, res):
            out[int(i)] = p
    _JOB = ()
    return out


def positives_of(data: Path, scans: list[np.ndarray], poses: np.ndarray, ends: np.ndarray,
                 workers: int) -> list[np.ndarray]:
    """OverlapNet's true loops of every frame (computed once a world; kept beside it with its stamp)."""
    cache = data.parent / f"{data.name}.overlap.npz"
    stamp = (data.parent / f"{data.name}.stamp.json").read_text()
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        if str(z["stamp"]) == stamp:
            flat, counts = z["flat"], z["counts"]
            return np.split(flat, np.cumsum(counts)[:-1])
    t0 = time.perf_counter()
    pos = overlaps_in_parallel(scans, poses, ends, workers)
    counts = np.array([len(p) for p in pos], np.int64)
    flat = np.concatenate(pos) if counts.sum() else np.zeros(0, np.int64)
    tmp = cache.with_name(cache.name + ".tmp.npz")
    np.savez(tmp, flat=flat, counts=counts, stamp=np.array(stamp))
    tmp.replace(cache)
    print(f"overlaps of {data.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return pos


def evaluate(data: Path, models: list[str], rerank_n: int, workers: int) -> dict[str, dict[str, dict]]:
    """{protocol: {method: summary}} of one simulated world."""
    import torch

    from oreos.evaluation.benchmark import describe_all
    from oreos.models.weights import load_default
    from oreos.map.describe import scan_to_input
    from oreos.sensors import get_sensor
    from oreos.training.data import open_world

    torch.set_num_threads(1)
    ds = open_world(data)[0]
    xy = ds.poses[:, :2, 3]
    scans = [ds.read_points(i) for i in range(len(ds))]
    sc_proto, ov_proto = lc.LoopProtocol(), lc.OverlapProtocol()
    ends = {"sc": lc.database_ends(ds.times_s, sc_proto.exclude_s),
            "overlap": lc.database_ends(ds.times_s, ov_proto.exclude_s)}
    positives = positives_of(data, scans, ds.poses, ends["overlap"], workers)

    def verdict(proto: str, top1: np.ndarray, dist: np.ndarray) -> lc.LoopResult:
        if proto == "sc":
            return lc.evaluate(top1, dist, xy, ends[proto], sc_proto)
        return lc.evaluate_positives(top1, dist, positives, ends[proto])

    out: dict[str, dict[str, dict]] = {p: {} for p in PROTOCOLS}
    sc = ScanContextMethod()
    descs = [sc.describe(s) for s in scans]
    for proto in PROTOCOLS:
        t0 = time.perf_counter()
        top1, dist = lc.scancontext_top1(descs, ends[proto])
        out[proto]["scancontext"] = summary(verdict(proto, top1, dist), time.perf_counter() - t0)
    for name in models:
        model = load_default(name)
        preset = get_sensor(model.config.sensor)
        imgs = np.stack([scan_to_input(s, preset, model.config.max_range_m).astype(np.float16) for s in scans])
        v, w = describe_all(model, imgs)
        rows = [("v", 0)] + ([("rerank", rerank_n)] if name == "oreos-eq" else [])
        for proto in PROTOCOLS:
            for label, n in rows:
                t0 = time.perf_counter()
                top1, dist = lc.model_top1(model, v, w, ends[proto], rerank_n=n)
                out[proto][f"{name} / {label}"] = summary(verdict(proto, top1, dist), time.perf_counter() - t0)
    return out


def summary(res: lc.LoopResult, seconds: float) -> dict:
    return {"f1_max": res.f1_max, "queries": len(res.queries), "revisits": res.revisits,
            "top1_correct_on_revisits": float(res.correct[res.revisit].mean()) if res.revisits else float("nan"),
            "seconds": seconds}


def section(runs: dict[str, dict[int, dict[str, dict[str, dict]]]], args: argparse.Namespace, frames: int) -> str:
    """The calibration tables, one a protocol: F1 max per method and world seed, for each realism setting run."""
    pub = lc.PUBLISHED_F1_KITTI00
    seeds = sorted(next(iter(runs.values())))
    cmd = (f"`.venv/bin/python scripts/calibrate_sc.py --every {args.every} --seeds {args.seeds}"
           f"{' --compare-without ' + args.compare_without if args.compare_without else ''} --docs docs/realism.md`")
    lines = [f"Made by {cmd} (simulator digest `{simulator_digest()}`). The simulated KITTI 00 replay: {frames} scans "
             f"a world (one pose in {args.every} of the real drive), one session, world seeds {args.seeds}."]
    verdicts = []
    for proto, title in PROTOCOLS.items():
        first = runs[next(iter(runs))][seeds[0]][proto]["scancontext"]
        lines += ["", f"**{title}**: about {first['revisits']} of {first['queries']} queries are real revisits.", "",
                  "| realism | method | " + " | ".join(f"F1 max, seed {s}" for s in seeds)
                  + " | mean | top-1 right on revisits (mean) | published F1 max, real KITTI 00 |",
                  "|---" * (len(seeds) + 5) + "|"]
        sc_mean = None
        for label, per_seed in runs.items():
            for name in per_seed[seeds[0]][proto]:
                f1 = [per_seed[s][proto][name]["f1_max"] for s in seeds]
                right = np.mean([per_seed[s][proto][name]["top1_correct_on_revisits"] for s in seeds])
                p = pub.get(name)
                lines.append(f"| {label} | {name} | " + " | ".join(f"{v:.3f}" for v in f1)
                             + f" | **{np.mean(f1):.3f}** | {100 * right:.1f} % | {p if p is not None else '-'} |")
                if name == "scancontext" and sc_mean is None:
                    sc_mean = float(np.mean(f1))
        for name in ("overlapnet", "overlaptransformer"):
            lines.append(f"| - | {name} | " + " | ".join("-" for _ in seeds) + f" | not run here | - | {pub[name]} |")
        ok = abs(sc_mean - pub["scancontext"]) <= 0.05
        verdicts.append(f"{title.split(' (')[0]}: **{sc_mean:.3f}, {'met' if ok else 'not met'}**")
    lines += ["", f"Calibration target: Scan Context's F1 max (mean over the seeds, all effects) within 0.05 of "
              f"{pub['scancontext']}. " + "; ".join(verdicts) + "."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--every", type=int, default=1)
    ap.add_argument("--seeds", default="940", help="world seeds, comma-separated (no other world uses 940-949)")
    ap.add_argument("--without", default="", help="realism effects to leave out (comma-separated, or all)")
    ap.add_argument("--compare-without", default="", help="also run without these effects (e.g. all: the "
                    "simulator before them), in the same table")
    ap.add_argument("--models", default="oreos-eq,oreos")
    ap.add_argument("--rerank", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--docs", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    seeds = [int(v) for v in args.seeds.split(",")]
    models = [m for m in args.models.split(",") if m]
    settings = [args.without] + ([args.compare_without] if args.compare_without else [])
    runs: dict[str, dict[int, dict[str, dict]]] = {}
    frames = 0
    for without in settings:
        realism = Realism.parse(without)
        off = [k for k, v in realism.as_dict().items() if not v]
        tag = f"without-{'-'.join(off)}" if off else "all-effects"
        label = "all effects" if not off else ("none" if not any(realism.as_dict().values()) else f"without {without}")
        runs[label] = {}
        for seed in seeds:
            data = ROOT / "data" / "calibration" / f"every{args.every}-seed{seed}-{tag}"
            make_world(data, args.every, seed, realism, args.workers)
            results = evaluate(data, models, args.rerank, args.workers)
            frames = json.loads((data / "simulation.json").read_text())["frames"][0]
            runs[label][seed] = results
            for proto, per_method in results.items():
                for name, r in per_method.items():
                    right = 100 * r["top1_correct_on_revisits"]
                    print(f"{label:12s} seed {seed} {proto:8s} {name:20s} F1 max {r['f1_max']:.3f}  top-1 right on "
                          f"revisits {right:.1f} %  ({r['revisits']} revisits of {r['queries']} queries)", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"args": vars(args) | {"docs": str(args.docs), "json": str(args.json)},
                                         "runs": {k: {str(s): r for s, r in v.items()} for k, v in runs.items()}},
                                        indent=1))
    if args.docs:
        write_between_markers(args.docs, MARK_START, MARK_END, "\n" + section(runs, args, frames) + "\n")


if __name__ == "__main__":
    main()
