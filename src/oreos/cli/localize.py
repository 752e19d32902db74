"""``oreos localize``: the pose of scan files in a place map."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from oreos.cli.common import console, err_console, handle_errors


def register(app: typer.Typer) -> None:
    @app.command("localize")
    @handle_errors
    def localize_cmd(
        map_dir: Path = typer.Argument(..., help="Map folder made by `oreos build-map`."),
        scans: list[Path] = typer.Argument(..., help="Scan files (.bin KITTI/NCLT, .pcd, .ply, .npy)."),
        k: int = typer.Option(5, "--k", "-k", min=1, help="Candidate places verified by ICP."),
        as_json: bool = typer.Option(False, "--json", help="One JSON object per scan on stdout instead of a table."),
        weights: Path = typer.Option(None, "--weights", "-w", help="Weights file, if the map's model is not the shipped one."),
        index: str = typer.Option("auto", "--index", help="kNN index: auto, exact, hnsw or ivf (approximate, for huge maps)."),
        threads: int = typer.Option(1, "--threads", min=1, help="CPU threads of the network (1 measured fastest on a shared 2-core machine)."),
    ) -> None:
        """Localize each scan: x, y, yaw in the map's world frame, with ICP fitness and timings.

        A scan that cannot be read or localized is reported and the run goes on;
        the exit code is 1 if any file could not be read.
        """
        from rich.table import Table

        import torch

        from oreos.localize import STAGES, Localizer, LocalizerConfig

        torch.set_num_threads(threads)

        loc = Localizer.load(map_dir, config=LocalizerConfig(k=k, index=index), weights=weights)
        table = Table(title=f"{map_dir} ({len(loc.map)} places, {loc.map.model['arch']})")
        table.add_column("scan", overflow="ellipsis", max_width=24)  # numbers are never cut, the name is
        for col in ("x_m", "y_m", "yaw_deg", "place", "yaw0_deg", "fit", "ok", "ms"):
            table.add_column(col, justify="right", no_wrap=True, min_width=len(col))
        failures: list[str] = []
        unreadable = 0
        n_ok = 0
        for path in scans:
            res = loc.localize_file(path)
            if res.reason.startswith("cannot read scan"):
                unreadable += 1
            n_ok += res.success
            if as_json:
                line = res.to_json_dict(str(path))
                line["timings_ms"] = {s: line["timings_ms"].get(s, 0.0) for s in STAGES}
                typer.echo(json.dumps(line))
                continue

            def f(x: float, nd: int = 2) -> str:
                return "-" if x != x else f"{x:.{nd}f}"

            table.add_row(
                path.name, f(res.x_m), f(res.y_m), f(res.yaw_deg, 1),
                str(res.candidate) if res.candidate >= 0 else "-", f(res.yaw_estimate_deg, 1), f(res.fitness),
                "[green]yes[/]" if res.success else "[red]no[/]", f"{res.timings_ms.get('total', 0.0):.1f}",
            )
            if not res.success:
                failures.append(f"{path}: {res.reason}")
        if not as_json:
            console.print(table)
            for line in failures:
                err_console.print(f"[yellow]not localized:[/] {line}", highlight=False, soft_wrap=True)
        err_console.print(f"{n_ok} of {len(scans)} scans localized"
                          + (f"; {unreadable} could not be read" if unreadable else ""), highlight=False)
        if unreadable:
            raise typer.Exit(code=1)
