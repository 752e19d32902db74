"""``oreos simulate``: drive a simulated LiDAR through a procedural town, write KITTI-layout sessions."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from oreos.cli.common import console, handle_errors, kept_as_it_was, progress
from oreos.cli.options import MAX_PROCESSES, MAX_SEED, ForceOutput, RenderSensor, float_option, int_option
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
        sessions: int = int_option(2, "--sessions", "-n", lo=1, hi=1000, help="Drives through the same world (one "
                                   "sequence each)."),
        sensor: RenderSensor = "hdl64",
        every: int = int_option(5, "--every", "-k", lo=1, hi=1000, help="Render every K-th pose of the trajectory."),
        seed: int = int_option(0, "--seed", lo=0, hi=MAX_SEED, help="World seed (towns of different seeds differ)."),
        change: float = float_option(0.3, "--change", lo=0.0, hi=1.0, help="Long-term change between sessions, 0..1."),
        workers: int = int_option(2, "--workers", "-j", lo=1, hi=MAX_PROCESSES, help="Processes rendering scans."),
        route_seed: int = int_option(None, "--route-seed", lo=0, hi=MAX_SEED, help="Shape of the loop (default: "
                                     "--seed)."),
        loop_length: float = float_option(500.0, "--loop-length", lo=60.0, hi=20_000.0, unit="m",
                                          help="Loop: length of the road loop in metres."),
        loop_laps: int = int_option(2, "--loop-laps", lo=1, hi=1000, help="Loop: passes per session (alternating "
                                    "direction)."),
        loop_poses: int = int_option(None, "--loop-poses", lo=2, hi=1_000_000, help="Loop: poses per session before "
                                     "--every."),
        poses: Path = typer.Option(None, "--poses", help="kitti00 / mulran-kaist03: the poses file (default under "
                                   "../shared/data: kitti/poses/00.txt, mulran/KAIST03/trajectory_poses_all.txt)."),
        without: str = typer.Option("", "--without", help="Realism effects to leave out, comma-separated (or all): "
                                    f"{', '.join(EFFECTS)} (docs/realism.md)."),
        frames: int = int_option(None, "--frames", lo=1, hi=1_000_000, help="Render at most this many scans per "
                                 "session."),
        force: ForceOutput = False,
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
