"""``oreos localize``: the pose of scan files in a place map."""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from oreos.cli.common import console, err_console, handle_errors

if TYPE_CHECKING:
    from oreos.localization_result import LocalizationResult

EXIT_UNREADABLE = 1
"""Some scan file could not be read (also: a bad map or option, with one ``error:`` line)."""
EXIT_NOT_LOCALIZED = 3
"""Every file was read, but some scan was not localized."""

_STATUS_CELL = {"ok": "[green]ok[/]", "unreadable": "[red]unreadable[/]", "bad_scan": "[red]bad scan[/]",
                "other_sensor": "[red]other sensor[/]", "not_verified": "[red]not verified[/]"}


@dataclass(frozen=True)
class RunSummary:
    """What a run of ``oreos localize`` did: counts by outcome and the median latency of the scans read."""

    scans: int
    localized: int
    unreadable: int
    median_ms: float
    """Median total time of the scans that were read (NaN if none was)."""

    @property
    def failed(self) -> int:
        """Read but not localized."""
        return self.scans - self.localized - self.unreadable

    @property
    def exit_code(self) -> int:
        if self.unreadable:
            return EXIT_UNREADABLE
        return EXIT_NOT_LOCALIZED if self.failed else 0

    def line(self) -> str:
        lat = "-" if math.isnan(self.median_ms) else f"{self.median_ms:.1f} ms"
        return (f"{self.scans} scan{'s' if self.scans != 1 else ''}: {self.localized} localized, {self.failed} not localized, "
                f"{self.unreadable} unreadable; median latency {lat}")


def summarize(results: list[LocalizationResult]) -> RunSummary:
    """The summary of a run from its results, in any order."""
    import numpy as np

    status = Counter(r.status for r in results)
    read = [r.timings_ms.get("total", 0.0) for r in results if r.status != "unreadable"]
    return RunSummary(len(results), status["ok"], status["unreadable"],
                      float(np.median(read)) if read else float("nan"))


def _cell(x: float, nd: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{nd}f}"


TABLE_COLUMNS: tuple[str, ...] = ("scan", "x", "y", "yaw", "place", "fit", "status", "ms")
"""x, y in metres, yaw in degrees (world frame), ICP fitness, wall time; the model's yaw before ICP is in --json."""


def table_row(name: str, res: LocalizationResult) -> list[str]:
    """One row of the table: a failure shows '-' for the pose and its place, and its status says why."""
    ok = res.success
    return [
        name, _cell(res.x_m), _cell(res.y_m), _cell(res.yaw_deg, 1),
        str(res.candidate) if ok and res.candidate >= 0 else "-",
        _cell(res.fitness) if res.icp_tries else "-",
        _STATUS_CELL[res.status], f"{res.timings_ms.get('total', 0.0):.1f}",
    ]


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

        Every scan gets a row (a JSON line with --json), also one that cannot be
        read or localized: its pose is '-' (null), its status and reason say why,
        and the run goes on. A summary line ends the run (on stderr).

        Exit status: 0 every scan localized; 3 every file read but some scan not
        localized; 1 some file could not be read (or the map or an option is
        bad: one 'error:' line); 2 a usage error of the command line.
        """
        from rich.table import Table

        import torch

        from oreos.localize import STAGES, UNREADABLE_PREFIX, Localizer, LocalizerConfig

        torch.set_num_threads(threads)

        loc = Localizer.load(map_dir, config=LocalizerConfig(k=k, index=index), weights=weights)
        table = Table(title=f"{map_dir} ({len(loc.map)} places, {loc.map.model['arch']}; x, y in m, yaw in deg)")
        table.add_column(TABLE_COLUMNS[0], overflow="ellipsis", max_width=24)  # numbers are never cut, the name is
        for col in TABLE_COLUMNS[1:]:
            table.add_column(col, justify="left" if col == "status" else "right", no_wrap=True, min_width=len(col))
        results: list[LocalizationResult] = []
        for path in scans:
            res = loc.localize_file(path)
            results.append(res)
            if as_json:
                line = res.to_json_dict(str(path))
                line["timings_ms"] = {s: line["timings_ms"].get(s, 0.0) for s in STAGES}
                typer.echo(json.dumps(line))
            else:
                table.add_row(*table_row(path.name, res))
        if not as_json:
            console.print(table)
            for path, res in zip(scans, results):
                if res.status == "unreadable":  # the reader's message names the file
                    line = f"[yellow]unreadable:[/] {res.reason.removeprefix(UNREADABLE_PREFIX)}"
                else:
                    line = f"[yellow]not localized:[/] {path}: {res.reason}"
                if not res.success:
                    err_console.print(line, highlight=False, soft_wrap=True)
        summary = summarize(results)
        err_console.print(summary.line(), highlight=False, soft_wrap=True)
        if summary.exit_code:
            raise typer.Exit(code=summary.exit_code)
