"""Velodyne ``.pcap`` captures: each full turn of the sensor is a scan (needs ``pip install 'oreos[pcap]'``).

The packets are decoded by ``velodyne-decoder`` (BSD-3-Clause, C++ with
Python bindings; it reads pcaps with ``dpkt``). The sensor model is read from
the packets' factory bytes (HDL-32E, VLP-16, Puck Hi-Res, VLP-32C, VLS-128;
an HDL-64E's model and calibration come from its status packets) or given as
``model`` (a ``velodyne_decoder.Model`` name such as ``VLP16``). The oreos
sensor preset follows from the model where one exists (``hdl32``,
``vlp16``, ``vlp32c``, ``hdl64``).

A scan's time is the capture (host) time of its last packet, in seconds.
Poses come from a ``poses_file``: TUM lines matched by time (interpolated,
within ``max_dt_s``), or KITTI lines, one a scan. Ouster pcaps are not read:
``ouster-sdk`` 1.0.1, the library that decodes them, pins ``click<8.1.8``
and ``rosbags==0.9.23``, which conflict with oreos' own typer and
``oreos[ros]``.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from oreos.datasets.base import ScanDataset
from oreos.errors import DatasetError, ScanReadError
from oreos.io.readers import DEFAULT_MIN_POINTS, clean_points

log = logging.getLogger(__name__)

PCAP_SUFFIXES = (".pcap",)
PACKET_BYTES = 1206
"""A Velodyne data packet's UDP payload."""
_PRODUCT_IDS = {0x21: "HDL32E", 0x22: "VLP16", 0x24: "PuckHiRes", 0x28: "VLP32C", 0xA1: "VLS128"}
_PRESETS = {"HDL32E": "hdl32", "VLP16": "vlp16", "VLP32C": "vlp32c", "HDL64E_S1": "hdl64", "HDL64E_S2": "hdl64",
            "HDL64E_S3": "hdl64"}
INSTALL_HINT = "pip install 'oreos[pcap]' (the velodyne-decoder library)"


def is_pcap(path: str | Path) -> bool:
    """A ``.pcap`` file."""
    path = Path(path)
    return path.suffix.lower() in PCAP_SUFFIXES and not path.is_dir()


def _decoder() -> Any:
    try:
        import velodyne_decoder
    except ImportError:
        raise DatasetError(f"reading a .pcap needs the optional extra: {INSTALL_HINT}") from None
    return velodyne_decoder


def _read_errors() -> tuple[type[BaseException], ...]:
    """What decoding a malformed capture raises (dpkt's own errors among them)."""
    import dpkt

    return (OSError, ValueError, RuntimeError, struct.error, dpkt.Error)


def _payloads(path: Path, limit: int | None = None) -> Iterator[tuple[float, bytes]]:
    vd = _decoder()
    n = 0
    for stamp, data in vd.util.iter_pcap(str(path), (None, None)):
        yield float(stamp), bytes(data)
        n += 1
        if limit is not None and n >= limit:
            return


def detect_model(path: Path) -> str | None:
    """The Velodyne model named by the first data packet's product id (None: an HDL-64E or unknown)."""
    for _stamp, data in _payloads(path, limit=200):
        if len(data) == PACKET_BYTES:
            return _PRODUCT_IDS.get(data[-1])
    raise DatasetError(f"{path}: holds no Velodyne data packets ({PACKET_BYTES}-byte UDP payloads)")


class VelodynePcapDataset(ScanDataset):
    """The scans of a Velodyne pcap, one a turn; see the module docstring."""

    def __init__(self, path: str | Path, *, model: str | None = None, sensor: str | None = None,
                 poses_file: str | Path | None = None, max_dt_s: float = 0.1,
                 min_points: int = DEFAULT_MIN_POINTS) -> None:
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"{path}: no such pcap file")
        vd = _decoder()
        self.root = path
        self.min_points = min_points
        try:
            self.model = model or detect_model(path)
            if self.model is not None and not hasattr(vd.Model, self.model):
                raise DatasetError(f"{path}: unknown Velodyne model {self.model!r}")
            self.sensor = sensor or _PRESETS.get(self.model or "HDL64E_S2")
            self._cursor: tuple[int, Iterator[Any]] | None = None
            self.times_s = np.array([float(s.host) for s, _ in self._scans()], dtype=np.float64)
        except DatasetError:
            raise
        except _read_errors() as exc:
            raise DatasetError(f"{path}: cannot read the pcap ({' '.join(str(exc).split())[:120]})") from None
        if len(self.times_s) == 0:
            raise DatasetError(f"{path}: no full turn of the sensor in the pcap")
        self.name = f"pcap-{path.stem}"
        self.frame_ids = list(range(len(self.times_s)))
        self.paths = [path] * len(self.times_s)
        self.poses = None
        if poses_file:
            self._poses_from_file(Path(poses_file), max_dt_s)
        log.info("%s: %d scans of a Velodyne %s", path, len(self), self.model or "HDL-64E")

    def _config(self) -> Any:
        vd = _decoder()
        return vd.Config(model=getattr(vd.Model, self.model)) if self.model else vd.Config()

    def _scans(self) -> Iterator[Any]:
        return iter(_decoder().read_pcap(str(self.root), self._config()))

    def _poses_from_file(self, pf: Path, max_dt_s: float) -> None:
        from oreos.datasets.pose_tracks import interpolate_poses, pose_track_from_file

        track, poses = pose_track_from_file(pf)
        if track is None:
            if len(poses) != len(self):
                raise DatasetError(f"{pf}: {len(poses)} KITTI poses for {len(self)} scans of {self.root}; a KITTI file "
                                   "needs one line per scan (or use TUM, matched by time)")
            self.poses = poses
            return
        matched, found = interpolate_poses(track, self.times_s, max_dt_s)
        if not found.any():
            raise DatasetError(f"{pf}: no pose within {max_dt_s:g} s of a scan of {self.root} (poses "
                               f"{track.times_s[0]:.3f}..{track.times_s[-1]:.3f} s, scans "
                               f"{self.times_s[0]:.3f}..{self.times_s[-1]:.3f} s)")
        if not found.all():
            log.warning("%s: %d of %d scans have no pose in %s and are left out", self.root, int((~found).sum()),
                        len(found), pf)
        self.frame_ids = [f for f, k in zip(self.frame_ids, found) if k]
        self.times_s, self.poses = self.times_s[found], matched[found]
        self.paths = [self.root] * len(self.frame_ids)

    def label(self, index: int) -> str:
        return f"{self.root}#{self.frame_ids[index]}"

    def read_points(self, index: int) -> np.ndarray:
        """The ``(N, 4)`` points ``x y z intensity`` of scan ``index`` (a forward read continues the decoding)."""
        turn = self.frame_ids[index]
        if self._cursor is None or self._cursor[0] > turn:
            self._cursor = (0, self._scans())
        at, it = self._cursor
        try:
            while True:
                _stamp, pts = next(it)
                at += 1
                if at - 1 == turn:
                    break
        except StopIteration:
            self._cursor = None
            raise ScanReadError(f"{self.label(index)}: the pcap ended before this scan") from None
        except _read_errors() as exc:
            self._cursor = None
            raise ScanReadError(f"{self.label(index)}: cannot decode the scan ({exc})") from None
        self._cursor = (at, it)
        xyzi = np.array(pts[:, :4], dtype=np.float32)
        xyzi[:, 3] /= np.float32(255.0)  # the packets' 0..255 intensity, as 0..1 like KITTI's reflectance
        return clean_points(xyzi, source=self.label(index), min_points=self.min_points)

    def close(self) -> None:
        self._cursor = None
