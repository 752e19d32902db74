"""Transfer of a model trained on simulated scans to real KITTI: the 08 reverse loop.

Frames 720 (map) and 1500 (query) of ../shared/data/kitti/sequences/08 are the
same place driven in opposite directions (ground truth yaw of 1500 in 720's
frame: -148.5 deg). Prints the estimated yaw difference and its error, with
the query also rotated by a few extra angles (a column roll, exact), and the
place-descriptor distance of the pair against that of unrelated KITTI frames.
Then the yaw error on every pair of the real KITTI 00 frames that lie within
1.5 m of each other (frames 0-5, 94-95, 198-199), the query rotated by 0, 45,
..., 315 deg.
Run: ``.venv/bin/python benchmarks/transfer_kitti08.py [--arch oreos] [--weights FILE]``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

from oreos.datasets.kitti import KittiSequence
from oreos.geometry import relative_yaw_deg, wrap_deg
from oreos.models.weights import load_default, load_weights
from oreos.sensors.projection import normalize_range, project, rotate_image


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", default="oreos")
    ap.add_argument("--weights", type=Path, default=None)
    args = ap.parse_args()
    shared = Path(os.environ.get("OREOS_SHARED_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    seq08 = shared / "kitti" / "sequences" / "08"
    if not seq08.is_dir():
        print(f"skipped: {seq08} not found (set OREOS_SHARED_DATA)")
        return 0
    torch.set_num_threads(1)
    model = load_weights(args.weights) if args.weights else load_default(args.arch)
    sensor = model.config.sensor
    ds = KittiSequence(seq08)
    i_map, i_q = ds.frame_ids.index(720), ds.frame_ids.index(1500)
    truth = relative_yaw_deg(ds.poses[i_map], ds.poses[i_q])
    img_m = normalize_range(project(ds.read_points(i_map), sensor), model.config.max_range_m)
    img_q = normalize_range(project(ds.read_points(i_q), sensor), model.config.max_range_m)
    others = []
    seq00 = shared / "kitti" / "sequences" / "00"
    if seq00.is_dir():
        d0 = KittiSequence(seq00)
        others = [normalize_range(project(d0.read_points(i), sensor), model.config.max_range_m) for i in range(len(d0))]
    print(f"model: {args.weights or args.arch}; ground-truth yaw of 1500 in 720's frame: {truth:.2f} deg")
    print("| extra query rotation [deg] | yaw estimate [deg] | truth [deg] | error [deg] | confidence |")
    print("|---|---|---|---|---|")
    with torch.inference_mode():
        v_m, w_m = model(torch.from_numpy(img_m)[None, None])
        for extra in (0.0, 45.0, 90.0, -60.0, 180.0):
            rolled, realised = rotate_image(img_q, extra)
            v_q, w_q = model(torch.from_numpy(np.ascontiguousarray(rolled))[None, None])
            est, conf = model.estimate_yaw(w_q, w_m)
            target = float(wrap_deg(truth - realised))
            err = abs(float(wrap_deg(float(est[0]) - target)))
            print(f"| {realised:.1f} | {float(est[0]):.2f} | {target:.2f} | {err:.2f} | {float(conf[0]):.2f} |")
        v_q, _ = model(torch.from_numpy(img_q)[None, None])
        d_pair = float(torch.linalg.vector_norm(v_q - v_m))
        print(f"place-descriptor distance 720-1500: {d_pair:.3f}")
        if others:
            v_o, _ = model(torch.from_numpy(np.stack(others))[:, None])
            d_o = torch.linalg.vector_norm(v_o - v_q, dim=1).numpy()
            print(f"distance 1500 to the {len(others)} KITTI 00 frames (other places): min {d_o.min():.3f}, "
                  f"median {np.median(d_o):.3f}; the true match is nearer than {int((d_o > d_pair).sum())} of them")
        if others:
            close_pairs_yaw(model, d0, others)
    return 0


def close_pairs_yaw(model: torch.nn.Module, ds: KittiSequence, images: list[np.ndarray], radius_m: float = 1.5) -> None:
    """Yaw error of the model on the real frames of ``ds`` within ``radius_m`` of each other, at 8 rotations."""
    xy = ds.poses[:, :2, 3]
    pairs = [(i, j) for i in range(len(ds)) for j in range(len(ds))
             if i != j and np.linalg.norm(xy[i] - xy[j]) <= radius_m]
    errors: dict[float, list[float]] = {}
    with torch.inference_mode():
        _, w = model(torch.from_numpy(np.stack(images))[:, None])
        for extra in np.arange(0.0, 360.0, 45.0):
            rolled = []
            for i, j in pairs:
                r, realised = rotate_image(images[j], float(extra))
                rolled.append(np.ascontiguousarray(r))
            _, w_q = model(torch.from_numpy(np.stack(rolled))[:, None])
            est, _ = model.estimate_yaw(w_q, w[[i for i, _ in pairs]])
            for (i, j), e in zip(pairs, est.numpy()):
                target = float(wrap_deg(relative_yaw_deg(ds.poses[i], ds.poses[j]) - realised))
                errors.setdefault(realised, []).append(abs(float(wrap_deg(float(e) - target))))
    ids = sorted({ds.frame_ids[k] for pair in pairs for k in pair})
    print(f"\nKITTI 00: {len(pairs)} ordered (map, query) pairs within {radius_m} m among frames {ids}")
    print("| query rotation [deg] | mean yaw error [deg] | median [deg] | within 10 deg [%] |")
    print("|---|---|---|---|")
    for rot, e in errors.items():
        e_arr = np.asarray(e)
        print(f"| {rot:.1f} | {e_arr.mean():.2f} | {np.median(e_arr):.2f} | {100 * (e_arr <= 10).mean():.0f} |")
    all_e = np.concatenate([np.asarray(e) for e in errors.values()])
    print(f"| all | {all_e.mean():.2f} | {np.median(all_e):.2f} | {100 * (all_e <= 10).mean():.0f} |")


if __name__ == "__main__":
    sys.exit(main())
