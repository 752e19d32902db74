"""Datasets: sequences of scans with their poses and times, behind one factory (:func:`open_dataset`).

One class a file: KITTI odometry (:mod:`~oreos.datasets.kitti`), NCLT (:mod:`~oreos.datasets.nclt`),
a folder of scan files (:mod:`~oreos.datasets.folder`), ROS bags (:mod:`~oreos.datasets.rosbag`),
Velodyne pcaps (:mod:`~oreos.datasets.pcap`) and a prebuilt point-cloud map
(:mod:`~oreos.datasets.cloud_map`); :mod:`~oreos.datasets.sampling` keeps places a distance apart.
A new format is a new module here and one branch of :mod:`~oreos.datasets.factory`.
"""

from oreos.datasets.base import Frame, ScanDataset
from oreos.datasets.factory import open_dataset

__all__ = ["Frame", "ScanDataset", "open_dataset"]
