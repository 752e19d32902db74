"""``oreos sensor detect``: guess a LiDAR from one scan and write the YAML that ``--sensor FILE.yaml`` reads."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from oreos.cli.common import console, handle_errors
from oreos.cli.options import int_option

if TYPE_CHECKING:
    import numpy as np

    from oreos.sensors.detect import DetectedSensor
    from oreos.sensors.presets import SensorPreset

sensor_app = typer.Typer(name="sensor", help="Sensors: guess one from a scan (detect).", no_args_is_help=True)


def first_scan(path: Path) -> np.ndarray:
    """The points of a scan file, or of the first scan of a Velodyne pcap or a ROS bag."""
    from oreos.datasets.pcap import is_pcap
    from oreos.datasets.bag_reader import is_bag
    from oreos.io.readers import read_scan

    if not (is_pcap(path) or is_bag(path)):
        return read_scan(path, min_points=1)
    from oreos.datasets.factory import open_dataset

    dataset = open_dataset(path, min_points=1)
    try:
        return dataset.read_points(0)
    finally:
        dataset.close()


def detect_file(scan: Path) -> tuple[np.ndarray, DetectedSensor]:
    """The points of ``scan`` and what they tell of its LiDAR (laser ids where the file holds them)."""
    points = first_scan(scan)
    return points, detect_points(points, scan)


def detect_points(points: np.ndarray, scan: Path | str | None = None) -> DetectedSensor:
    """What ``points`` tell of their LiDAR, with the laser ids of the file ``scan`` where it holds them (NCLT)."""
    from oreos.sensors.detect import detect_sensor, ring_ids_of_file

    ids = ring_ids_of_file(scan) if scan is not None else None
    return detect_sensor(points, ids if ids is not None and len(ids) == len(points) else None)


def looks_like(det: DetectedSensor) -> str:
    """What a detection is, in a few words: ``32 rings +10.7..-30.7 deg`` or ``no rings, -35.3..+35.0 deg wide``."""
    if det.has_rings:
        return f"{det.rings} rings {det.fov_up_deg:+.1f}..{det.fov_down_deg:+.1f} deg"
    wide = "all round" if det.full_circle else f"{det.azimuth_min_deg:+.1f}..{det.azimuth_max_deg:+.1f} deg wide"
    return f"no rings, {wide}"


def fitting_preset_hint(points: np.ndarray, sensor: SensorPreset, scan: str) -> str:
    """For a scan that does not fit ``sensor`` (:func:`oreos.sensors.fit.does_not_fit`): a sentence naming the
    preset it fits (detected with the file's laser ids where it has them), ``""`` when it fits ``sensor``."""
    from oreos.errors import SensorError
    from oreos.sensors.detect import fitting_preset
    from oreos.sensors.fit import does_not_fit

    if not does_not_fit(points, sensor)[1]:
        return ""
    try:
        det = detect_points(points, scan)
    except SensorError:
        return ""
    best = fitting_preset(points, det)
    head = f"{scan} looks like {looks_like(det)}, not {sensor.name}"
    if best is None:
        return f"{head}; no preset fits: write its sensor file with `oreos sensor detect {scan} --out my_lidar.yaml`"
    return f"{head}: preset {best.name} fits (--sensor {best.name})"


def register(app: typer.Typer) -> None:
    app.add_typer(sensor_app)

    @sensor_app.command("detect")
    @handle_errors
    def detect_cmd(
        scan: Path = typer.Argument(..., help="One scan file (.bin KITTI/NCLT, .pcd, .ply, .npy) in its file order, or "
                                    "a Velodyne .pcap or a ROS bag (its first scan)."),
        out: Path = typer.Option(None, "--out", "-o", help="Write the detected sensor as a YAML sensor file "
                                 "(for --sensor FILE.yaml); an existing file only with --force."),
        name: str = typer.Option("my-lidar", "--name", help="The sensor's name in the YAML file."),
        cols: int = int_option(None, "--cols", lo=8, hi=65_536, help="Image columns of the YAML sensor (default: "
                               "the fitting preset's, else the detected azimuth samples)."),
        force: bool = typer.Option(False, "--force", help="Replace an existing --out file."),
    ) -> None:
        """Guess rings, vertical field of view, azimuth resolution and range from one scan; say which preset fits.

        Rings come from the file's laser ids (NCLT), else from the point order
        (one turn a ring, KITTI), else from the peaks of the elevation angles; a
        scan without rings (a Livox) is told by its field of view. The best fit is
        a preset the scan also fits as --sensor, as project and localize judge it.
        """
        from rich.table import Table

        from oreos.io.trajectory_writers import check_trajectory_out
        from oreos.sensors.detect import detected_sensor, fitting_preset, rank_presets
        from oreos.sensors.fit import does_not_fit
        from oreos.sensors.presets import SENSORS
        from oreos.storage.atomic import atomic_write_text
        from oreos.sensors.file import sensor_from_dict, sensor_record, sensor_to_yaml

        if out is not None:
            if out.suffix.lower() not in (".yaml", ".yml"):
                from oreos.errors import ConfigError

                raise ConfigError(f"--out {out}: a sensor file ends in .yaml or .yml")
            check_trajectory_out(out, force=force, inputs=[scan], option="--out")
        points, det = detect_file(scan)
        console.print(f"{scan}: {det.summary()}", highlight=False, soft_wrap=True)
        table = Table(title="presets, best first")
        error = "beam error [deg]" if det.has_rings else "field edge error [deg]"
        for col in ("preset", "beams", "rings off", error, "azimuth samples (scan / preset)", "fits",
                    "--sensor fits"):
            table.add_column(col, justify="left" if col == "preset" else "right")
        for f in rank_presets(det)[:4]:
            check, _ = does_not_fit(points, SENSORS[f.name])  # the decision of project and of the localizer
            table.add_row(f.name, str(f.beams), f"{f.ring_difference:+d}", f"{f.elevation_error_deg:.3f}",
                          f"{f.azimuth_ratio:.2f}", "[green]yes[/]" if f.fits else "no",
                          "[green]yes[/]" if not check else f"no ({check})")
        console.print(table)
        best = fitting_preset(points, det)
        console.print(f"best fit: preset [bold]{best.name}[/] (--sensor {best.name})" if best is not None else
                      "no preset fits: use the detected sensor (--out my_lidar.yaml)", highlight=False)
        if out is not None:
            # through the file's own checks (a bad --name is one error line), then written
            sensor = sensor_from_dict(sensor_record(detected_sensor(det, name, cols=cols, source=scan.name, fit=best)),
                                      out)
            atomic_write_text(out, sensor_to_yaml(sensor))
            console.print(f"wrote {out}: sensor {sensor.name}, {sensor.rows}x{sensor.cols}, "
                          f"{sensor.fov_up_deg:+.2f}..{sensor.fov_down_deg:+.2f} deg, {sensor.max_range_m:g} m "
                          f"(use --sensor {out})", highlight=False, soft_wrap=True)
