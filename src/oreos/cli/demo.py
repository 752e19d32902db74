"""``oreos demo``: the whole pipeline on a simulated town, no arguments, no downloads.

1. Simulate a small town and drive it twice (:func:`oreos.sim.sessions.simulate`):
   session 0 is the map drive, session 1 a later drive with long-term change.
2. Load the shipped weights, build the place map from session 0.
3. Localize every session-1 scan, each turned to a random heading.
4. Print place recall, localization recall, yaw errors and per-stage latency;
   write a trajectory PNG (correct / wrong / failed matches), a PNG of recall
   against the query heading, and a JSON of every query.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from oreos.cli.common import console, count, handle_errors, kept_as_it_was, progress
from oreos.cli.options import MAX_SEED, K, Arch, BuildWeights, ForceOutput, int_option
# the demo's criteria, written once (docs/paper.md sets them beside the paper protocol's)
from oreos.evaluation.demo_protocol import DEMO_HEADINGS_DEG, DEMO_K
from oreos.evaluation.demo_protocol import DEMO_PLACE_RADIUS_M as PLACE_RADIUS_M
from oreos.evaluation.demo_protocol import DEMO_POSE_TOL_DEG as POSE_TOL_DEG
from oreos.evaluation.demo_protocol import DEMO_POSE_TOL_M as POSE_TOL_M

DEMO_SEED = 20191
LOOP_LENGTH_M = 240.0
EVERY = 3


def _simulate(sim_dir: Path, seed: int, bar: Any, earlier: Path) -> tuple[Path, Path, bool]:
    """Session folders (map, query); reuses the identical simulation ``earlier`` (the last demo's), hard-linked."""
    from oreos.sim.sessions import simulate
    from oreos.sim.trajectory import LoopSpec

    want = {"seed": seed, "trajectory": "loop", "sessions": 2, "sensor": "hdl64", "every": EVERY}
    info_path = earlier / "simulation.json"
    if info_path.is_file():
        try:
            info = json.loads(info_path.read_text())
            if all(info.get(k) == v for k, v in want.items()) and info.get("world", {}).get("route_m") == LOOP_LENGTH_M:
                _link_tree(earlier, sim_dir)
                return sim_dir / "sequences" / "00", sim_dir / "sequences" / "01", True
        except (OSError, json.JSONDecodeError, AttributeError):
            pass
    task = bar.add_task("simulating", total=None, info="2 sessions")
    seqs = simulate(sim_dir, trajectory="loop", sessions=2, sensor="hdl64", every=EVERY, seed=seed, change=0.3,
                    workers=2, loop_spec=LoopSpec(length_m=LOOP_LENGTH_M, laps=1),
                    progress=lambda d, t: bar.update(task, completed=d, total=t, info=f"{d}/{t} scans"))
    return seqs[0], seqs[1], False


def _link_tree(src: Path, dst: Path) -> None:
    """Copy the folder ``src`` to ``dst`` as hard links (files are never changed in place), or copies."""
    import os
    import shutil

    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src, dst, copy_function=link)


def _plots(out: Path, map_xy: np.ndarray, rows: list[dict[str, Any]]) -> tuple[Path, Path]:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oreos.storage.atomic import atomic_write_bytes

    def save(fig: Any, path: Path) -> Path:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        atomic_write_bytes(path, buf.getvalue())
        return path

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(map_xy[:, 0], map_xy[:, 1], "-", color="0.6", lw=1, label="map drive (session 0)")
    ax.plot(map_xy[:, 0], map_xy[:, 1], ".", color="0.6", ms=3)
    for kind, color, label in (("correct", "tab:green", "correct"), ("wrong", "tab:red", "wrong (reported success)"),
                               ("failed", "tab:orange", "not localized (success=False)")):
        sel = [r for r in rows if r["outcome"] == kind]
        if not sel:
            continue
        gt = np.array([[r["gt_x"], r["gt_y"]] for r in sel])
        ax.plot(gt[:, 0], gt[:, 1], "o", color=color, ms=5, label=f"{label}: {len(sel)}")
        for r in sel:
            place = r["candidate"] if r["candidate"] >= 0 else (r.get("best_guess") or {}).get("candidate", -1)
            if place >= 0 and kind != "correct":  # a failure's place: its best guess (no pose of its own)
                c = map_xy[place]
                ax.plot([r["gt_x"], c[0]], [r["gt_y"], c[1]], "-", color=color, lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("oreos demo: session-1 queries at random headings")
    ax.legend(loc="best", fontsize=8)
    traj = save(fig, out / "trajectory.png")

    bins = np.arange(0, 361, 45)
    head = np.array([r["heading_deg"] % 360 for r in rows])
    loc_ok = np.array([r["outcome"] == "correct" for r in rows])
    place_ok = np.array([r["place_ok"] for r in rows])
    centers, rec_loc, rec_place, counts = [], [], [], []
    for a, b in zip(bins[:-1], bins[1:]):
        m = (head >= a) & (head < b)
        centers.append(0.5 * (a + b))
        counts.append(int(m.sum()))
        rec_loc.append(100 * loc_ok[m].mean() if m.any() else np.nan)
        rec_place.append(100 * place_ok[m].mean() if m.any() else np.nan)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(centers, rec_place, "o-", label=f"place recall@1 (within {PLACE_RADIUS_M:g} m)")
    ax.plot(centers, rec_loc, "s-", label=f"localized within {POSE_TOL_M:g} m / {POSE_TOL_DEG:g} deg")
    for c, n in zip(centers, counts):
        ax.annotate(f"n={n}", (c, 3), ha="center", fontsize=7, color="0.4")
    ax.set_xticks(bins)
    ax.set_ylim(0, 105)
    ax.set_xlabel("query heading relative to its recorded heading [deg]")
    ax.set_ylabel("recall [%]")
    ax.set_title("recall against query heading")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 0.08), fontsize=8)
    ax.grid(alpha=0.3)
    rec = save(fig, out / "recall_vs_heading.png")
    return traj, rec


