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
    from oreos.sensors.detect import detect_sensor, ring_ids_of_file

    points = first_scan(scan)
    ids = ring_ids_of_file(scan)
    return points, detect_sensor(points, ids if ids is not None and len(ids) == len(points) else None)


def fitting_preset_hint(points: np.ndarray, sensor: SensorPreset, scan: str) -> str:
    """``""`` when ``points`` fit ``sensor``'s rings, else a sentence naming the preset that fits (if one does)."""
    from oreos.errors import SensorError
    from oreos.sensors.detect import best_preset, detect_sensor, rank_presets

    try:
        det = detect_sensor(points)
    except SensorError:
        return ""
    fits = {f.name: f for f in rank_presets(det)}
    if sensor.name in fits and fits[sensor.name].fits:
        return ""
    best = best_preset(det)
    head = f"{scan} looks like {det.rings} rings {det.fov_up_deg:+.1f}..{det.fov_down_deg:+.1f} deg, not {sensor.name}"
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
        (one turn a ring, KITTI), else from the peaks of the elevation angles.
        """
        from rich.table import Table

        from oreos.io.trajectory_writers import check_trajectory_out
        from oreos.sensors.detect import best_preset, detected_sensor, rank_presets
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
        for col in ("preset", "beams", "rings off", "beam error [deg]", "azimuth samples (scan / preset)", "fits"):
            table.add_column(col, justify="left" if col == "preset" else "right")
        for f in rank_presets(det)[:4]:
            table.add_row(f.name, str(f.beams), f"{f.ring_difference:+d}", f"{f.elevation_error_deg:.3f}",
                          f"{f.azimuth_ratio:.2f}", "[green]yes[/]" if f.fits else "no")
        console.print(table)
        best = best_preset(det)
        console.print(f"best fit: preset [bold]{best.name}[/] (--sensor {best.name})" if best is not None else
                      "no preset fits: use the detected sensor (--out my_lidar.yaml)", highlight=False)
        if out is not None:
            # through the file's own checks (a bad --name is one error line), then written
            sensor = sensor_from_dict(sensor_record(detected_sensor(det, name, cols=cols, source=scan.name)), out)
            atomic_write_text(out, sensor_to_yaml(sensor))
            console.print(f"wrote {out}: sensor {sensor.name}, {sensor.rows}x{sensor.cols}, "
                          f"{sensor.fov_up_deg:+.2f}..{sensor.fov_down_deg:+.2f} deg, {sensor.max_range_m:g} m "
                          f"(use --sensor {out})", highlight=False, soft_wrap=True)
