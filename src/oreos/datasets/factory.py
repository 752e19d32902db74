"""One entry point that guesses a dataset's format from a path, as a user points at a folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from oreos.datasets.base import ScanDataset, sequence_folders
from oreos.errors import DatasetError

DATASET_FORMATS = ("kitti", "nclt", "folder", "rosbag", "pcap", "cloud")


def guess_dataset_format(path: Path) -> str:
    if (path / "velodyne").is_dir():
        return "kitti"
    if (path / "velodyne_sync").is_dir():
        return "nclt"
    if (path / "sequences").is_dir():
        seqs = [p.name for p in sequence_folders(path)]
        raise DatasetError(
            f"{path}: a KITTI root; point at one sequence, e.g. {path / 'sequences' / (seqs[0] if seqs else '00')}"
        )
    return "folder"


def open_dataset(path: str | Path, *, fmt: str | None = None, sensor: str | None = None, **kwargs) -> ScanDataset:
    """Open a KITTI sequence, an NCLT session, a folder of scans, a ROS bag or a Velodyne pcap.

    ``fmt`` forces a format (``kitti``, ``nclt``, ``folder``); ``sensor`` names
    the sensor preset (defaults: hdl64 for KITTI, hdl32 for NCLT). A bag
    (``.bag``, ``.mcap``, a rosbag2 folder) takes ``topic``, ``pose_topic``,
    ``poses_file``: see :mod:`oreos.datasets.rosbag`; a Velodyne ``.pcap`` takes ``model``,
    ``poses_file``: see :mod:`oreos.datasets.pcap`. One cloud file (``.pcd``, ``.ply``, ``.npy``,
    ``.bin``) with a ``poses_file`` is a prebuilt map: each pose's scan is rendered from it, see
    :mod:`oreos.datasets.cloud_map`.
    """
    from oreos.datasets.bag_reader import is_bag

    path = Path(path)
    if fmt == "rosbag" or (fmt is None and is_bag(path)):
        from oreos.datasets.rosbag import RosbagDataset

        return RosbagDataset(path, sensor=sensor, **kwargs)
    from oreos.datasets.pcap import is_pcap

    if fmt == "pcap" or (fmt is None and is_pcap(path)):
        from oreos.datasets.pcap import VelodynePcapDataset

        return VelodynePcapDataset(path, sensor=sensor, **kwargs)
    if not path.exists():  # after bags and pcaps: a missing one gets its reader's message, as in localize
        raise DatasetError(f"{path}: no such dataset folder")
    cloud = path.suffix.lower() in (".pcd", ".ply", ".npy", ".bin")
    if not path.is_dir() and cloud and fmt in (None, "cloud") and kwargs.get("poses_file") is not None:
        from oreos.datasets.cloud_map import CloudMapDataset

        return CloudMapDataset(path, kwargs.pop("poses_file"), sensor=sensor, **kwargs)
    if not path.is_dir():
        hint = ("; one cloud file with the poses of places (--poses FILE) is a prebuilt map to render them from"
                if cloud else "")
        raise DatasetError(f"{path}: a dataset is a folder (a KITTI sequence, an NCLT session or a folder of scans), "
                           f"a ROS bag or a Velodyne .pcap{hint}")
    fmt = fmt or guess_dataset_format(path)
    if fmt == "kitti":
        from oreos.datasets.kitti import KittiSequence

        return KittiSequence(path, sensor=sensor or simulated_sensor(path) or "hdl64", **kwargs)
    if fmt == "nclt":
        from oreos.datasets.nclt import NcltSession

        return NcltSession(path, sensor=sensor or "hdl32", **kwargs)
    if fmt == "folder":
        from oreos.datasets.folder import FolderDataset

        return FolderDataset(path, sensor=sensor, **kwargs)
    raise DatasetError(f"unknown dataset format {fmt!r}; choose one of {', '.join(DATASET_FORMATS)}")


def simulated_sensor(seq: Path) -> Any:
    """The LiDAR a simulated sequence (``ROOT/sequences/NN``) was made with, from its root's ``simulation.json``:
    the preset's name, or the whole sensor of a sensor file; None for a sequence that is not simulated."""
    import json

    from oreos.errors import OreosError
    from oreos.sensors.file import sensor_from_record
    from oreos.sensors.presets import SENSORS

    meta = Path(seq).parent.parent / "simulation.json"
    try:
        record = json.loads(meta.read_text(encoding="utf-8")).get("sensor_definition")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(record, dict):
        return None
    try:
        sensor = sensor_from_record(record, meta)
    except OreosError:
        return None
    return sensor.name if SENSORS.get(sensor.name) == sensor else sensor
