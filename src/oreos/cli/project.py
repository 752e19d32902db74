"""``oreos project``: one scan file to a range image (.npy exact, .png to look at)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from oreos.cli.common import console, handle_errors
from oreos.errors import ConfigError
from oreos.io.readers import read_scan
from oreos.projection import EMPTY, project
from oreos.sensors import SENSORS, get_sensor


def save_range_png(path: Path, image: np.ndarray, title: str = "") -> None:
    """A colour-mapped picture of a range image (empty pixels black), written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oreos.atomic import atomic_write_bytes

    rows, cols = image.shape
    masked = np.ma.masked_where(image == EMPTY, image)
    cmap = plt.get_cmap("turbo").with_extremes(bad="black")
    fig, ax = plt.subplots(figsize=(min(18, cols / 50), max(1.2, rows / 50 + 0.8)), dpi=100)
    im = ax.imshow(masked, cmap=cmap, aspect="auto", interpolation="nearest")
    ax.set_xlabel("column (azimuth +180 deg at 0, clockwise)")
    ax.set_ylabel("row")
    if title:
        ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="range [m]", fraction=0.03, pad=0.01)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def register(app: typer.Typer) -> None:
    @app.command("project")
    @handle_errors
    def project_cmd(
        scan: Path = typer.Argument(..., help="Scan file (.bin KITTI/NCLT, .pcd, .ply, .npy)."),
        out: Path = typer.Option(..., "--out", "-o", help="Output .npy (exact float32) or .png (picture)."),
        sensor: str = typer.Option("hdl64", "--sensor", "-s",
                                   help=f"Sensor preset ({', '.join(SENSORS)}) or a sensor .yaml file."),
        intensity: bool = typer.Option(False, "--intensity", help="Also store intensity (.npy becomes 2 x rows x cols)."),
    ) -> None:
        """Project a scan to a range image (nearest point per pixel, empty pixels -1)."""
        preset = get_sensor(sensor)
        if out.suffix.lower() not in (".npy", ".png"):
            raise ConfigError(f"--out {out}: the extension must be .npy or .png")
        points = read_scan(scan)
        image = project(points, preset, with_intensity=intensity)
        if out.suffix.lower() == ".npy":
            from oreos.atomic import atomic_save_npy

            atomic_save_npy(out, image)
        else:
            save_range_png(out, image[0] if intensity else image, title=f"{scan.name} ({preset.name})")
        rng = image[0] if intensity else image
        filled = float((rng != EMPTY).mean())
        rows_hit = int((rng != EMPTY).any(axis=1).sum())
        console.print(f"wrote {out}: {rng.shape[0]}x{rng.shape[1]} {preset.name} range image, "
                      f"{len(points)} points, {filled:.1%} pixels filled, {rows_hit}/{rng.shape[0]} rows hold returns")
