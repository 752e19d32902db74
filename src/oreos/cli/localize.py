"""``oreos localize``: the pose of scan files in a place map."""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from oreos.cli.common import console, count, err_console, handle_errors, on_interrupt
from oreos.cli.options import (K, Gt, GtPoseTopic, Index, MapWeights, QuerySensor, Rotate, Threads, Topic, TurnSeed,
                               float_option)
from oreos.cli.localize_inputs import Query, expand_folders, file_time_s, open_bags, queries  # noqa: F401 (file_time_s)

from oreos.evaluation.truth import RIGHT_DEG, RIGHT_M

if TYPE_CHECKING:
    from rich.progress import Progress

    from oreos.cli.localize_judge import RunJudge

    from oreos.localization.result import LocalizationResult
    from oreos.localization.localizer import Localizer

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
    """Median total time of the scans that were read (NaN if none was): the localization alone."""
    startup_ms: float = float("nan")
    """Loading the model and the map and the warm-up call before the first scan (NaN: not measured)."""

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
        start = "" if math.isnan(self.startup_ms) else (f"; start-up {self.startup_ms:.0f} ms (model, map, warm-up; "
                                                        "not in the latency)")
        return (f"{self.scans} scan{'s' if self.scans != 1 else ''}: {self.localized} localized, {self.failed} not localized, "
                f"{self.unreadable} unreadable; median latency {lat}{start}")


def summarize(results: list[LocalizationResult], startup_ms: float = float("nan")) -> RunSummary:
    """The summary of a run from its results, in any order (and its start-up, when measured)."""
    import statistics  # not numpy's median: it imports numpy.ma (tens of ms at the end of every run)


    status = Counter(r.status for r in results)
    read = [float(r.timings_ms.get("total", 0.0)) for r in results if r.status != "unreadable"]
    return RunSummary(len(results), status["ok"], status["unreadable"],
                      float(statistics.median(read)) if read else float("nan"), startup_ms)


def _cell(x: float, nd: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{nd}f}"


TABLE_COLUMNS: tuple[str, ...] = ("scan", "x", "y", "yaw", "place", "fit", "status", "ms")
"""x, y in metres, yaw in degrees (world frame), ICP fitness, wall time of the localization alone (the run's
start-up is in the summary line); the model's yaw before ICP is in --json."""


def table_row(name: str, res: LocalizationResult) -> list[str]:
    """One row of the table: a failure shows '-' for the pose and its place, and its status says why."""
    ok = res.success
    return [
        name, _cell(res.x_m), _cell(res.y_m), _cell(res.yaw_deg, 1),
        str(res.candidate) if ok and res.candidate >= 0 else "-",
        _cell(res.fitness) if res.icp_tries else "-",
        _STATUS_CELL[res.status], f"{res.timings_ms.get('total', 0.0):.1f}",
    ]


class PosesFormat(str, Enum):
    """``--poses-format``: what evo reads."""

    kitti = "kitti"
    tum = "tum"


def poses_format_of(path: Path, fmt: PosesFormat | None) -> str:
    """The format of a poses file: as given, else KITTI for a ``.kitti`` name and TUM for any other."""
    if fmt is not None:
        return fmt.value
    return "kitti" if path.suffix.lower() == ".kitti" else "tum"


def poses_header(fmt: str, map_dir: Path, n_rows: int, n_scans: int, timed: bool) -> list[str]:
    """The comment lines of a --poses-out file: what a row is."""
    return [f"oreos localize in the map {map_dir}: the {n_rows} localized scans of {n_scans} (failures have no row), "
            "in scan order; each pose is T_world_lidar, the scan's LiDAR frame in the map's world frame",
            *format_lines(fmt, timed, "0-based, failures counted")]


def format_lines(fmt: str, timed: bool, index: str = "0-based") -> list[str]:
    """The comment lines that say a poses file's format and what its ``t`` is (``index``: how a scan's index
    is counted where ``t`` is that)."""
    if fmt == "kitti":
        return ["format KITTI: r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz (3x4 row-major), no time column"]
    return ["format TUM: t x y z qx qy qz qw (m, unit quaternion, qw >= 0)",
            "t: the scan's time in seconds (a bag message's header stamp, KITTI times.txt, an NCLT file name)"
            if timed else f"t: the scan's index in the run ({index}), not a time: not every scan's time is known"]


