"""Scan files: the first stage of the data flow (file -> points) and its way back (points -> files).

Readers for ``.bin`` (KITTI), ``.npy``, ``.pcd``, ``.ply`` and ROS ``PointCloud2`` messages
(:mod:`~oreos.io.readers`, :mod:`~oreos.io.pcd`, :mod:`~oreos.io.ply`, :mod:`~oreos.io.pointcloud2`);
writers for scans, KITTI / TUM trajectories and ROS bags (:mod:`~oreos.io.writers`,
:mod:`~oreos.io.trajectory_writers`, :mod:`~oreos.io.bag_writer`). Nothing here knows a sensor or a model.
"""

from oreos.io.readers import FORMATS, clean_points, guess_format, read_scan

__all__ = ["FORMATS", "clean_points", "guess_format", "read_scan"]