def register(app: typer.Typer) -> None:
    @app.command("demo")
    @handle_errors
    def demo_cmd(
        arch: Arch = None,
        out: Path = typer.Option(Path("demo_out"), "--out", "-o", help="Folder for the simulation, map, figures: "
                                 "new, empty or an earlier demo's (replaced whole, its simulation reused)."),
        seed: int = int_option(DEMO_SEED, "--seed", lo=0, hi=MAX_SEED, help="World and heading seed."),
        k: K = DEMO_K,
        weights: BuildWeights = None,
        force: ForceOutput = False,
    ) -> None:
        """Simulate a town twice, map the first drive, localize the second at random headings."""
        import torch

        from oreos.datasets.factory import open_dataset
        from oreos.geometry import rot_z, rotate_points_yaw, wrap_deg, yaw_deg_of
        from oreos.localization.localizer import STAGES, Localizer, LocalizerConfig, load_model
        from oreos.map.place_map import PlaceMap
        from oreos.storage.outputs import check_output, output_dir

        t_start = time.perf_counter()
        torch.set_num_threads(1)  # measured faster than 2 on this shared 2-core machine (describe 5 vs 12-20 ms)
        check_output(out, "demo", force=force, inputs=[weights])
        kept_as_it_was(out)
        model = load_model(weights, arch)
        model_arch = model.config.arch
        with output_dir(out, "demo", force=force, inputs=[weights]) as work:
            with progress() as bar:
                t0 = time.perf_counter()
                map_seq, query_seq, reused = _simulate(work / "sim", seed, bar, out / "sim")
                sim_s = time.perf_counter() - t0
                map_ds, query_ds = open_dataset(map_seq), open_dataset(query_seq)
                task = bar.add_task("building map", total=len(map_ds), info="")
                t0 = time.perf_counter()
                pm = PlaceMap.build(map_ds, model, every_m=None,
                                    on_progress=lambda d, t: bar.update(task, completed=d, total=t, info=f"{d}/{t}"))
                build_s = time.perf_counter() - t0
                loc_dir = pm.save(work / "map")
                loc = Localizer.load(loc_dir, model, LocalizerConfig(k=k))
                rng = np.random.default_rng(seed)
                headings = rng.uniform(*DEMO_HEADINGS_DEG, len(query_ds))
                rows: list[dict[str, Any]] = []
                map_xy = pm.positions_xy()
                task = bar.add_task("localizing", total=len(query_ds), info="")
                for i in range(len(query_ds)):
                    a = float(headings[i])
                    points = rotate_points_yaw(query_ds.read_points(i), a)
                    T_gt = query_ds.poses[i] @ rot_z(-a)  # the turned sensor's pose
                    res = loc.localize(points)
                    gt_yaw = yaw_deg_of(T_gt)
                    pos_err = float(np.hypot(res.x_m - T_gt[0, 3], res.y_m - T_gt[1, 3])) if res.candidate >= 0 else float("nan")
                    yaw_err = abs(float(wrap_deg(res.yaw_deg - gt_yaw))) if res.candidate >= 0 else float("nan")
                    yaw_err_model = abs(float(wrap_deg(res.yaw_estimate_deg - gt_yaw))) if res.candidate >= 0 else float("nan")
                    place_ok = bool(res.candidates) and float(np.hypot(*(map_xy[res.candidates[0].index] - T_gt[:2, 3]))) <= PLACE_RADIUS_M
                    correct = res.success and pos_err <= POSE_TOL_M and yaw_err <= POSE_TOL_DEG
                    outcome = "correct" if correct else ("wrong" if res.success else "failed")
                    rows.append({
                        "frame_id": int(query_ds.frame_ids[i]), "heading_deg": a, "gt_x": float(T_gt[0, 3]),
                        "gt_y": float(T_gt[1, 3]), "gt_yaw_deg": gt_yaw, "place_ok": place_ok, "outcome": outcome,
                        "pos_err_m": pos_err, "yaw_err_deg": yaw_err, "yaw_err_before_icp_deg": yaw_err_model,
                        "nearest_map_m": float(np.hypot(*(map_xy - T_gt[:2, 3]).T).min()),
                        **res.to_json_dict(), "icp_tries": res.icp_tries,
                    })
                    bar.update(task, completed=i + 1, info=f"{sum(r['outcome'] == 'correct' for r in rows)} correct")
            _plots(work, map_xy, rows)
            from oreos.storage.atomic import atomic_write_json

            n = len(rows)
            n_correct = sum(r["outcome"] == "correct" for r in rows)
            n_wrong = sum(r["outcome"] == "wrong" for r in rows)
            place_rec = 100.0 * np.mean([r["place_ok"] for r in rows])
            yaw_pre = np.array([r["yaw_err_before_icp_deg"] for r in rows if r["place_ok"]])
            yaw_post = np.array([r["yaw_err_deg"] for r in rows if r["outcome"] == "correct"])
            pos_post = np.array([r["pos_err_m"] for r in rows if r["outcome"] == "correct"])
            lat = {s: np.array([r["timings_ms"].get(s, 0.0) for r in rows if r["icp_tries"] > 0]) for s in STAGES}
            summary = {
                "arch": model_arch, "weights_sha256": pm.model["weights_sha256"], "seed": seed,
                "map_places": len(pm), "queries": n, "place_recall_at1_pct": place_rec,
                "localized_pct": 100.0 * n_correct / n, "wrong_successes": n_wrong,
                "failed": n - n_correct - n_wrong,
                "yaw_err_before_icp_deg": {"mean": float(np.mean(yaw_pre)) if len(yaw_pre) else None,
                                           "median": float(np.median(yaw_pre)) if len(yaw_pre) else None},
                "yaw_err_after_icp_deg_mean": float(np.mean(yaw_post)) if len(yaw_post) else None,
                "pos_err_after_icp_m_mean": float(np.mean(pos_post)) if len(pos_post) else None,
                "latency_ms_median": {s: float(np.median(v)) if len(v) else None for s, v in lat.items()},
                "latency_ms_p90": {s: float(np.percentile(v, 90)) if len(v) else None for s, v in lat.items()},
                "simulation_s": sim_s, "simulation_reused": reused, "map_build_s": build_s,
                "total_s": time.perf_counter() - t_start,
            }
            atomic_write_json(work / "demo_results.json", {"summary": summary, "queries": rows})

        from rich.table import Table

        console.print(f"\n[bold]oreos demo[/] ({model_arch}): map of {count(len(pm), 'place')} from session 0, "
                      f"{n} session-1 queries at random headings", highlight=False)
        console.print(f"  place recall@1 (within {PLACE_RADIUS_M:g} m): [bold]{place_rec:.1f}%[/]", highlight=False)
        console.print(f"  localized within {POSE_TOL_M:g} m / {POSE_TOL_DEG:g} deg: [bold]{100.0 * n_correct / n:.1f}%[/] "
                      f"({n_correct}/{n}); wrong poses reported as success: {n_wrong}; "
                      f"not localized (success=False): {n - n_correct - n_wrong}", highlight=False)
        if len(yaw_pre):
            console.print(f"  yaw error before ICP (model, right places): mean {np.mean(yaw_pre):.2f} deg, "
                          f"median {np.median(yaw_pre):.2f} deg", highlight=False)
        if len(yaw_post):
            console.print(f"  after ICP (correct ones): mean {np.mean(yaw_post):.3f} deg, {np.mean(pos_post):.3f} m",
                          highlight=False)
        table = Table(title="latency per query [ms] (this machine, 1 thread)")
        table.add_column("stage")
        table.add_column("median", justify="right")
        table.add_column("p90", justify="right")
        for s in STAGES:
            if len(lat[s]):
                table.add_row(s, f"{np.median(lat[s]):.2f}", f"{np.percentile(lat[s], 90):.2f}")
        console.print(table)
        console.print(f"simulation {'reused' if reused else f'{sim_s:.0f} s'}, map build {build_s:.1f} s, "
                      f"total {time.perf_counter() - t_start:.0f} s", highlight=False)
        console.print(f"wrote: {out / 'sim'} (simulated sessions), {out / 'map'} (place map), "
                      f"{out / 'trajectory.png'}, {out / 'recall_vs_heading.png'}, "
                      f"{out / 'demo_results.json'}", highlight=False)
