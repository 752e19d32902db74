"""``oreos poses``: the ground truth of scans in the LiDAR frame, as a file evo reads beside ``--poses-out``."""

from __future__ import annotations

from pathlib import Path

import typer

from oreos.cli.common import err_console, handle_errors, on_interrupt
from oreos.cli.localize import PosesFormat, format_lines, poses_format_of
from oreos.cli.options import Gt, GtPoseTopic, Rotate, Topic, TurnSeed


def truth_header(fmt: str, n: int, source: str, timed: bool, rotate: float | str | None, seed: int) -> list[str]:
    """The comment lines of an ``oreos poses`` file: what a row is."""
    turned = ""
    if rotate == "random":
        turned = f", each turned as --rotate random --seed {seed} turns it"
    elif rotate is not None:
        turned = f", each turned as --rotate {rotate:g} turns it"
    return [f"oreos poses: the ground truth of {n} scans, in the order (and with the times) of oreos localize "
            f"--poses-out, from {source}{turned}; each pose is T_world_lidar, the scan's LiDAR frame in its "
            "dataset's world frame (that of a map built from it)", *format_lines(fmt, timed)]


def register(app: typer.Typer) -> None:
    @app.command("poses")
    @handle_errors
    def poses_cmd(
        scans: list[Path] = typer.Argument(..., help="Scans as `oreos localize` takes them: scan files, folders of "
                                           "them (a KITTI sequence, an NCLT session), ROS bags, Velodyne pcaps."),
        out: Path = typer.Option(..., "--out", help="The file to write (for evo_ape): TUM, or KITTI for a .kitti "
                                 "name or --format kitti; an existing file only with --force."),
        poses_format: PosesFormat = typer.Option(None, "--format", help="tum (t x y z qx qy qz qw; default) or kitti "
                                                 "(3x4, no time; the default for a .kitti name)."),
        gt: Gt = "auto",
        pose_topic: GtPoseTopic = None,
        topic: Topic = None,
        rotate: Rotate = None,
        seed: TurnSeed = 0,
        force: bool = typer.Option(False, "--force", help="Replace an existing --out file."),
    ) -> None:
        """Write the ground truth of scans, T_world_lidar, in the LiDAR frame, for evo.

        One row a scan, for exactly the scans that `oreos localize MAP SCANS
        --poses-out` localizes, in its order and with its times (TUM), so
        `evo_ape tum truth.tum loc.tum` compares them. The truth is each
        scan's own dataset's by default (--gt auto: a KITTI sequence's
        poses/NN.txt turned into the LiDAR frame with calib.txt, a folder's
        poses.txt; a bag's from --pose-topic), or --gt FILE. With the
        --rotate and --seed of the localize run, the truth turns as its scans
        did.
        """
        from oreos.cli.localize_inputs import expand_folders, open_bags
        from oreos.cli.localize_truth import judged_runs
        from oreos.io.trajectory_writers import StampedPose, check_trajectory_out, write_trajectory

        check_trajectory_out(out, force=force, inputs=scans, option="--out")
        on_interrupt(f"--out {out} was not written (nothing half-written is kept)")
        scans = expand_folders(scans)
        bags = open_bags(scans, topic)
        try:
            runs, judge = judged_runs(None, scans, bags, gt, pose_topic, rotate, seed)
        finally:
            for bag in bags.values():
                bag.close()
        assert judge.truth is not None  # gt is never None here: auto by default
        fmt = poses_format_of(out, poses_format)
        timed = all(q.time_s is not None for q in runs)
        rows = [StampedPose(q.time_s if timed else float(i), T) for i, (q, T) in enumerate(zip(runs, judge.truth.poses))]
        write_trajectory(out, rows, fmt, truth_header(fmt, len(rows), judge.truth.source, timed, rotate, seed))
        err_console.print(f"wrote {out}: {len(rows)} true poses ({fmt.upper()}"
                          f"{'' if fmt == 'kitti' else ', t = ' + ('time' if timed else 'scan index')}) from "
                          f"{judge.truth.source}", highlight=False, soft_wrap=True)
