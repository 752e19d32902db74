"""``oreos build-map``: describe a dataset's scans into a place map folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from oreos.cli.common import console, count, handle_errors, kept_as_it_was, progress
from oreos.cli.options import (Arch, BuildWeights, DataSensor, EveryM, ForceOutput, Frames, Poses, PoseTopic, Topic,
                               VoxelM, int_option)


def register(app: typer.Typer) -> None:
    @app.command("build-map")
    @handle_errors
    def build_map_cmd(
        data: Path = typer.Argument(None, help="Dataset with poses: a KITTI sequence folder (real or simulated), an NCLT session, a folder of scans, "
                                    "a ROS bag (.bag, .mcap, a rosbag2 folder; needs pip install 'oreos[ros]'), "
                                    "a Velodyne .pcap, or one map cloud (.pcd/.ply/.npy/.bin) with --poses."),
        out: Path = typer.Option(..., "--out", "-o", help="Map folder to write: new, empty, or an oreos map (replaced whole). "
                                "A folder holding files oreos did not make is refused."),
        frames: Frames = None,
        every_m: EveryM = 1.0,
        weights: BuildWeights = None,
        arch: Arch = None,
        sensor: DataSensor = None,
        voxel_m: VoxelM = 0.75,
        force: ForceOutput = False,
        topic: Topic = None,
        pose_topic: PoseTopic = None,
        poses: Poses = None,
        from_cloud: Path = typer.Option(None, "--from-cloud", help="A prebuilt point-cloud map (.pcd/.ply/.npy/.bin of "
                                        "a whole area, in the frame of --poses): each pose's scan is rendered from it "
                                        "(the same as giving the cloud as DATA)."),
        engine: str = typer.Option("local", "--engine", help="local (this process) or ray (a Ray Data pipeline: "
                                   "pip install 'oreos[distributed]'); both write the same map."),
        address: str = typer.Option(None, "--address", help="--engine ray: a running Ray cluster (HEAD:6379 of "
                                    "`ray start --head`, ray://HEAD:10001, or auto); default: a local Ray here."),
        ray_cpus: int = int_option(None, "--ray-cpus", lo=1, hi=4096, help="--engine ray without --address: CPUs "
                                   "of the local Ray (default 2)."),
        ray_workers: int = int_option(None, "--ray-workers", lo=1, hi=4096, help="--engine ray: copies of the model "
                                      "describing scans (default: one a CPU of the Ray cluster, one a GPU where it "
                                      "has GPUs)."),
    ) -> None:
        """Build a place map: pose, descriptors and a downsampled cloud of each place."""
        from oreos.map.frames import world_frame
        from oreos.storage.outputs import check_output, locked

        data = _data_or_cloud(data, from_cloud, poses)
        ray = _ray_options(engine, address, ray_cpus, ray_workers)
        check_output(out, "map", force=force, inputs=[data, weights, poses])
        kept_as_it_was(out)
        source = dataset_options(data, topic, pose_topic, poses)
        with locked(out):
            pm, dataset = _build(data, weights, arch, sensor, frames, every_m, voxel_m, source, ray)
            pm.info["world_frame"] = world_frame(dataset, poses=poses, pose_topic=pose_topic)  # with its pose source
            pm.save(out, force=force)
        size = sum(p.stat().st_size for p in out.iterdir())
        console.print(
            f"wrote [bold]{out}[/]: {count(len(pm), 'place')} from {dataset.name} ({pm.model['arch']}, sensor {pm.sensor.name}), "
            f"{size / 1e6:.1f} MB on disk, {pm.info['scans_per_s']} scans/s",
            highlight=False, soft_wrap=True,  # one line, however long the path: a script can grep it
        )
        note = other_scans_note(pm.info, pm.sensor)
        if note:
            console.print(f"[yellow]note:[/] {note}", highlight=False, soft_wrap=True)


def other_scans_note(build: dict[str, Any], sensor: Any) -> str:
    """For a map whose scans do not fit its sensor (judged as a query is, :mod:`oreos.sensors.fit`, on the scans'
    medians): how they fit it, and that queries are checked against them (``""`` when they fit)."""
    from oreos.map.describe import reference_fit
    from oreos.sensors.fit import ScanFit, misfit

    ref = reference_fit(build)
    _, why = misfit(ScanFit(ref.outside_fov, ref.row_share, 1.0, 0.0), sensor, checks=("outside", "rows"))
    if not why:
        return ""
    return (f"these scans are not {sensor.name}'s: {100 * ref.outside_fov:.0f}% of their points lie outside its field "
            f"of view and they fill {round(ref.row_share * sensor.rows)} of its {sensor.rows} image rows (median); "
            "queries are checked against these scans. If they are another LiDAR's, give it with --sensor (a preset, "
            "or the file `oreos sensor detect SCAN --out my_lidar.yaml` writes) (docs/cross_sensor.md)")


def _data_or_cloud(data: Path | None, from_cloud: Path | None, poses: Path | None) -> Path:
    """The dataset path: DATA, or the map cloud of --from-cloud (which needs --poses)."""
    from oreos.errors import ConfigError

    if from_cloud is None:
        if data is None:
            raise ConfigError("give the dataset (DATA) or a map cloud with --from-cloud MAP.pcd --poses FILE")
        return data
    if data is not None:
        raise ConfigError(f"give the dataset {data} or --from-cloud {from_cloud}, not both")
    if from_cloud.suffix.lower() not in (".pcd", ".ply", ".npy", ".bin") or from_cloud.is_dir():
        raise ConfigError(f"--from-cloud {from_cloud}: a map cloud is one .pcd, .ply, .npy or .bin file")
    if poses is None:
        raise ConfigError(f"--from-cloud {from_cloud}: give the places' poses with --poses FILE (KITTI or TUM)")
    return from_cloud


def dataset_options(data: Path, topic: str | None, pose_topic: str | None, poses: Path | None) -> dict[str, Any]:
    """The keyword arguments of ``open_dataset`` for the bag / poses options; refuses those that do not apply."""
    from oreos.datasets.factory import guess_dataset_format
    from oreos.datasets.bag_reader import is_bag
    from oreos.errors import ConfigError

    bag = is_bag(data)
    if not bag and (topic or pose_topic):
        raise ConfigError(f"{data}: --topic and --pose-topic are for ROS bags (.bag, .mcap, a rosbag2 folder)")
    if poses is not None and not bag and data.is_dir() and guess_dataset_format(data) != "folder":
        raise ConfigError(f"{data}: --poses is for a bag or a folder of scans; KITTI and NCLT poses are found in their layout")
    if bag and pose_topic and poses is not None:
        raise ConfigError("give poses from a topic (--pose-topic) or a file (--poses), not both")
    if bag:
        return {"topic": topic, "pose_topic": pose_topic, "poses_file": poses}
    return {} if poses is None else {"poses_file": poses}


def check_frames(dataset: Any, frames: str | None) -> None:
    """Refuse a ``--frames`` that selects none of ``dataset``'s frames or runs past its last (one error line,
    before a progress bar starts)."""
    if frames is not None:
        from oreos.map.describe import select_frames

        select_frames(dataset, frames, None)


def _ray_options(engine: str, address: str | None, cpus: int | None, workers: int | None) -> Any:
    """The options of ``--engine ray`` (None for the local engine); refuses Ray options without it."""
    from oreos.errors import ConfigError

    if engine not in ("local", "ray"):
        raise ConfigError(f"--engine must be local or ray, got {engine!r}")
    if engine == "local":
        if address or workers is not None or cpus is not None:
            raise ConfigError("--address, --ray-cpus and --ray-workers are for --engine ray")
        return None
    if address and cpus is not None:
        raise ConfigError("--ray-cpus is for the local Ray that build-map starts; a cluster at --address has its own")
    from oreos.distributed import require_ray
    from oreos.distributed.ray_build import RayBuildOptions

    require_ray()
    return RayBuildOptions(address=address, num_cpus=2 if cpus is None else cpus, workers=workers)


def _build(data: Path, weights: Path | None, arch: str | None, sensor: str | None, frames: str | None,
           every_m: float, voxel_m: float, source: dict[str, Any] | None = None,
           ray: Any = None) -> tuple[Any, Any]:
    """The place map of ``data`` (with a progress bar) and the dataset it came from; on Ray with ``ray``
    (:class:`~oreos.distributed.ray_build.RayBuildOptions`)."""
    from oreos.datasets.factory import open_dataset
    from oreos.localization.localizer import load_model
    from oreos.map.place_map import PlaceMap

    model = load_model(weights, arch)
    dataset = open_dataset(data, sensor=sensor, **(source or {}))
    try:
        if dataset.poses is None and hasattr(dataset, "pose_topics"):  # a bag read without a pose source
            from oreos.errors import DatasetError

            found = ", ".join(dataset.pose_topics()) or "none"
            raise DatasetError(f"{data}: a map needs the pose of every scan; give --pose-topic TOPIC (pose topics in "
                               f"the bag: {found}) or --poses FILE (TUM, matched by time)")
        check_frames(dataset, frames)
        with progress() as bar:
            task = bar.add_task("describing", total=None, info="")

            def on_progress(done: int, total: int) -> None:
                bar.update(task, completed=done, total=total, info=f"{done}/{total} places")

            if ray is None:
                pm = PlaceMap.build(dataset, model, every_m=every_m or None, frames=frames, sensor=sensor,
                                    cloud_voxel_m=voxel_m, on_progress=on_progress)
            else:
                from oreos.distributed.ray_build import build_map_ray, source_of

                bar.update(task, info="starting Ray" if ray.address is None else f"joining Ray at {ray.address}")
                pm = build_map_ray(dataset, source_of(data, sensor, source), model, ray, every_m=every_m or None,
                                   frames=frames, cloud_voxel_m=voxel_m, on_progress=on_progress)
    finally:
        if hasattr(dataset, "close"):
            dataset.close()
    return pm, dataset
