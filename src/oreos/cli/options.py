"""The CLI's options declared once: those several commands share, and the range of every number.

Every numeric option is parsed by a :class:`Bounds`, made by :func:`int_option` or :func:`float_option`:
a value that is not a number, not finite, or outside the option's range becomes a :class:`Refused`, and
:func:`oreos.cli.common.handle_errors` turns the first one into one ``error: --option: why`` line (exit
1) before the command's body runs, so nothing is read or written. The range shows in ``--help`` as the
option's type, e.g. ``<float 0.01..10>``. ``--frames`` specs are checked the same way (their syntax
here; against the dataset's frames once it is open, by :func:`oreos.map.describe.select_frames`).

The options shared by several commands are the ``Annotated`` types below; a command uses one as
``voxel_m: VoxelM = 0.75``, so its names, help and range are written once.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from oreos.sensors.presets import SENSORS

MAX_THREADS = max(256, 4 * (os.cpu_count() or 1))
"""The most CPU threads an option may ask torch for: 256, or 4 a CPU on a machine with more than 64."""
MAX_PROCESSES = 256
"""The most worker processes an option may start."""
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class Refused:
    """What a :class:`Bounds` gives for a bad value: the one-line message, raised before the command runs."""

    message: str


def refusal(values: Any) -> Refused | None:
    """The first :class:`Refused` among a command's parsed ``values`` (an iterable), if any."""
    return next((v for v in values if isinstance(v, Refused)), None)


def _num(x: float) -> str:
    """A bound as users type it: ``10`` not ``10.0``, ``0.01``, ``65535``."""
    if isinstance(x, int) or (math.isfinite(x) and float(x).is_integer() and abs(x) < 1e15):
        return str(int(x))
    return f"{x:g}"


@dataclass(frozen=True)
class Bounds:
    """The parser of a numeric option: a finite ``kind`` in ``lo..hi`` (``(lo, hi]`` when ``lo_open``)."""

    option: str
    kind: type
    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False

    @property
    def span(self) -> str:
        return f"({_num(self.lo)}, {_num(self.hi)}]" if self.lo_open else f"{_num(self.lo)}..{_num(self.hi)}"

    @property
    def metavar(self) -> str:
        return f"<{self.kind.__name__} {self.span}>"

    def _refuse(self, why: str) -> Refused:
        unit = f" {self.unit}" if self.unit else ""
        return Refused(f"{self.option}: {why}; {self.option} must be in {self.span}{unit}")

    def __call__(self, value: Any) -> Any:
        if value is None or isinstance(value, Refused):
            return value
        shown = value if isinstance(value, str) else _num(value)
        if self.kind is int:
            if isinstance(value, int) and not isinstance(value, bool):
                number: float = value
            else:
                try:
                    number = int(str(value).strip())
                except ValueError:
                    return self._refuse(f"{str(value)!r} is not a whole number")
        else:
            try:
                number = float(value)
            except (TypeError, ValueError):
                return self._refuse(f"{str(value)!r} is not a number")
            if math.isnan(number):
                return self._refuse(f"{shown} is not a number")
            if math.isinf(number):
                return self._refuse(f"{shown} is not a finite number")
        above_lo = number > self.lo if self.lo_open else number >= self.lo
        if not (above_lo and number <= self.hi):
            return self._refuse(f"{shown} is out of range")
        return number


def _number(kind: type, default: Any, names: tuple[str, ...], lo: float, hi: float, help: str,
            unit: str, lo_open: bool) -> Any:
    bounds = Bounds(next(n for n in names if n.startswith("--")), kind, lo, hi, unit, lo_open)
    return typer.Option(default, *names, parser=bounds, metavar=bounds.metavar, help=help)


def int_option(default: Any, *names: str, lo: int, hi: int, help: str, unit: str = "") -> Any:
    """A ``typer.Option`` of a whole number in ``lo..hi`` (``default`` ``...`` inside ``Annotated``)."""
    return _number(int, default, names, lo, hi, help, unit, False)


def float_option(default: Any, *names: str, lo: float, hi: float, help: str, unit: str = "",
                 lo_open: bool = False) -> Any:
    """A ``typer.Option`` of a finite number in ``lo..hi`` (``(lo, hi]`` with ``lo_open``)."""
    return _number(float, default, names, lo, hi, help, unit, lo_open)


def _frames(value: Any) -> Any:
    """A ``--frames`` spec whose syntax is right (unchanged), or a :class:`Refused`; no frame list is built."""
    if value is None or isinstance(value, Refused):
        return value
    from oreos.errors import ConfigError
    from oreos.map.describe import frame_ranges

    try:
        frame_ranges(str(value))
    except ConfigError as exc:
        return Refused(str(exc))
    return str(value)


# --------------------------------------------------------------------------- the shared options
Frames = Annotated[str, typer.Option(..., "--frames", parser=_frames, metavar="<str>",
                                     help="Frame numbers to use, e.g. 0-1000, 0-1000:5, 720,1500 (default: all).")]
