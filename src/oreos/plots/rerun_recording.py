"""A Rerun recording of a localization run (``oreos localize ... --rerun out.rrd``, ``pip install 'oreos[rerun]'``).

What is logged, in the map's world frame (metres, z up), on the timeline
``scan`` (the scan's index in the run):

- ``map/places`` (static): the map's place positions, and ``map/trajectory``
  the line through them in place order;
- per scan, ``scan/points``: the query's points moved by its localized pose
  (green), or by ICP's best try where it was not localized (red); nothing for a
  scan without any alignment; ``scan/place_cloud``: the cloud of the map place
  it was aligned on (grey); ``scan/pose``: the pose as a transform with axes;
  ``scan/status``: a text line (verdict, fitness, reason);
- ``localized/poses``: the localized positions so far, and ``localized/path``
  the line through them.

The file is written to a hidden sibling and renamed into place when the run
ends, so the path holds a whole recording or what it held before.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError
from oreos.localization.result import LocalizationResult

log = logging.getLogger(__name__)

MAX_LOGGED_POINTS = 60_000
"""A query is thinned to this many points (every n-th) for the recording."""
GREEN, RED, GREY = (60, 180, 75), (220, 50, 47), (150, 150, 150)


def require_rerun() -> Any:
    """The ``rerun`` module, or one error line saying how to install it."""
    try:
        import rerun
    except ImportError:
        raise ConfigError("--rerun needs the rerun-sdk package: pip install 'oreos[rerun]'") from None
    return rerun


def _world(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    xyz = np.asarray(points[:, :3], dtype=np.float64)
    return (xyz @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


class RerunRecording:
    """Logs a localization run to an ``.rrd`` file; :meth:`log_result` after each scan, :meth:`close` at the end."""

    def __init__(self, path: str | Path, place_map: Any, name: str = "oreos localize") -> None:
        self.rr = require_rerun()
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.oreos-tmp-{os.getpid()}")
        self.map = place_map
        self.rec = self.rr.RecordingStream("oreos", recording_id=None)
        self.rec.save(self.tmp)
        self.rec.send_recording_name(name)
        self.localized: list[np.ndarray] = []
        xyz = np.asarray(place_map.poses[:, :3, 3], dtype=np.float32)
        self.rec.log("map/places", self.rr.Points3D(xyz, radii=0.4, colors=[(31, 119, 180)],
                                                    labels=[str(f) for f in place_map.frame_ids]), static=True)
        if len(xyz) > 1:
            self.rec.log("map/trajectory", self.rr.LineStrips3D([xyz], colors=[(31, 119, 180)]), static=True)

    def log_result(self, i: int, name: str, res: LocalizationResult, points: np.ndarray | None) -> None:
        """One scan: its points on the map by its pose (or its best try), the place's cloud, the pose, a text."""
        rr, rec = self.rr, self.rec
        rec.set_time("scan", sequence=i)
        guess = res.best_guess
        T = res.T_world_scan if res.success else (guess.T_world_scan if guess is not None else None)
        verdict = "localized" if res.success else f"not localized ({res.status})"
        fit = f", fitness {res.fitness:.2f}" if res.icp_tries else ""
        rec.log("scan/status", rr.TextLog(f"{name}: {verdict}{fit}; {res.reason}",
                                          level="INFO" if res.success else "WARN"))
        if T is None:
            for entity in ("scan/points", "scan/place_cloud", "scan/pose"):
                rec.log(entity, rr.Clear(recursive=False))
            return
        T = np.asarray(T, dtype=np.float64)
        if points is not None and len(points):
            step = max(1, len(points) // MAX_LOGGED_POINTS)
            rec.log("scan/points", rr.Points3D(_world(points[::step], T), radii=0.05,
                                               colors=[GREEN if res.success else RED]))
        place = res.candidate if res.success else (guess.candidate if guess is not None else -1)
        if place >= 0:
            cloud = _world(self.map.cloud(place), np.asarray(self.map.poses[place], dtype=np.float64))
            rec.log("scan/place_cloud", rr.Points3D(cloud, radii=0.05, colors=[GREY]))
        rec.log("scan/pose", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), rr.TransformAxes3D(2.0))
        if res.success:
            self.localized.append(T[:3, 3].astype(np.float32))
            path = np.stack(self.localized)
            rec.log("localized/poses", rr.Points3D(path, radii=0.5, colors=[GREEN]))
            if len(path) > 1:
                rec.log("localized/path", rr.LineStrips3D([path], colors=[GREEN]))

    def close(self, keep: bool = True) -> None:
        """Finish the file; ``keep``: move it to its path (else remove it)."""
        self.rec.flush()
        self.rec.disconnect()
        if keep:
            os.replace(self.tmp, self.path)
            log.info("wrote the Rerun recording %s", self.path)
        else:
            self.tmp.unlink(missing_ok=True)
