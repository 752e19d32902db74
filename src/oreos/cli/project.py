"""``oreos project``: one scan file to a range image (.npy exact, .png to look at)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from oreos.cli.common import console, err_console, handle_errors
from oreos.cli.options import RenderSensor
from oreos.errors import ConfigError, OreosError, ScanReadError
from oreos.io.readers import read_scan
from oreos.sensors.projection import EMPTY, project
from oreos.sensors.lookup import get_sensor


def save_range_png(path: Path, image: np.ndarray, title: str = "") -> None:
    """A colour-mapped picture of a range image (empty pixels black), written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from oreos.storage.atomic import atomic_write_bytes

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
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(facecolor="black", edgecolor="white", label="no return (empty pixel, -1 in the .npy)")],
              loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False, borderaxespad=0.1)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _count(n: int, what: str) -> str:
    return f"{n} {what}{'' if n == 1 else 's'}"


def not_a_scan(path: Path) -> str:
    """What ``path`` is when it is not one scan (a folder, a range image, a picture); ``""`` otherwise."""
    if path.is_dir():
        for sub in ("velodyne", "velodyne_sync"):
            if (path / sub).is_dir():
                scans = sorted(p.name for p in (path / sub).glob("*.bin"))
                example = f", e.g. {path / sub / scans[0]}" if scans else ""
                return (f"is a {'KITTI sequence' if sub == 'velodyne' else 'NCLT session'} folder "
                        f"({_count(len(scans), 'scan')} in {sub}/); project one scan{example}")
        if (path / "manifest.json").is_file():
            return "is an oreos map folder, not a scan; project one of the scans it was built from"
        if (path / "sequences").is_dir():
            return "is a KITTI root folder; project one scan, e.g. sequences/00/velodyne/000000.bin"
        scans = sorted(p.name for p in path.iterdir() if p.suffix.lower() in (".bin", ".pcd", ".ply", ".npy"))
        example = f", e.g. {path / scans[0]}" if scans else ""
        return f"is a folder ({_count(len(scans), 'scan file')}), not a scan; project one scan{example}"
    if path.suffix.lower() in (".png", ".jpg", ".jpeg"):
        return "is a picture (a range image oreos project wrote?), not a scan; project the scan file itself"
    if path.suffix.lower() == ".npy" and path.is_file():
        from oreos.io.readers import read_npy_array

        try:
            shape = read_npy_array(path).shape
        except (OreosError, OSError):  # the reader names a malformed file itself
            return ""
        if len(shape) == 3 and shape[0] in (2, 3) or (len(shape) == 2 and shape[1] > 16 and shape[0] <= 2048):
            return (f"is a range image ({' x '.join(map(str, shape))} array: rows x columns), not a scan of points "
                    "(N x 3 or N x 4); project the scan file it was made from")
    return ""


def register(app: typer.Typer) -> None:
    @app.command("project")
    @handle_errors
    def project_cmd(
        scan: Path = typer.Argument(..., help="Scan file (.bin KITTI/NCLT, .pcd, .ply, .npy)."),
        out: Path = typer.Option(..., "--out", "-o", help="Output .npy (exact float32) or .png (picture)."),
        sensor: RenderSensor = "hdl64",
        intensity: bool = typer.Option(False, "--intensity", help="Also store intensity (.npy becomes 2 x rows x cols)."),
    ) -> None:
        """Project a scan to a range image (nearest point per pixel, empty pixels -1)."""
        preset = get_sensor(sensor)
        if out.suffix.lower() not in (".npy", ".png"):
            raise ConfigError(f"--out {out}: the extension must be .npy or .png")
        what = not_a_scan(scan)
        if what:
            raise ScanReadError(f"{scan}: {what}")
        points = read_scan(scan)
        image = project(points, preset, with_intensity=intensity)
        if out.suffix.lower() == ".npy":
            from oreos.storage.atomic import atomic_save_npy

            atomic_save_npy(out, image)
        else:
            save_range_png(out, image[0] if intensity else image, title=f"{scan.name} ({preset.name})")
        rng = image[0] if intensity else image
        filled = float((rng != EMPTY).mean())
        rows_hit = int((rng != EMPTY).any(axis=1).sum())
        console.print(f"wrote {out}: {rng.shape[0]}x{rng.shape[1]} {preset.name} range image, "
                      f"{len(points)} points, {filled:.1%} pixels filled, {rows_hit}/{rng.shape[0]} rows hold returns",
                      highlight=False, soft_wrap=True)
        from oreos.sensors.fit import does_not_fit

        _, why = does_not_fit(points, preset, image=rng)  # the decision of sensor detect and of the localizer
        if why:
            from oreos.cli.sensor import fitting_preset_hint

            hint = fitting_preset_hint(points, preset, str(scan))
            err_console.print(f"[yellow]warning:[/] {scan} does not fit sensor {preset.name!r}: {why}"
                              + (f"; it {hint.removeprefix(f'{scan} ')}" if hint else ""), highlight=False,
                              soft_wrap=True)
