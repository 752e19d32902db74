"""``oreos simulate``: drive a simulated LiDAR through a procedural town, write KITTI-layout sessions."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from oreos.cli.common import console, handle_errors, kept_as_it_was, progress
from oreos.sim.realism import EFFECTS


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    @handle_errors
    def simulate_cmd(
        out: Path = typer.Option(..., "--out", "-o", help="Output root: sequences/NN/velodyne/*.bin, poses/NN.txt. New, empty, "
                              "or an earlier simulated root (replaced whole); a real dataset is refused."),
        trajectory: str = typer.Option("kitti00", "--trajectory", "-t",
                                       help="kitti00 (the real KITTI 00 drive), mulran-kaist03 (the real 5.4 km "
                                            "MulRan KAIST03 drive) or loop (a procedural loop)."),
        sessions: int = typer.Option(2, "--sessions", "-n", help="Drives through the same world (one sequence each)."),
        sensor: str = typer.Option("hdl64", "--sensor", "-s", help="Sensor preset (hdl64, hdl32, vlp16, vlp32c, os1-64, os1-64-mulran, os1-128, os0-64) or a YAML sensor file."),
        every: int = typer.Option(5, "--every", "-k", help="Render every K-th pose of the trajectory."),
        seed: int = typer.Option(0, "--seed", help="World seed (towns of different seeds differ)."),
        change: float = typer.Option(0.3, "--change", help="Long-term change between sessions, 0..1."),
        workers: int = typer.Option(2, "--workers", "-j", help="Processes rendering scans."),
        route_seed: int = typer.Option(None, "--route-seed", help="Shape of the loop (default: --seed)."),
        loop_length: float = typer.Option(500.0, "--loop-length", help="Loop: length of the road loop in metres."),
        loop_laps: int = typer.Option(2, "--loop-laps", help="Loop: passes per session (alternating direction)."),
        loop_poses: int = typer.Option(None, "--loop-poses", help="Loop: poses per session before --every."),
        poses: Path = typer.Option(None, "--poses", help="kitti00 / mulran-kaist03: the poses file (default under "
                                   "../shared/data: kitti/poses/00.txt, mulran/KAIST03/trajectory_poses_all.txt)."),
        without: str = typer.Option("", "--without", help="Realism effects to leave out, comma-separated (or all): "
                                    f"{', '.join(EFFECTS)} (docs/realism.md)."),
        frames: int = typer.Option(None, "--frames", help="Render at most this many scans per session."),
        force: bool = typer.Option(False, "--force", help="Replace another kind of oreos output at --out (a map, a "
                                   "demo...); never a folder holding files oreos did not make."),
    ) -> None:
        """Simulate sessions of a town (KITTI odometry layout, readable by the KITTI loader)."""
        from oreos.sim.realism import Realism
        from oreos.sim.sessions import simulate
        from oreos.sim.trajectory import LoopSpec

        from oreos.storage.outputs import check_output

        check_output(out, "sim", force=force, inputs=[poses])
        kept_as_it_was(out)
        spec = LoopSpec(length_m=loop_length, laps=loop_laps, n_poses=loop_poses)
        t0 = time.perf_counter()
        with progress() as bar:
            task = bar.add_task("simulating", total=None, info="building the world")

            def cb(done: int, total: int) -> None:
                bar.update(task, completed=done, total=total, info=f"{done}/{total} scans")

            seqs = simulate(out, trajectory=trajectory, sessions=sessions, sensor=sensor, every=every, seed=seed,
                            change=change, workers=workers, progress=cb, route_seed=route_seed,
                            loop_spec=spec, poses_path=poses, max_frames=frames, force=force,
                            realism=Realism.parse(without))
        dt = time.perf_counter() - t0
        n = sum(len(list((s / "velodyne").glob("*.bin"))) for s in seqs)
        console.print(f"wrote {len(seqs)} sequences, {n} scans to {out} in {dt:.1f} s "
                      f"({dt / max(n, 1):.3f} s per scan)")
