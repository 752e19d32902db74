"""Where Scan Context's false loops are on a simulated KITTI 00 replay (what keeps its F1 max high or low).

    .venv/bin/python scripts/false_loops.py data/calibration/every3-seed943-all-effects [MORE ...]

Each folder is a world that ``scripts/calibrate_sc.py`` simulated. Scan Context's own protocol
(:mod:`oreos.evaluation.loop_closure`) at the threshold of its F1 max: how many declared loops are false,
where along the drive their queries are (frame indices of the real drive), how far the false match lies
from the query, and how many real revisits were missed. The calibration page's figure is the F1 max;
this says which stretch of the town decides it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation import loop_closure as lc
from oreos.training.data import open_world


def stretches(frames: np.ndarray, gap: int) -> list[tuple[int, int, int]]:
    """Runs of sorted ``frames`` with steps of at most ``gap``: ``(first, last, count)``."""
    out: list[tuple[int, int, int]] = []
    for f in np.sort(frames):
        if out and f - out[-1][1] <= gap:
            out[-1] = (out[-1][0], int(f), out[-1][2] + 1)
        else:
            out.append((int(f), int(f), 1))
    return out


def report(data: Path) -> str:
    ds = open_world(data)[0]
    protocol = lc.LoopProtocol()
    ends = lc.database_ends(ds.times_s, protocol.exclude_s)
    xy = ds.poses[:, :2, 3]
    sc = ScanContextMethod()
    top1, dist = lc.scancontext_top1([sc.describe(ds.read_points(i)) for i in range(len(ds))], ends)
    res = lc.evaluate(top1, dist, xy, ends, protocol)
    thr = res.pr.f1_max_threshold
    declared = res.distance <= thr
    false = declared & ~res.correct
    missed = res.revisit & ~(declared & res.correct)
    step = int(json.loads((data / "simulation.json").read_text(encoding="utf-8")).get("every", 1))
    q_frames = res.queries[false] * step  # one scan every ``step`` poses of the real drive
    gap_m = np.hypot(*(xy[res.top1[false]] - xy[res.queries[false]]).T)
    runs = ", ".join(f"{a}-{b} ({n})" for a, b, n in stretches(q_frames, 10 * step) if n >= 3) or "-"
    lines = [f"{data.name}: F1 max {res.f1_max:.3f} at distance {thr:.3f}; {int(declared.sum())} loops declared, "
             f"{int(false.sum())} false; {int(missed.sum())} of {res.revisits} revisits missed",
             f"  false loops: the match lies {np.median(gap_m):.0f} m from the query (median; 10-90 %: "
             f"{np.percentile(gap_m, 10):.0f}-{np.percentile(gap_m, 90):.0f} m)" if false.any() else "  no false loop",
             f"  queries of false loops by stretch of the drive (real frame indices, >= 3 loops): {runs}"]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("worlds", type=Path, nargs="+")
    a = ap.parse_args()
    for w in a.worlds:
        print(report(w), flush=True)


if __name__ == "__main__":
    main()
