"""Datasets: KITTI odometry, NCLT, generic folders, behind one factory."""

from oreos.datasets.base import Frame, ScanDataset
from oreos.datasets.factory import open_dataset

__all__ = ["Frame", "ScanDataset", "open_dataset"]
