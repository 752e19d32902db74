"""``oreos evaluate``: the paper's protocols for several methods on several datasets."""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import numpy as np
import typer
from rich.markup import escape

from oreos.cli.common import console, err_console, handle_errors, kept_as_it_was, progress
from oreos.cli.options import DataSensor, ForceOutput, Threads, float_option, int_option
from oreos.errors import ConfigError


def _open_group(spec: str, sensor: str | None):
    """The sessions of one evaluation world, the first being the map.

    ``spec`` is one dataset folder (a KITTI-style sequence: map = first 170 s),
    a KITTI-layout root whose ``sequences/`` are sessions of one world (the
    simulator's output; one session is split by time like a sequence), or
    comma-joined paths of either kind.
    """
    from oreos.training.data import open_world

    paths = [p for p in spec.split(",") if p]
    if not paths:
        raise ConfigError(f"DATA {spec!r} names no dataset")
    return [ds for p in paths for ds in open_world(p, sensor=sensor)]


def _subset_mask(R: int, Q: int, rotations: np.ndarray, n_queries: int, rotation_step_deg: float) -> np.ndarray:
    """The FPFH subset: :func:`oreos.evaluation.protocols.subset_mask`."""
    from oreos.evaluation.protocols import subset_mask

    return subset_mask(R, Q, rotations, n_queries, rotation_step_deg)


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    @handle_errors
    def evaluate_cmd(
        data: list[str] = typer.Argument(..., help="Evaluation worlds: a KITTI-style sequence (map = first 170 s), "
                                                   "a root with sequences/ (sessions of one world: the first is the "
                                                   "map, the others are queries), or comma-joined paths."),
        methods: str = typer.Option(None, "--methods", "-m", show_default=False,
                                    help="Comma-separated methods to compare (default: those of oreos, oreos-eq, "
                                    "locnet, locnet++, fpfh, scancontext that can run here; the others are named)."),
        out: Path = typer.Option(..., "--out", "-o", help="Output folder (figures, results.md, results.json): new, empty "
                             "or an earlier evaluation's (replaced whole)."),
        weights: list[str] = typer.Option([], "--weights", "-w", help="METHOD=PATH.safetensors (repeatable); "
                                          "oreos / oreos-eq default to the shipped weights."),
        queries: int = int_option(0, "--queries", lo=0, hi=1_000_000, help="At most this many queries per dataset "
                                  "(0: all)."),
        rotation_step: float = float_option(10.0, "--rotation-step", lo=0.0, lo_open=True, hi=180.0, unit="deg",
                                            help="Query rotations 0..180 deg in this step."),
        map_split: float = float_option(170.0, "--map-split", lo=0.0, lo_open=True, hi=1_000_000.0, unit="s",
                                        help="Seconds of a single sequence that form the map."),
        map_spacing: float = float_option(0.0, "--map-spacing", lo=0.0, hi=1000.0, unit="m",
                                          help="Thin map places to this spacing in m (0: all)."),
        fpfh_queries: int = int_option(10, "--fpfh-queries", lo=0, hi=1_000_000, help="FPFH+RANSAC runs on this "
                                       "many queries (it is slow)."),
        fpfh_rotation_step: float = float_option(30.0, "--fpfh-rotation-step", lo=0.0, lo_open=True, hi=180.0,
                                                 unit="deg", help="FPFH+RANSAC runs at rotations that are multiples "
                                                 "of this."),
        fpfh_place: str = typer.Option("locnet++", "--fpfh-place", help="Place method that FPFH+RANSAC refines."),
        fpfh_iterations: int = int_option(100_000, "--fpfh-iterations", lo=1, hi=100_000_000,
                                          help="RANSAC iterations at most."),
        rerank: int = int_option(1, "--rerank", lo=1, hi=100_000, help="oreos-eq: re-rank the first N places by "
                                 "the aligned correlation of w, as oreos localize / demo do (50); 1: v alone, "
                                 "the paper's k = 1 search."),
        sensor: DataSensor = None,
        threads: Threads = 1,
        as_json: bool = typer.Option(False, "--json", help="Print the JSON of every number instead of the tables."),
        force: ForceOutput = False,
    ) -> None:
        """Metric global localization vs rotation, recall@k, yaw error, runtime and PR metrics."""
        from oreos.baselines.factory import make_method, parse_methods, parse_weights
        from oreos.baselines.fpfh import FpfhConfig
        from oreos.evaluation.protocols import ProtocolConfig, make_split, run_evaluation
        from oreos.evaluation.report import markdown, summarize, write_outputs

        import torch

        from oreos.storage.outputs import check_output, output_dir

        inputs = [Path(p) for spec in data for p in spec.split(",") if p] + [Path(w.split("=", 1)[-1]) for w in weights]
        check_output(out, "evaluate", force=force, inputs=inputs)
        kept_as_it_was(out)
        torch.set_num_threads(threads)  # the numbers were checked by their options (oreos.cli.options)
        wmap = parse_weights(weights)
        if methods is None:  # the default: every method that can run here, the others named in one line
            from oreos.baselines.factory import available_methods

            names, skipped = available_methods(weights=wmap, fpfh_place=fpfh_place)
            if skipped:
                err_console.print(escape("skipped: " + "; ".join(f"{n} ({why})" for n, why in skipped.items())
                                  + "; name the methods with --methods"), highlight=False, soft_wrap=True)
            if not names:
                raise ConfigError("no method can run here: " + "; ".join(f"{n}: {w}" for n, w in skipped.items()))
        else:
            names = parse_methods(methods)
        rotations = tuple(float(a) for a in np.arange(0.0, 180.0 + 1e-9, rotation_step))
        cfg = ProtocolConfig(rotations_deg=rotations, max_queries=queries or None, map_split_s=map_split,
                             map_spacing_m=map_spacing)
        groups = [_open_group(spec, sensor) for spec in data]
        command = "oreos evaluate " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if len(sys.argv) > 2 else "oreos evaluate"
        summaries, all_results = [], []
        for spec, datasets in zip(data, groups):
            split = make_split(datasets, cfg, name=",".join(Path(p).name or p for p in spec.split(",")))
            built = [make_method(n, weights=wmap, fpfh_place=fpfh_place,
                                 fpfh_config=FpfhConfig(max_iterations=fpfh_iterations)) for n in names]
            if rerank > 1 and "oreos-eq" in names:  # the localizer's ranking in place of v alone
                from oreos.evaluation.reranked import RerankedMethod

                built = [RerankedMethod(f"oreos-eq (rerank {rerank})", m.model, rerank) if m.name == "oreos-eq" else m
                         for m in built]
            R, Q = len(rotations), len(split.query_refs)
            subsets = {}
            if "fpfh" in names:
                subsets["fpfh"] = _subset_mask(R, Q, np.asarray(rotations), fpfh_queries, fpfh_rotation_step)
            with progress() as bar:
                t_map = bar.add_task(f"{split.name}: map", total=len(split.map_refs), info="")
                t_q = bar.add_task(f"{split.name}: queries", total=Q, info=f"{R} rotations x {len(built)} methods")
                results = run_evaluation(
                    split, built, cfg, subsets=subsets,
                    on_map_place=lambda: bar.advance(t_map), on_query=lambda: bar.advance(t_q),
                )
            summary = summarize(split, results, cfg, rerank=rerank if "oreos-eq" in names else 1)
            summaries.append(summary)
            all_results.append(results)
            if not as_json:
                typer.echo(markdown(summary))
        with output_dir(out, "evaluate", force=force, inputs=inputs) as work:
            files = {k: out / p.name for k, p in write_outputs(work, summaries, all_results, command).items()}
        if as_json:
            typer.echo(json.dumps({"command": command, "datasets": summaries}, indent=1))
        else:
            console.print(f"wrote {files['markdown']}, {files['json']} and {len(files) - 2} figures in {out}",
                          highlight=False)
        err_console.print(f"figures: {', '.join(str(p.name) for k, p in files.items() if k not in ('markdown', 'json'))}",
                          highlight=False)
