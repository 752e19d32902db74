"""``oreos benchmark``: the retrieval and localization benchmark, from data it makes itself."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer

from oreos.cli.common import console, handle_errors, progress
from oreos.cli.options import MAX_PROCESSES, ForceOutput, float_option, int_option


def register(app: typer.Typer) -> None:
    @app.command("benchmark")
    @handle_errors
    def benchmark_cmd(
        mode: str = typer.Option("quick", "--mode", help="quick (CI, minutes) or full (maps of 1,000-2,000 places, "
                                 "400 queries a world); sensors: a world for each sensor family (VLP-16, OS1-64, OS0-64, Livox Avia; "
                                 "sensors-quick: the same, tiny); paper: the OREOS paper's experiments on two held-out worlds "
                                 "(docs/paper.md; hours), paper-small: the same on coarser worlds, 30 queries "
                                 "each (about 30 min), paper-quick: tiny worlds, a check in minutes."),
        data: Path = typer.Option(Path("data/benchmark"), "--data", help="Where the benchmark's worlds are simulated "
                                  "(reused when the spec and the simulator are unchanged)."),
        out: Path = typer.Option(Path("out/benchmark"), "--out", "-o", help="Folder for results.json, results.md, figures."),
        docs: Path = typer.Option(None, "--docs", help="Also write the page here (e.g. docs/results.md), "
                                  "figures in its img/ folder, the JSON beside it."),
        weights: list[Path] = typer.Option([], "--weights", "-w", help="Weights to benchmark instead of the shipped "
                                           "oreos-eq and oreos (repeatable; the first is the default model)."),
        conditions: str = typer.Option(None, "--conditions", help="Comma-separated subset of the conditions."),
        shared: Path = typer.Option(None, "--shared", help="Real data folder (default: ../shared/data or "
                                    "$OREOS_SHARED_DATA, skipped when absent)."),
        workers: int = int_option(2, "--workers", "-j", lo=1, hi=MAX_PROCESSES, help="Processes simulating the "
                                  "worlds."),
        no_localize: bool = typer.Option(False, "--no-localize", help="Retrieval only (skip the ICP-verified run)."),
        queries: int = int_option(0, "--queries", lo=0, hi=1_000_000, help="--mode paper*: at most this many "
                                  "queries a world (0: the mode's, 300 for paper, 30 for paper-small)."),
        rotation_step: float = float_option(None, "--rotation-step", lo=0.0, lo_open=True, hi=180.0, unit="deg",
                                            help="--mode paper*: the yaw sweep's step (default: the mode's, 10 for "
                                            "paper)."),
        fpfh_queries: int = int_option(None, "--fpfh-queries", lo=0, hi=1_000_000, help="--mode paper*: FPFH + "
                                       "RANSAC runs on this many queries a world (default: the mode's, 15 for paper, 8 for "
                                       "paper-small)."),
        fpfh_rotation_step: float = float_option(None, "--fpfh-rotation-step", lo=0.0, lo_open=True, hi=180.0,
                                                 unit="deg", help="--mode paper*: ... at the rotations that are "
                                                 "multiples of this (default: the mode's, 30 for paper)."),
        force: ForceOutput = False,
        sensor: str = typer.Option(None, "--sensor", "-s", help="Your LiDAR (preset or sensor .yaml file): the worlds "
                                   "are simulated with it, the models see it through their own projection "
                                   "(default: the HDL-64E)."),
    ) -> None:
        """Simulate held-out worlds, damage the queries, rank the map with every model, its random control, LocNet,
        LocNet++ and Scan Context; poses from the true place (with FPFH + RANSAC); the real frames."""
        import os

        import torch

        from oreos.evaluation.benchmark_report import check_docs_page, targets, write_report
        from oreos.evaluation.benchmark_run import git_commit, run_benchmark
        from oreos.evaluation.benchmark_worlds import check_world_folders
        from oreos.localization.localizer import load_model
        from oreos.storage.outputs import check_output, output_dir

        from oreos.evaluation.paper_spec import PAPER_MODES

        command = "oreos benchmark " + " ".join(shlex.quote(a) for a in sys.argv[2:])
        if mode in PAPER_MODES:
            from oreos.cli.benchmark_paper import run_paper_mode

            run_paper_mode(mode, data=data, out=out, docs=docs, workers=workers, force=force, command=command,
                           queries=queries, rotation_step=rotation_step, fpfh_queries=fpfh_queries,
                           fpfh_rotation_step=fpfh_rotation_step,
                           unused={"--weights": weights, "--conditions": conditions, "--shared": shared,
                                   "--no-localize": no_localize})
            return
        given = [o for o, v in (("--queries", queries), ("--rotation-step", rotation_step),
                                ("--fpfh-queries", fpfh_queries), ("--fpfh-rotation-step", fpfh_rotation_step)) if v]
        if given:
            from oreos.errors import ConfigError

            raise ConfigError(f"{', '.join(given)}: only --mode paper, paper-small and paper-quick use them")
        torch.set_num_threads(1)
        if sensor is not None:
            from oreos.sensors.lookup import get_sensor
            from oreos.sim.beams import LidarParams

            LidarParams.from_sensor(get_sensor(sensor))  # one error line unless the simulator can cast it
        check_output(out, "benchmark", force=force, inputs=[data])
        check_world_folders(mode, data)
        if docs is not None:
            check_docs_page(docs)
        if weights:
            models = {}
            for p in weights:
                m = load_model(p)
                models[f"{m.config.arch} ({p.name})"] = m
        else:
            models = {"oreos-eq": load_model(arch="oreos-eq"), "oreos": load_model(arch="oreos")}
        from oreos.baselines.factory import is_shipped
        from oreos.baselines.factory import load_model as load_method_model

        baselines = {n: load_method_model(n, {}) for n in ("locnet", "locnet++") if is_shipped(n)}
        if shared is None:
            env = os.environ.get("OREOS_SHARED_DATA")
            shared = Path(env) if env else Path("..") / "shared" / "data"
        commit = git_commit(Path(__file__).resolve().parents[3])  # the code this run uses
        with progress() as bar:
            task = bar.add_task("benchmark", total=None, info="")

            def cb(label: str, done: int, total: int) -> None:
                bar.update(task, description=label, completed=done, total=total, info="")

            result = run_benchmark(mode, data, models, shared=shared if shared.is_dir() else None,
                                   conditions=conditions.split(",") if conditions else None, workers=workers,
                                   localize=not no_localize, progress=cb, baselines=baselines, sensor=sensor)
        result["commit"] = commit
        result["load_average_end"] = list(os.getloadavg())
        with output_dir(out, "benchmark", force=force, inputs=[data]) as work:
            write_report(result, work, command)
        if docs is not None:
            write_report(result, None, command, docs)
        for t in targets(result):
            mark = "[green]met[/]" if t["met"] else "[red]not met[/]"
            console.print(f"{t['world']}: {t['target']}: {t['measured']} — {mark}", highlight=False)
        console.print(f"wrote {out / 'results.md'}" + (f" and {docs}" if docs else ""), highlight=False)
