"""oreos-eq accuracy: recall@1 and yaw error per query rotation on held-out worlds, and KITTI 08.

For each world (a KITTI-layout folder with ``sequences/``, e.g. the simulator's
output): map = session 00, queries = every scan of the other sessions that has
a map scan within 1.5 m, at least 3 m apart. Each query image is rolled by the
exact number of columns of a rotation of 0, 30, ..., 180 deg. Reported per
rotation: recall@1 (the nearest map descriptor lies within 1.5 m; also within
3 m, what ICP still converges from), the yaw
error against the query's true nearest map scan (what ``validate`` of the
trainer measures) and against the retrieved scan when it is correct, with the
fraction of queries given an estimate (always 100%: the correlation has a peak).

Then the real KITTI 08 reverse loop (frames 000720 -> 001500, -148.5 deg by
KITTI's poses, -148.62 deg by registration), when ``../shared/data`` exists.

Run: ``.venv/bin/python benchmarks/eval_model_eq.py [--weights W] WORLD...``
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import print_table

from oreos.datasets.sampling import nearest_within, sample_by_distance
from oreos.geometry import wrap_deg
from oreos.models.weights import load_default, load_weights
from oreos.sensors.projection import normalize_range, project, yaw_to_shift
from oreos.training.data import load_worlds
from oreos.training.sampling import augmented_yaw_deg, relative_yaw_batch_deg, roll_images
from oreos.training.batches import describe

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
ROTATIONS_DEG = (0, 30, 60, 90, 120, 150, 180)
RADIUS_M = 1.5
SPACING_M = 3.0


def eval_world(model, seqs) -> dict[int, dict[str, float]]:
    map_seq, q_seqs = seqs[0], seqs[1:]
    v_m, w_m = describe(model, np.asarray(map_seq.images_u16))
    m_xy = map_seq.poses[:, :2, 3]
    out: dict[int, dict[str, list]] = {r: {"hit": [], "hit3": [], "err_true": [], "err_found": []} for r in ROTATIONS_DEG}
    cols = map_seq.images_u16.shape[-1]
    for q_seq in q_seqs:
        q_xy = q_seq.poses[:, :2, 3]
        near = nearest_within(q_xy, m_xy, RADIUS_M)
        cand = np.flatnonzero(near >= 0)
        if len(cand) == 0:
            continue
        keep = sample_by_distance(q_xy, SPACING_M, candidates=cand)
        base = np.asarray(q_seq.images_u16[keep])
        for rot in ROTATIONS_DEG:
            k = int(round(yaw_to_shift(rot, cols)))
            shifts = np.full(len(keep), k)
            v_q, w_q = describe(model, roll_images(base, shifts))
            nn_idx = torch.cdist(v_q, v_m).argmin(dim=1).numpy()
            dist = np.linalg.norm(m_xy[nn_idx] - q_xy[keep], axis=1)
            hit = dist <= RADIUS_M
            for j_map, key in ((near[keep], "err_true"), (nn_idx, "err_found")):
                delta = relative_yaw_batch_deg(map_seq.poses[j_map], q_seq.poses[keep])
                target = augmented_yaw_deg(delta, shifts, 0, cols)
                est, _ = model.estimate_yaw(w_q, w_m[j_map])
                err = np.abs(wrap_deg(est.numpy().astype(np.float64) - target))
                out[rot][key].extend((err if key == "err_true" else err[hit]).tolist())
            out[rot]["hit"].extend(hit.tolist())
            out[rot]["hit3"].extend((dist <= 3.0).tolist())
    return out  # type: ignore[return-value]


def kitti_pair(model) -> tuple[float, float] | None:
    seq = SHARED / "kitti/sequences/08/velodyne"
    if not seq.is_dir():
        return None
    from oreos.io.readers import read_scan

    imgs = [normalize_range(project(read_scan(seq / f"{f}.bin"), model.config.sensor), model.config.max_range_m)
            for f in ("000720", "001500")]
    with torch.inference_mode():
        _, w = model(torch.from_numpy(np.stack(imgs))[:, None])
        est, conf = model.estimate_yaw(w[1:], w[:1])
    return float(est[0]), float(conf[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("worlds", nargs="*", type=Path)
    ap.add_argument("--weights", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = load_weights(args.weights, arch="oreos-eq") if args.weights else load_default("oreos-eq")
    if args.worlds:
        cache = args.cache or Path(tempfile.gettempdir()) / "oreos-eq-eval-cache"
        seqs, _ = load_worlds(args.worlds, model.config.sensor, cache)
        worlds: dict[int, list] = {}
        for s, g in seqs:
            worlds.setdefault(g, []).append(s)
        total = {r: {"hit": [], "hit3": [], "err_true": [], "err_found": []} for r in ROTATIONS_DEG}
        for g in sorted(worlds):
            for r, d in eval_world(model, worlds[g]).items():
                for key, vals in d.items():
                    total[r][key].extend(vals)
        rows = []
        for r in ROTATIONS_DEG:
            t = total[r]
            et, ef = np.asarray(t["err_true"]), np.asarray(t["err_found"])
            rows.append([r, len(t["hit"]), 100 * float(np.mean(t["hit"])), 100 * float(np.mean(t["hit3"])),
                         float(et.mean()), float(np.median(et)),
                         100 * float(np.mean(et < 2.0)), float(ef.mean()) if len(ef) else float("nan"), "100%"])
        print_table(
            f"oreos-eq on {', '.join(p.name for p in args.worlds)} (map session 00, queries of the other sessions)",
            ["query rotation [deg]", "queries", "recall@1 [%]", "recall@1 within 3 m [%]", "mean yaw err (true nn) [deg]",
             "median [deg]", "err < 2 deg [%]", "mean yaw err (retrieved, correct) [deg]", "with estimate"],
            rows,
        )
    pair = kitti_pair(model)
    if pair is None:
        print("KITTI 08 pair: ../shared/data not found, skipped")
    else:
        est, conf = pair
        print(f"KITTI 08 000720 -> 001500: estimated yaw {est:.2f} deg (confidence {conf:.2f}); "
              f"truth -148.5 deg (KITTI poses) / -148.62 deg (registration); "
              f"error {abs(wrap_deg(est + 148.5)):.2f} / {abs(wrap_deg(est + 148.62)):.2f} deg")


if __name__ == "__main__":
    main()