EveryM = Annotated[float, float_option(..., "--every-m", lo=0.0, hi=1000.0, unit="m",
                                       help="Keep a frame only if it is this far from every kept place (0: keep all).")]
VoxelM = Annotated[float, float_option(..., "--voxel-m", lo=0.01, hi=10.0, unit="m",
                                       help="Voxel size of the clouds kept for ICP.")]
BuildWeights = Annotated[Path, typer.Option(..., "--weights", "-w", help="Weights file (.safetensors with its "
                                            ".json); default: the shipped model.")]
"""The model to describe scans with (build-map, demo)."""
MapWeights = Annotated[Path, typer.Option(..., "--weights", "-w", help="Weights file, if the map's model is not "
                                          "the shipped one.")]
"""The weights of a map's model (localize, serve, map add)."""
Arch = Annotated[str, typer.Option(..., "--arch", help="Shipped model to use when no --weights: oreos-eq (default) "
                                   "or oreos.")]
DataSensor = Annotated[str, typer.Option(..., "--sensor", "-s", help="Sensor preset (default: the dataset's).")]
"""The sensor of a dataset that is read (build-map, evaluate)."""
RenderSensor = Annotated[str, typer.Option(..., "--sensor", "-s", help=f"Sensor preset ({', '.join(SENSORS)}) or a "
                                           "sensor .yaml file.")]
"""The sensor that scans are rendered or projected with (simulate, project)."""
Topic = Annotated[str, typer.Option(..., "--topic", help="Bag only: the sensor_msgs/PointCloud2 topic of the scans "
                                    "(default: a bag's only PointCloud2 topic).")]
PoseTopic = Annotated[str, typer.Option(..., "--pose-topic", help="Bag only: poses of the LiDAR from a "
                                        "nav_msgs/Odometry or geometry_msgs/PoseStamped topic, matched to the scans "
                                        "by header stamp.")]
Poses = Annotated[Path, typer.Option(..., "--poses", help="Poses file, TUM (t x y z qx qy qz qw, matched by time in "
                                     "a bag) or KITTI (3x4, one line per scan or message); for a bag, a folder of "
                                     "scans or a map cloud (the places to render).")]
Threads = Annotated[int, int_option(..., "--threads", lo=1, hi=MAX_THREADS, help="CPU threads of the network (1 "
                                    "measured fastest on a shared 2-core machine).")]
K = Annotated[int, int_option(..., "--k", "-k", lo=1, hi=1000, help="Candidate places verified by ICP.")]
Index = Annotated[str, typer.Option(..., "--index", help="kNN index: auto, exact, hnsw or ivf (approximate, for "
                                    "huge maps).")]
ForceOutput = Annotated[bool, typer.Option(..., "--force", help="Replace another kind of oreos output at --out (one "
                                           "that another oreos command wrote); never a folder holding files oreos "
                                           "did not make.")]


# --------------------------------------------------------------------------- turned scans and ground truth
MAX_TURN_DEG = 360.0


def _turn(value: Any) -> Any:
    """``--rotate``: ``random`` or a finite number of degrees in -360..360 (unchanged), or a :class:`Refused`."""
    if value is None or isinstance(value, Refused):
        return value
    text = str(value).strip()
    if text.lower() == "random":
        return "random"
    why = f"{text!r} is neither a number of degrees nor 'random'"
    try:
        number = float(text)
    except ValueError:
        number = float("nan")
    else:
        why = f"{text} is out of range" if math.isfinite(number) else f"{text} is not a finite number"
    if math.isfinite(number) and abs(number) <= MAX_TURN_DEG:
        return number
    return Refused(f"--rotate: {why}; --rotate must be random or in -{_num(MAX_TURN_DEG)}..{_num(MAX_TURN_DEG)} deg")


Rotate = Annotated[str, typer.Option(..., "--rotate", parser=_turn, metavar="<DEG|random>",
                                     help="Turn every scan about z before localizing: as if the sensor stood "
                                     "turned DEG counter-clockwise (its true yaw + DEG), or 'random': a uniform "
                                     "heading per scan from --seed.")]
TurnSeed = Annotated[int, int_option(..., "--seed", lo=0, hi=MAX_SEED,
                                     help="Seed of --rotate random (scan i's heading depends on the seed and i only).")]
Gt = Annotated[str, typer.Option(..., "--gt", metavar="<FILE|auto>",
                                 help="Ground truth of the scans (T_world_lidar in the map's world frame): a KITTI "
                                 "file (a line a scan, or line N = frame N) or TUM (by time); 'auto': each scan's "
                                 "own dataset (KITTI poses/NN.txt in the LiDAR frame, a folder's poses.txt).")]
GtPoseTopic = Annotated[str, typer.Option(..., "--pose-topic", help="Bag only: the ground truth of its scans from "
                                          "a nav_msgs/Odometry or geometry_msgs/PoseStamped topic of the same bag, "
                                          "matched by header stamp.")]
