"""How real are simulated scans? Every real frame of ../shared/data against simulated scans of its sensor.

    .venv/bin/python scripts/realism.py [--seeds 0,1,2] [--docs docs/realism.md] [--with-real DIR]

Cases (sensor: real frames / where the simulated scans are taken):

* ``hdl64``: the 13 KITTI frames (00: 0-5, 15, 94, 95, 198, 199; 08: 720, 1500) / the simulated
  KITTI 00 replay at the poses of the 00 frames and 24 more poses spread over the drive;
* ``os1-64`` and ``os1-64-mulran``: the 21 MulRan KAIST03 keyframes / the simulated KAIST03 replay at
  the same 21 keyframe poses;
* ``hdl32``: the HDL-32E pair and the NCLT scan / a simulated loop (three pairs of scans 1 m apart, 100 m apart);
* ``avia``: the 457 Livox Avia keyframes of the hku_mb walk / 30 scans along a simulated loop, thinned to every
  n-th return as the real keyframes were (n measured: the one that gives the real keyframes' angular spacing).

Each case is simulated in the worlds of ``--seeds`` (no training, validation or benchmark world uses
0-9). Figures: :mod:`oreos.evaluation.realism`. The HDL-64E case is also simulated with the realism
effects added one at a time (:mod:`oreos.sim.realism`): the before / after table of every effect.
``--only sensors`` makes only the per-sensor tables (not the effects, a quarter of the time).
``--docs`` rewrites the generated sections of that page (between their ``<!-- realism:... -->``
markers) and draws ``docs/img/sim_range_images.png`` and ``sim_bev.png``; real frames are drawn only
with ``--with-real DIR`` (they are the datasets' data: never commit them).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from oreos.evaluation import realism as R
from oreos.evaluation.pages import write_between_markers
from oreos.io.readers import read_scan
from oreos.sensors.projection import EMPTY, project
from oreos.sim.realism import EFFECTS, Realism
from oreos.sim.version import simulator_digest

TARGETS: dict[str, tuple[str, ...]] = {
    "repetition": ("sc_far", "sc_near"),
    "attitude": ("pitch_deg",),
    "rig": ("empty", "range_0_5", "points"),
    "gardens": ("side_far", "sc_far"),
}
"""The figures each effect is meant to bring closer to the real frames (HDL-64E, KITTI)."""
EFFECT_SENSOR: dict[str, tuple[str, tuple[str, ...]]] = {"rig": ("os1-64-mulran", ("empty", "points"))}
"""Effects measured once more on another sensor whose preset carries them: (sensor, the figures it targets)."""
LABELS: dict[str, str] = {
    "points": "points per scan", "empty": "empty pixels (sensor's image)", "sensor_height_m": "sensor height over "
    "the ground [m]", "ground": "ground points (within 0.25 m of the plane)", "low_clutter": "points 0.3-2 m above "
    "the ground within 20 m", "pitch_deg": "ground plane pitch [deg]", "roll_abs_deg": "ground plane roll, size [deg]",
    "ground_rms_m": "ground spread 4-15 m [m]", "ring_intensity_cv": "per-row intensity spread (CV)",
    "mixed_edges": "depth edges with a return in between", "range_0_5": "range 0-5 m", "range_5_10": "range 5-10 m",
    "range_10_20": "range 10-20 m", "range_20_40": "range 20-40 m", "range_40_120": "range 40-120 m",
    "side_far": "Scan Context bins beside the road 20-40 m away with a point",
    "sc_near": "Scan Context distance, same place 0.5-2 m apart", "sc_far": "Scan Context distance, places 30 m or "
    "more apart", "render_s": "simulation s a scan (median, this run)",
    "empty_above": "empty pixels above the horizon (where the real frames ever return)",
    "empty_below": "empty pixels below the horizon (where the real frames ever return)",
    "fov_covered": "field of view covered (5 x 5 deg cells with a point)", "above_horizon": "points above the "
    "horizon", "range_median_m": "median range [m]", "range_0_3": "range 0-3 m", "range_3_5": "range 3-5 m",
    "range_40_500": "range 40-500 m", "spacing_deg": "angle to the nearest point [deg]",
    "cpu_s": "simulation CPU s a scan (median, this run)",
    "surface_holes": "holes inside one surface (an empty pixel between two returns of one range)",
    "empty_below_uncut": "empty pixels below the horizon, before the near points are cut",
}
AVIA_FRAMES = tuple(range(0, 390, 13))
"""Poses of the simulated loop the Avia is cast at (30 a world)."""


def shared_data() -> Path:
    env = os.environ.get("OREOS_SHARED_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data"


@dataclass
class Case:
    sensor: str
    real_name: str
    real: list[np.ndarray]
    real_xy: np.ndarray
    near_crop_m: float = 0.0
    """The real frames hold no point nearer than this (their dataset's processing): cut simulated scans alike."""
    keep_every: int = 1
    """The real frames kept every n-th return (their SLAM's point filter): thin simulated scans alike."""
    never: np.ndarray | None = None
    """Pixels of the sensor's image empty in every real frame (the rig, the open sky behind): left out of the
    empty pixels above / below the horizon."""


def kitti_case(root: Path) -> Case:
    from oreos.datasets.kitti import kitti_poses_in_lidar_frame, read_calib_tr, read_kitti_poses

    scans, xy = [], []
    for seq, off in (("00", 0.0), ("08", 1e5)):
        T = kitti_poses_in_lidar_frame(read_kitti_poses(root / "kitti" / "poses" / f"{seq}.txt"),
                                       read_calib_tr(root / "kitti" / "sequences" / seq / "calib.txt"))
        for f in sorted((root / "kitti" / "sequences" / seq / "velodyne").glob("*.bin")):
            scans.append(read_scan(f))
            xy.append(T[int(f.stem), :2, 3] + off)
    return Case("hdl64", "KITTI 00 / 08", scans, np.asarray(xy))


KITTI_SIM_FRAMES = (0, 1, 2, 3, 4, 5, 15, 94, 95, 198, 199) + tuple(range(300, 4500, 175))
"""The real 00 frames' poses, then 24 more spread over the drive (more simulated scans: steadier medians)."""


def mulran_case(root: Path, sensor: str) -> Case:
    from oreos.datasets.kitti import read_kitti_poses

    d = root / "mulran" / "KAIST03"
    scans = [read_scan(f) for f in sorted((d / "Scans").glob("*.pcd"))]
    # SC-A-LOAM saved the keyframes without their near points: cut the simulated ones where the real ones start
    crop = float(np.percentile(np.concatenate([np.linalg.norm(s[:, :3], axis=1) for s in scans]), 0.1))
    never = np.stack([project(s, sensor) == EMPTY for s in scans]).all(0)
    return Case(sensor, "MulRan KAIST03", scans, read_kitti_poses(d / "poses.txt")[:len(scans), :2, 3], crop,
                never=never)


def avia_case(root: Path) -> Case:
    """The 457 real Livox Avia keyframes (no pairs: a 70 deg view shares little with a scan 1 m away)."""
    scans = [read_scan(f) for f in sorted((root / "avia" / "hku_mb" / "scans").glob("*.pcd"))]
    return Case("avia", "the hku_mb walk (Livox Avia)", scans, np.zeros((0, 2)))


def hdl32_case(root: Path) -> Case:
    d = root / "hdl32_pair"
    scans = [read_scan(d / "251370668.pcd"), read_scan(d / "251371071.pcd")]
    xy = [[0.0, 0.0], [0.49, 0.11]]  # relative.txt: the second scan 0.49, 0.11 m from the first
    for f in sorted((root / "nclt").rglob("*.bin")):
        scans.append(read_scan(f, fmt="nclt"))
        xy.append([1e5, 0.0])
    return Case("hdl32", "HDL-32E pair + NCLT", scans, np.asarray(xy))


def simulate_case(case: Case, seed: int, realism: Realism, uncut: list[np.ndarray] | None = None
                  ) -> tuple[list[np.ndarray], np.ndarray, list[float]]:
    """Simulated scans of the case's sensor in the world of ``seed``, their positions and render times
    (``uncut``, if given, gets the scans before their near points are cut)."""
    from oreos.sim.sessions import SessionRenderer, build_world, make_trajectory, session_specs
    from oreos.sim.trajectory import LoopSpec, Trajectory, route_of

    if case.sensor == "hdl64":
        traj, frames, k = make_trajectory("kitti00"), KITTI_SIM_FRAMES, None
    elif case.sensor.startswith("os1-64"):
        traj, frames, k = make_trajectory("mulran-kaist03"), tuple(range(21)), 80
    else:
        traj, frames, k = make_trajectory("loop", route_seed=seed, loop_spec=LoopSpec(length_m=400.0, laps=1)), \
            AVIA_FRAMES if case.sensor == "avia" else (0, 1, 100, 101, 200, 201), None
    if k is not None:
        traj = Trajectory(traj.name, traj.poses[:k], traj.times_s[:k], traj.source_frames[:k], traj.Tr, traj.info)
    world = build_world(route_of(traj), seed, **realism.world_kwargs())
    specs = session_specs(world, [traj], case.sensor, 0.0, seed, realism=realism)
    rend = SessionRenderer(world, specs)
    rend.render(0, frames[0])  # the scene of the first block: built before timing
    scans, times = [], []
    for f in frames:
        t0 = time.process_time()
        pts = rend.render(0, f)
        times.append(time.process_time() - t0)
        if uncut is not None:
            uncut.append(pts)
        if case.near_crop_m:
            pts = pts[np.linalg.norm(pts[:, :3], axis=1) >= case.near_crop_m]
        scans.append(R.keep_every(pts, case.keep_every))
    return scans, specs[0].poses[list(frames), :2, 3], times


def figures(scans: list[np.ndarray], xy: np.ndarray, sensor: str, never: np.ndarray | None = None
            ) -> dict[str, list[float]]:
    if sensor == "avia":
        per = [R.fov_figures(s, sensor) | {"spacing_deg": R.angular_spacing_deg(s)} for s in scans]
        return {k: [p[k] for p in per] for k in per[0]}
    per = [R.scan_figures(s, sensor) for s in scans]
    out = {k: [p[k] for p in per] for k in R.FIGURES}
    out.update(R.pair_figures(scans, xy))
    if never is not None:
        ab = [R.empty_above_below(s, sensor, never) for s in scans]
        out["empty_above"], out["empty_below"] = [a for a, _ in ab], [b for _, b in ab]
        out["surface_holes"] = [R.surface_holes(s, sensor, never) for s in scans]
    return out


def sim_figures(case: Case, seeds: list[int], realism: Realism) -> dict[str, list[float]]:
    acc: dict[str, list[float]] = {}
    for seed in seeds:
        uncut: list[np.ndarray] | None = [] if case.never is not None else None
        scans, xy, times = simulate_case(case, seed, realism, uncut)
        for k, v in figures(scans, xy + 1e5 * seed, case.sensor, case.never).items():  # worlds never pair
            acc.setdefault(k, []).extend(v)
        acc.setdefault("render_s", []).extend(times)
        acc.setdefault("world", []).extend([float(seed)] * len(scans))
        if uncut is not None:
            acc.setdefault("empty_below_uncut", []).extend(R.empty_above_below(s, case.sensor, case.never)[1]
                                                           for s in uncut)
    return acc


def fmt(name: str, v: tuple[float, float, float, int], spread: bool = True) -> str:
    if v[3] == 0:
        return "-"
    f = (lambda x: f"{x:,.0f}") if name == "points" else (lambda x: f"{x:.3f}")
    return f"{f(v[0])} ({f(v[1])}-{f(v[2])})" if spread else f(v[0])


def verdict(real: tuple, sim: tuple) -> str:
    if real[3] == 0 or sim[3] == 0:
        return "-"
    if real[1] <= sim[0] <= real[2]:
        return "yes"
    return "close" if abs(sim[0] - real[0]) <= 0.15 * max(abs(real[0]), 1e-3) + 0.02 else "no"


def sensor_table(case: Case, sim: dict[str, list[float]]) -> str:
    real = figures(case.real, case.real_xy, case.sensor, case.never)
    crop = (f"; simulated points nearer than {case.near_crop_m:.1f} m removed, as the real frames have none"
            if case.near_crop_m else "")
    lines = [f"#### `{case.sensor}` against {case.real_name} ({len(case.real)} real frames{crop})", "",
             "| figure | real | simulated | inside real spread? |", "|---|---|---|---|"]
    extra = ["empty_above", "empty_below", "empty_below_uncut", "surface_holes"] if case.never is not None else []
    for k in list(R.FIGURES) + ["sc_near", "sc_far"] + extra:
        r, s = R.summarize(real.get(k, [])), R.summarize(sim.get(k, []))
        lines.append(f"| {LABELS[k]} | {fmt(k, r)} | {fmt(k, s)} | {verdict(r, s)} |")
    if case.never is not None and sim.get("world"):
        w = np.asarray(sim["world"])
        per = [(int(s), *(float(np.median(np.asarray(sim[k])[w == s])) for k in ("points", "empty")))
               for s in sorted(set(w.tolist()))]
        lines += ["", f"The last four rows leave out the {case.never.mean():.1%} of the image that no real frame "
                  "fills. The median of each world: " + "; ".join(f"world {s}: {p:,.0f} points, {e:.3f} empty"
                                                                    for s, p, e in per) + "."]
    return "\n".join(lines)


def avia_table(case: Case, seeds: list[int]) -> str:
    """The Avia's figures, the simulated scans thinned by the n measured on the real keyframes' spacing."""
    real = figures(case.real, case.real_xy, case.sensor)
    spacing = R.summarize(real["spacing_deg"])[0]
    raw = [simulate_case(replace(case, keep_every=1), s, Realism()) for s in seeds]
    tried = {n: float(np.median([R.angular_spacing_deg(R.keep_every(p, n)) for sc, _, _ in raw for p in sc]))
             for n in range(1, 9)}
    n = min(tried, key=lambda k: abs(tried[k] - spacing))
    sims = [R.keep_every(p, n) for sc, _, _ in raw for p in sc]
    sim = figures(sims, np.zeros((0, 2)), case.sensor)
    sim["cpu_s"] = [t for _, _, ts in raw for t in ts]
    pts = np.concatenate(case.real[:50])[:, :3]
    shared = 1.0 - len(np.unique(np.floor(pts / 0.02).astype(np.int64), axis=0)) / len(pts)
    lines = [f"#### `avia` against {case.real_name} ({len(case.real)} real keyframes; simulated scans thinned to "
             f"every {n}th return)", "",
             f"The real keyframes are not on a voxel grid ({shared:.1%} of the points of the first 50 share a 2 cm "
             f"voxel with another, and the distance to the nearest point grows with range): their SLAM kept every "
             f"n-th return. Seen from the sensor a real point's nearest neighbour is {spacing:.3f} deg away "
             f"(median); every simulated scan ({len(sims)}, raw {fmt('points', R.summarize([len(p) for sc, _, _ in raw for p in sc]))} returns) "
             f"is thinned to every n-th return in the pattern's time order, n = {n} giving the nearest angle "
             f"(n = 1..8: " + ", ".join(f"{k}: {v:.3f}" for k, v in tried.items()) + " deg).", "",
             "| figure | real | simulated | inside real spread? |", "|---|---|---|---|"]
    for k in ["points", "spacing_deg", "fov_covered", "above_horizon", "range_median_m"] + [
            f for f in R.FOV_FIGURES if f.startswith("range_") and f != "range_median_m"] + ["cpu_s"]:
        r, s_ = R.summarize(real.get(k, [])), R.summarize(sim.get(k, []))
        lines.append(f"| {LABELS[k]} | {fmt(k, r)} | {fmt(k, s_)} | {verdict(r, s_)} |")
    return "\n".join(lines)


def effects_table(case: Case, seeds: list[int]) -> str:
    real = figures(case.real, case.real_xy, case.sensor)
    stages: list[tuple[str, Realism]] = [("none", Realism.none())]
    cur = Realism.none()
    names = list(EFFECTS)
    for name in names:
        cur = replace(cur, **{name: True})
        stages.append((f"+ {name}", cur))
    sims = [(label, sim_figures(case, seeds, r)) for label, r in stages]
    head = "| figure | real | " + " | ".join(label for label, _ in sims) + " |"
    lines = [head, "|---" * (len(sims) + 2) + "|"]
    for k in list(R.FIGURES) + ["sc_near", "sc_far"]:
        r = R.summarize(real.get(k, []))
        cells = [fmt(k, R.summarize(s.get(k, [])), spread=False) for _, s in sims]
        lines.append(f"| {LABELS[k]} | {fmt(k, r, spread=False)} | " + " | ".join(cells) + " |")
    lines += ["", "| effect | figures it targets | before | after | real | closer? |", "|---|---|---|---|---|---|"]
    for i, name in enumerate(names, start=1):
        for k in TARGETS[name]:
            r = R.summarize(real[k])[0]
            b, a = R.summarize(sims[i - 1][1][k])[0], R.summarize(sims[i][1][k])[0]
            lines.append(f"| {name} | {LABELS[k]} | {fmt(k, (b, b, b, 1), False)} | {fmt(k, (a, a, a, 1), False)} | "
                         f"{fmt(k, (r, r, r, 1), False)} | {'yes' if abs(a - r) < abs(b - r) else '**no**'} |")
    return "\n".join(lines), sims


def other_effects_table(cases: dict[str, Case], seeds: list[int]) -> tuple[str, dict[str, dict[str, list[float]]]]:
    """Before / after of the effects of :data:`EFFECT_SENSOR` on their sensor (and its simulated figures)."""
    lines = ["| effect | sensor, real frames | figure | before | after | real | closer? |", "|---" * 7 + "|"]
    after: dict[str, dict[str, list[float]]] = {}
    for name, (sensor, targets) in EFFECT_SENSOR.items():
        case = cases[sensor]
        real = figures(case.real, case.real_xy, case.sensor)
        before = sim_figures(case, seeds, replace(Realism(), **{name: False}))
        after[sensor] = sim_figures(case, seeds, Realism())
        for k in targets:
            r, b, a = (R.summarize(x[k])[0] for x in (real, before, after[sensor]))
            lines.append(f"| {name} | `{sensor}`, {case.real_name} | {LABELS[k]} | {fmt(k, (b, b, b, 1), False)} | "
                         f"{fmt(k, (a, a, a, 1), False)} | {fmt(k, (r, r, r, 1), False)} | "
                         f"{'yes' if abs(a - r) < abs(b - r) else '**no**'} |")
    return "\n".join(lines), after


def digest() -> str:
    return simulator_digest()[:16]


def write_section(page: Path, key: str, text: str) -> None:
    write_between_markers(page, f"<!-- realism:{key}:start -->", f"<!-- realism:{key}:end -->", f"\n{text}\n")


def save_range_png(path: Path, scans: list[np.ndarray], titles: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(scans), 1, figsize=(14, 1.25 * len(scans) + 0.4), squeeze=False)
    for ax, pts, title in zip(axes[:, 0], scans, titles):
        img = project(pts, "overlapnet")
        ax.imshow(np.where(img == EMPTY, np.nan, img), cmap="turbo", vmin=0, vmax=50, aspect="auto",
                  interpolation="nearest")
        ax.set_title(title + " (colour = range 0-50 m, white = empty)", fontsize=8, loc="left")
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
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--docs", type=Path, default=None)
    ap.add_argument("--with-real", type=Path, default=None)
    ap.add_argument("--only", choices=["sensors"], default=None, help="only the per-sensor tables (no effects, no "
                    "pictures)")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    root = shared_data()
    if not (root / "kitti").is_dir():
        raise SystemExit(f"no real frames under {root}; set OREOS_SHARED_DATA")
    t0 = time.perf_counter()
    kitti = kitti_case(root)
    cases = [kitti, mulran_case(root, "os1-64"), mulran_case(root, "os1-64-mulran"), hdl32_case(root)]
    if a.only is None:
        eff, sims = effects_table(kitti, seeds)
        other, after = other_effects_table({c.sensor: c for c in cases}, seeds)
        eff += "\n\nEffects for other sensors (their presets carry what the effect adds; all other effects on):\n\n" + other
        after[kitti.sensor] = sims[-1][1]
    else:
        eff, after = "", {}
    tables = [sensor_table(c, after[c.sensor] if c.sensor in after else sim_figures(c, seeds, Realism()))
              for c in cases] + [avia_table(avia_case(root), seeds)]
    only = f" --only {a.only}" if a.only else ""
    head = (f"Made by `.venv/bin/python scripts/realism.py --seeds {a.seeds}{only} --docs docs/realism.md` in "
            f"{time.perf_counter() - t0:.0f} s (simulator digest `{digest()}`; worlds {a.seeds}; every cell the "
            f"median with the min-max spread in brackets).")
    print(head, eff, *tables, sep="\n\n")
    if a.docs:
        if a.only is None:
            write_section(a.docs, "effects", head + "\n\n" + eff)
        write_section(a.docs, "sensors", head + "\n\n" + "\n\n".join(tables))
    if a.docs and a.only is None:
        sim, _, _ = simulate_case(kitti, seeds[0], Realism())
        img = a.docs.parent / "img"
        names = [f"simulated HDL-64E at KITTI 00 frame {f}, world seed {seeds[0]}" for f in KITTI_SIM_FRAMES[6:10]]
        save_range_png(img / "sim_range_images.png", sim[6:10], names)
        save_bev_png(img / "sim_bev.png", sim[6:9], [f"simulated, KITTI 00 frame {f} (top view, colour = z)"
                                                     for f in KITTI_SIM_FRAMES[6:9]])
    if a.with_real is not None:
        save_range_png(a.with_real / "real_range_images.png", kitti.real[6:10], ["real KITTI frame"] * 4)
        save_bev_png(a.with_real / "real_bev.png", kitti.real[6:9], ["real KITTI frame"] * 3)


if __name__ == "__main__":
    main()
