"""How close are simulated HDL-64E scans to the real KITTI 00 frames?

    .venv/bin/python scripts/realism.py [--scans 12] [--seed 0] [--out docs] [--with-real DIR]

Simulates ``--scans`` scans along the real KITTI 00 trajectory (every 5th pose
from ``--start``) and compares them with the real frames in
``../shared/data/kitti/sequences/00/velodyne`` on:

* points per scan,
* the fraction of empty pixels of a 64 x 900 OverlapNet-style range image
  (fov +3 / -25 deg, 50 m, :func:`oreos.projection.project` with ``overlapnet``),
* the range histogram (share of points in 0-5, 5-10, 10-20, 20-40, 40-80 m),
* the fraction of ground points (z below -1.43 m in the sensor frame, i.e.
  within 0.3 m of the road plane 1.73 m under the sensor),
* intensity median.

Writes ``OUT/realism_table.md`` and simulated range images
``OUT/img/sim_range_*.png`` and a bird's-eye view. Real range images are drawn
only with ``--with-real DIR`` (into DIR; they are KITTI's data, do not commit them).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oreos.projection import EMPTY, project

RANGE_BINS_M = (0.0, 5.0, 10.0, 20.0, 40.0, 80.0)
GROUND_Z_M = -1.43


@dataclass
class ScanStats:
    points: int
    empty_frac: float
    range_hist: np.ndarray
    ground_frac: float
    intensity_median: float


def scan_stats(points: np.ndarray) -> ScanStats:
    """The compared figures of one ``(N, 4)`` scan."""
    img = project(points, "overlapnet")
    r = np.linalg.norm(points[:, :3], axis=1)
    h, _ = np.histogram(r, bins=RANGE_BINS_M)
    return ScanStats(
        points=int(len(points)),
        empty_frac=float((img == EMPTY).mean()),
        range_hist=h / max(len(points), 1),
        ground_frac=float((points[:, 2] < GROUND_Z_M).mean()),
        intensity_median=float(np.median(points[:, 3])) if len(points) else 0.0,
    )


def shared_data() -> Path:
    env = os.environ.get("OREOS_SHARED_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


def real_scans(root: Path) -> list[tuple[str, np.ndarray]]:
    vel = root / "kitti" / "sequences" / "00" / "velodyne"
    return [(f.stem, np.fromfile(f, np.float32).reshape(-1, 4)) for f in sorted(vel.glob("*.bin"))]


def simulated_scans(n: int, seed: int = 0, start: int = 0, every: int = 5, sensor: str = "hdl64",
                    azimuth_samples: int | None = None, first_poses: int | None = None) -> list[np.ndarray]:
    """``n`` scans spread over the KITTI 00 drive (or its first ``first_poses`` poses: a smaller world)."""
    from oreos.sim.sessions import SessionRenderer, build_world, make_trajectory, session_specs
    from oreos.sim.trajectory import Trajectory, route_of

    traj = make_trajectory("kitti00")
    if first_poses is not None:
        k = first_poses
        traj = Trajectory(traj.name, traj.poses[:k], traj.times_s[:k], traj.source_frames[:k], traj.Tr, traj.info)
    world = build_world(route_of(traj), seed)
    sub = traj.subsample(every)
    specs = session_specs(world, [sub], sensor, 0.0, seed, azimuth_samples)
    rend = SessionRenderer(world, specs)
    idx = np.linspace(start, len(sub) - 1, n).astype(int) if n > 1 else np.array([start])
    return [rend.render(0, int(i)) for i in idx]


def summarize(stats: list[ScanStats]) -> dict[str, tuple[float, float, float]]:
    """(median, min, max) of every figure."""
    out: dict[str, tuple[float, float, float]] = {}

    def add(name: str, vals) -> None:
        v = np.asarray(vals, float)
        out[name] = (float(np.median(v)), float(v.min()), float(v.max()))

    add("points per scan", [s.points for s in stats])
    add("empty pixels, 64x900", [s.empty_frac for s in stats])
    add("ground points (z < -1.43 m)", [s.ground_frac for s in stats])
    add("intensity median", [s.intensity_median for s in stats])
    for k in range(len(RANGE_BINS_M) - 1):
        add(f"range {RANGE_BINS_M[k]:g}-{RANGE_BINS_M[k + 1]:g} m", [s.range_hist[k] for s in stats])
    return out


def table(real: dict, sim: dict, n_real: int, n_sim: int) -> str:
    def fmt(name: str, v: tuple[float, float, float]) -> str:
        if name.startswith("points"):
            return f"{v[0]:,.0f} ({v[1]:,.0f}-{v[2]:,.0f})"
        return f"{v[0]:.3f} ({v[1]:.3f}-{v[2]:.3f})"

    lines = [f"| figure | real KITTI 00 ({n_real} frames) | simulated ({n_sim} scans) | inside real spread? |",
             "|---|---|---|---|"]
    for name in real:
        r, s = real[name], sim[name]
        inside = "yes" if r[1] <= s[0] <= r[2] else ("close" if abs(s[0] - r[0]) <= 0.15 * max(abs(r[0]), 1e-3)
                                                     + 0.02 else "no")
        lines.append(f"| {name} | {fmt(name, r)} | {fmt(name, s)} | {inside} |")
    return "\n".join(lines) + "\n"


def save_range_png(path: Path, scans: list[np.ndarray], titles: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(scans), 1, figsize=(14, 1.25 * len(scans) + 0.4), squeeze=False)
    for ax, pts, title in zip(axes[:, 0], scans, titles):
        img = project(pts, "overlapnet")
        show = np.where(img == EMPTY, np.nan, img)
        ax.imshow(show, cmap="turbo", vmin=0, vmax=50, aspect="auto", interpolation="nearest")
        ax.set_title(title, fontsize=8, loc="left")
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def save_bev_png(path: Path, scans: list[np.ndarray], titles: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(scans), figsize=(5 * len(scans), 5), squeeze=False)
    for ax, pts, title in zip(axes[0], scans, titles):
        m = (np.abs(pts[:, 0]) < 40) & (np.abs(pts[:, 1]) < 40)
        ax.scatter(pts[m, 0], pts[m, 1], c=pts[m, 2], s=0.05, cmap="viridis", vmin=-2, vmax=3)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlim(-40, 40)
        ax.set_ylim(-40, 40)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scans", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    ap.add_argument("--with-real", type=Path, default=None,
                    help="also draw the real frames' range images into this folder (never commit them)")
    a = ap.parse_args()
    root = shared_data()
    real = real_scans(root)
    if not real:
        raise SystemExit(f"no real KITTI frames under {root}; set OREOS_SHARED_DATA")
    sim = simulated_scans(a.scans, a.seed, a.start)
    rs = summarize([scan_stats(p) for _, p in real])
    ss = summarize([scan_stats(p) for p in sim])
    text = table(rs, ss, len(real), len(sim))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "realism_table.md").write_text(text)
    print(text)
    k = min(4, len(sim))
    save_range_png(a.out / "img" / "sim_range_images.png", sim[:k],
                   [f"simulated HDL-64E, KITTI 00 trajectory, world seed {a.seed}, scan {i}" for i in range(k)])
    save_bev_png(a.out / "img" / "sim_bev.png", sim[:3], [f"simulated scan {i} (top view, colour = z)"
                                                          for i in range(3)])
    if a.with_real is not None:
        save_range_png(a.with_real / "real_range_images.png", [p for _, p in real[:k]],
                       [f"real KITTI 00 frame {n}" for n, _ in real[:k]])
        save_bev_png(a.with_real / "real_bev.png", [p for _, p in real[:3]],
                     [f"real KITTI 00 frame {n}" for n, _ in real[:3]])
        save_range_png(a.with_real / "side_by_side.png", [sim[0], real[0][1], sim[1], real[6][1]],
                       ["simulated", f"real {real[0][0]}", "simulated", f"real {real[6][0]}"])


if __name__ == "__main__":
    main()