def _show_progress(n: int, as_json: bool) -> bool:
    """A bar on a terminal's stderr for more than one scan; not while JSON lines go to the same terminal."""
    return n > 1 and err_console.is_terminal and not (as_json and console.is_terminal)


def _progress_bar() -> Progress:
    """The commands' bar, but stdout left alone: JSON lines go to stdout, the bar to stderr."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TimeRemainingColumn(), TextColumn("{task.fields[info]}"), console=err_console, transient=True,
                    redirect_stdout=False, redirect_stderr=False)


def register(app: typer.Typer) -> None:
    @app.command("localize")
    @handle_errors
    def localize_cmd(
        map_dir: Path = typer.Argument(..., help="Map folder made by `oreos build-map`."),
        scans: list[Path] = typer.Argument(..., help="Scan files (.bin KITTI/NCLT, .pcd, .ply, .npy), folders of "
                                           "them, ROS bags (.bag, .mcap, a rosbag2 folder: every message of --topic) "
                                           "and Velodyne .pcap captures (every turn; pip install 'oreos[pcap]')."),
        k: K = 5,
        as_json: bool = typer.Option(False, "--json", help="One JSON object per scan on stdout instead of a table."),
        weights: MapWeights = None,
        index: Index = "auto",
        threads: Threads = 1,
        topic: Topic = None,
        poses_out: Path = typer.Option(None, "--poses-out", help="Write the localized poses (successes only) to this "
                                       "file for evo_ape / evo_traj; an existing file only with --force."),
        poses_format: PosesFormat = typer.Option(None, "--poses-format", help="Format of --poses-out and --gt-out: "
                                                 "tum (t x y z qx qy qz qw; default) or kitti (3x4, no time; the "
                                                 "default for a .kitti name)."),
        gt: Gt = None,
        pose_topic: GtPoseTopic = None,
        rotate: Rotate = None,
        seed: TurnSeed = 0,
        right_m: float = float_option(RIGHT_M, "--right-m", lo=0.0, hi=1000.0, lo_open=True, unit="m",
                                      help="With ground truth: a localized scan within this distance (and "
                                      "--right-deg) of its truth is right, else wrong (the benchmark's 1 m)."),
        right_deg: float = float_option(RIGHT_DEG, "--right-deg", lo=0.0, hi=180.0, lo_open=True, unit="deg",
                                        help="With ground truth: the yaw error a right localization may have "
                                        "(the benchmark's 5 deg)."),
        gt_out: Path = typer.Option(None, "--gt-out", help="With ground truth: write the truth of exactly the rows "
                                    "of --poses-out (the localized scans, same order, times and format) for "
                                    "evo_ape; an existing file only with --force."),
        force: bool = typer.Option(False, "--force", help="Replace an existing --poses-out or --rerun file."),
        plot: Path = typer.Option(None, "--plot", help="Write pictures to this folder: per scan a bird's-eye view of "
                                  "it aligned on its map place (and the first candidates); for several scans also "
                                  "trajectory.png, the localized poses on the map."),
        rerun: Path = typer.Option(None, "--rerun", help="Write a Rerun recording (.rrd: the map's places, each scan "
                                   "on the map by its pose, the localized path) for the rerun viewer; needs "
                                   "pip install 'oreos[rerun]'. An existing file only with --force."),
        sensor: QuerySensor = None,
    ) -> None:
        """Localize each scan: x, y, yaw in the map's world frame, with ICP fitness and timings.

        Every scan gets a row (a JSON line with --json), also one that cannot be
        read or localized: its pose is '-' (null), its status and reason say why,
        and the run goes on. A summary line ends the run (on stderr). A bag
        gives one row per message of its PointCloud2 topic.

        --poses-out writes one row per localized scan (TUM: t is the bag stamp
        or the scan's time when known, else the scan's index; the file's
        comment lines say which).

        --gt FILE|auto (or --pose-topic for a bag) gives every row its
        position and yaw error against the truth and whether it is right
        (within --right-m and --right-deg); the summary counts right, wrong
        and failed. --rotate DEG|random turns every scan (and its truth).

        Exit status: 0 every scan localized; 3 every file read but some scan not
        localized; 1 some file could not be read (or the map or an option is
        bad: one 'error:' line); 2 a usage error of the command line.
        """
        from oreos.errors import ConfigError
        from oreos.io.trajectory_writers import StampedPose, check_trajectory_out, write_trajectory
        from oreos.localization.localizer import UNREADABLE_PREFIX, Localizer, LocalizerConfig
        from oreos.models.onnx_runtime import set_inference_threads

        set_inference_threads(threads)  # torch is imported only for a model the ONNX runtime cannot run
        if poses_format is not None and poses_out is None and gt_out is None:
            raise ConfigError("--poses-format says the format of --poses-out; give --poses-out FILE")
        if gt_out is not None and gt is None and pose_topic is None:
            raise ConfigError("--gt-out writes the ground truth of the localized scans; give it with --gt FILE|auto "
                              "or --pose-topic TOPIC")
        for out, option in ((poses_out, "--poses-out"), (gt_out, "--gt-out")):
            if out is not None:
                check_trajectory_out(out, force=force, inputs=[map_dir, *scans], option=option)
                on_interrupt(f"{option} {out} was not written (nothing half-written is kept)")

        scans = expand_folders(scans)
        if plot is not None:
            from oreos.storage.outputs import check_output

            check_output(plot, "plots", inputs=[map_dir, *scans], option="--plot")
        if rerun is not None:
            from oreos.plots.rerun_recording import require_rerun

            from oreos.io.trajectory_writers import check_trajectory_out

            require_rerun()
            check_trajectory_out(rerun, force=force, inputs=[map_dir, *scans], option="--rerun")
            on_interrupt(f"--rerun {rerun} was not written (nothing half-written is kept)")
        t_start = time.perf_counter()  # the start-up, reported apart: the first scan's ms is its localization
        loc = Localizer.load(map_dir, config=LocalizerConfig(k=k, index=index), weights=weights, sensor=sensor)
        loc.warm_up()
        startup_ms = 1e3 * (time.perf_counter() - t_start)
        bags = open_bags(scans, topic)
        try:
            from oreos.cli.localize_rerun import with_recording
            from oreos.cli.localize_truth import judged_runs

            runs0, judge = judged_runs(loc, scans, bags, gt, pose_topic, rotate, seed, right_m, right_deg)
            if judge.truth is not None:
                err_console.print(f"ground truth: {judge.truth.source}", highlight=False, soft_wrap=True)
            runner = with_recording(rerun, loc, lambda on_result: _run(loc, scans, bags, as_json, startup_ms, on_result,
                                                                       runs=runs0, judge=judge))
            if plot is None:
                results, runs = runner(None)
            else:
                from oreos.cli.localize_plots import run_with_pictures

                on_interrupt(f"--plot {plot} was left as it was (nothing half-written is kept)")
                results, runs = run_with_pictures(plot, loc, map_dir, [map_dir, *scans], runner, judge)
                err_console.print(f"wrote {plot}: {len(runs)} scan picture{'s' if len(runs) != 1 else ''}"
                                  + (" and trajectory.png" if len(runs) > 1 else ""), highlight=False, soft_wrap=True)
            if rerun is not None:
                err_console.print(f"wrote {rerun}: a Rerun recording of {len(runs)} scan{'s' if len(runs) != 1 else ''} "
                                  f"(open it with: rerun {rerun})", highlight=False, soft_wrap=True)
            hints = {i: _sensor_hint(q, loc) for i, (q, res) in enumerate(zip(runs, results))
                     if res.status == "other_sensor"}
        finally:
            for bag in bags.values():
                bag.close()
        if not as_json:
            _print_whole(_table(map_dir, loc, runs, results, judge))
            for q, res in zip(runs, results):
                if res.status == "unreadable":  # the reader's message names the file
                    line = f"[yellow]unreadable:[/] {res.reason.removeprefix(UNREADABLE_PREFIX)}"
                else:
                    line = f"[yellow]not localized:[/] {q.label}: {res.reason}"
                if not res.success:
                    err_console.print(line, highlight=False, soft_wrap=True)
        for hint in hints.values():
            if hint:
                err_console.print(f"[yellow]hint:[/] {hint}", highlight=False, soft_wrap=True)
        timed = all(q.time_s is not None for q in runs)
        done = [i for i, res in enumerate(results) if res.success and res.T_world_scan is not None]
        for out, what in ((poses_out, "poses"), (gt_out, "true poses")):
            if out is None:
                continue
            poses = [results[i].T_world_scan for i in done] if what == "poses" else [judge.truth.poses[i] for i in done]
            rows = [StampedPose(runs[i].time_s if timed else float(i), T) for i, T in zip(done, poses)]
            fmt = poses_format_of(out, poses_format)
            header = poses_header(fmt, map_dir, len(rows), len(runs), timed)
            if what != "poses":
                header[0] = (f"the ground truth of the {len(rows)} localized scans of {len(runs)} by oreos localize "
                             f"in the map {map_dir} (the rows of its --poses-out), from {judge.truth.source}; "
                             "each pose is T_world_lidar")
            write_trajectory(out, rows, fmt, header)
            err_console.print(f"wrote {out}: {len(rows)} {what} ({fmt.upper()}"
                              f"{'' if fmt == 'kitti' else ', t = ' + ('time' if timed else 'scan index')})",
                              highlight=False, soft_wrap=True)
        summary = summarize(results, startup_ms)
        err_console.print(summary.line(), highlight=False, soft_wrap=True)
        judged = judge.summary_line(results)
        if judged is not None:
            err_console.print(judged, highlight=False, soft_wrap=True)
        if summary.exit_code:
            raise typer.Exit(code=summary.exit_code)


def _table(map_dir: Path, loc: Localizer, runs: list[Query], results: list[LocalizationResult], judge: RunJudge
           ) -> Any:
    """The run's table: a row a scan, no cell cut short (see :func:`_print_whole`)."""
    from rich.table import Table

    first, last = judge.columns()
    table = Table(title=f"{map_dir} ({count(len(loc.map), 'place')}, {loc.map.model['arch']}; x, y in m, yaw in deg)")
    table.add_column(TABLE_COLUMNS[0], no_wrap=True)
    for col in [*first, *TABLE_COLUMNS[1:-1], *last, TABLE_COLUMNS[-1]]:
        table.add_column(col, justify="left" if col in ("status", "right") else "right", no_wrap=True,
                         min_width=len(col))
    for i, (q, res) in enumerate(zip(runs, results)):
        row = table_row(q.name, res)
        before, after = judge.cells(i, res)
        table.add_row(row[0], *before, *row[1:-1], *after, row[-1])
    return table


