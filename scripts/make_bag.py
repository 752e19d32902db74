"""Write a dataset's scans and poses as a ROS bag, to try the bag input of ``oreos build-map`` / ``oreos localize``.

    python scripts/make_bag.py ../shared/data/kitti/sequences/00 drive.bag [--kind ros1|db3|mcap|bare-mcap]
        [--frames 0-5] [--topic /velodyne_points] [--pose-topic /odom] [--t0-s 1700000000] [--tum gt.tum]

Each scan is a ``sensor_msgs/PointCloud2`` (x y z intensity float32) on
``--topic``, stamped ``t0 + its time`` (KITTI ``times.txt``, else 0.1 s apart),
with a ``nav_msgs/Odometry`` of its pose (``T_world_lidar``) at the same stamp
on ``--pose-topic``; ``--tum FILE`` writes the same poses as a TUM file by
stamp (for ``build-map --poses`` or ``evo_ape``). Needs ``pip install 'oreos[ros]'``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from oreos.datasets.factory import open_dataset
from oreos.errors import OreosError
from oreos.io.bag_writer import KINDS, scans_bag
from oreos.io.trajectory_writers import StampedPose, write_trajectory
from oreos.map.place_map import parse_frames


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", type=Path, help="a dataset with poses (KITTI sequence, folder of scans with poses.txt)")
    ap.add_argument("out", type=Path, help="the bag to write (a new path)")
    ap.add_argument("--kind", choices=KINDS, default="ros1")
    ap.add_argument("--frames", help="frame numbers, e.g. 0-5 (default: all)")
    ap.add_argument("--topic", default="/velodyne_points")
    ap.add_argument("--pose-topic", default="/odom")
    ap.add_argument("--t0-s", type=float, default=1_700_000_000.0, help="the stamp of time 0 [s]")
    ap.add_argument("--tum", type=Path, help="also write the poses to this TUM file (t = the stamps)")
    args = ap.parse_args(argv)
    try:
        for out in (args.out, args.out.with_suffix(".bag"), args.tum):
            if out is not None and out.exists():
                raise OreosError(f"{out}: exists; give a new path")
        if args.kind != "ros1" and args.out.suffix == ".bag":
            raise OreosError(f"{args.out}: a {args.kind} bag is a rosbag2 folder; name it without .bag")
        ds = open_dataset(args.data)
        if ds.poses is None:
            raise OreosError(f"{args.data}: no poses to write")
        wanted = set(parse_frames(args.frames)) if args.frames else None
        keep = [i for i, f in enumerate(ds.frame_ids) if wanted is None or f in wanted]
        if not keep:
            raise OreosError(f"{args.data}: no frame among {args.frames}")
        times = ds.times_s if ds.times_s is not None else 0.1 * np.asarray(ds.frame_ids, dtype=np.float64)
        stamps = [int(round((args.t0_s + float(times[i])) * 1e9)) for i in keep]
        path = scans_bag(args.out, args.kind, [ds.read_points(i) for i in keep], stamps, [ds.poses[i] for i in keep],
                         topic=args.topic, pose_topic=args.pose_topic)
        if args.tum is not None:
            rows = [StampedPose(t_ns / 1e9, np.asarray(ds.poses[i])) for t_ns, i in zip(stamps, keep)]
            write_trajectory(args.tum, rows, "tum", [f"T_world_lidar of the scans of {path} at their header stamps"])
    except OreosError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}: {len(keep)} scans on {args.topic} and their poses on {args.pose_topic} ({args.kind})"
          + (f"; the poses also to {args.tum} (TUM)" if args.tum else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