def _print_whole(table: Any) -> None:
    """Print ``table`` on stdout at the width its cells need: on a terminal narrower than that (or into a file,
    which rich takes as 80 columns), its lines run longer rather than cut a name or a number short."""
    from rich.console import Console

    need = console.measure(table, options=console.options.update_width(100_000)).maximum
    if need <= console.width:
        console.print(table)
        return
    wide = Console(file=console.file, width=need, color_system=console.color_system, force_terminal=console.is_terminal,
                   no_color=console.no_color, highlight=False, legacy_windows=False)
    wide.print(table)


def _sensor_hint(q: Query, loc: Localizer) -> str:
    """For a scan of another sensor than the map's: which preset it fits (``""`` if none can be told); the
    file's laser ids tell its rings where it has them (``q.label`` is the file's path)."""
    from oreos.cli.sensor import fitting_preset_hint
    from oreos.errors import OreosError

    try:
        return fitting_preset_hint(q.read(), loc.sensor, q.label)
    except OreosError:
        return ""


def _run(loc: Localizer, scans: list[Path], bags: dict[Path, Any], as_json: bool, startup_ms: float,
         on_result: Callable[[int, Query, LocalizationResult], None] | None = None,
         *, runs: list[Query] | None = None, judge: RunJudge | None = None,
         ) -> tuple[list[LocalizationResult], list[Query]]:
    """Localize every query in order (JSON lines as they come), with a progress bar where one helps;
    ``on_result(i, query, result)`` after each. ``runs``: the queries, if not those of ``scans`` as they are
    (turned ones); ``judge``: their turns and truth, in the JSON lines."""
    import contextlib

    from oreos.localization.result_line import result_line

    runs = list(queries(loc, scans, bags)) if runs is None else runs
    results: list[LocalizationResult] = []
    show = _show_progress(len(runs), as_json)
    with (_progress_bar() if show else contextlib.nullcontext()) as bar:
        task = bar.add_task("localizing", total=len(runs), info="") if bar is not None else None
        for q in runs:
            res = q.localize()
            results.append(res)
            if on_result is not None:
                on_result(len(results) - 1, q, res)
            if as_json:
                line = result_line(res, q.label, time_s=q.time_s, startup_ms=startup_ms)
                if judge is not None:
                    line.update(judge.json_fields(len(results) - 1, res))
                typer.echo(json.dumps(line))
            if bar is not None:
                done = Counter(r.status for r in results)["ok"]
                bar.update(task, advance=1, info=f"{done} localized")
    return results, runs
