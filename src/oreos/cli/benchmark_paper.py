"""``oreos benchmark --mode paper | paper-quick``: the paper's experiments on its own held-out worlds, one command."""

from __future__ import annotations

import os
from pathlib import Path

from rich.markup import escape

from oreos.cli.common import console, err_console, progress
from oreos.errors import ConfigError


def run_paper_mode(mode: str, *, data: Path, out: Path, docs: Path | None, workers: int, force: bool, command: str,
                   queries: int, rotation_step: float | None, fpfh_queries: int | None,
                   fpfh_rotation_step: float | None, unused: dict[str, object]) -> None:
    """Simulate (or reuse) the mode's worlds, run every row on them, write ``out`` and the ``docs`` page."""
    import torch

    from oreos.evaluation.benchmark_run import git_commit
    from oreos.evaluation.benchmark_worlds import ensure_world
    from oreos.evaluation.paper_page import check_page, write_outputs
    from oreos.evaluation.paper_run import run_paper
    from oreos.evaluation.paper_spec import PAPER_MODES
    from oreos.storage.outputs import check_output, output_dir

    given = [opt for opt, value in unused.items() if value]
    if given:
        raise ConfigError(f"{', '.join(given)}: not used by --mode {mode} (its rows and worlds are fixed: docs/paper.md)")
    spec = PAPER_MODES[mode].with_sizes(queries=queries or None, rotation_step_deg=rotation_step,
                                        fpfh_queries=fpfh_queries, fpfh_rotation_step_deg=fpfh_rotation_step)
    torch.set_num_threads(1)
    check_output(out, "benchmark", force=force, inputs=[data])
    for w in spec.worlds:
        check_output(data / w.name, "sim", option="--data")
    if docs is not None:
        check_page(docs)
    commit = git_commit(Path(__file__).resolve().parents[3])
    with progress() as bar:
        task = bar.add_task(f"paper {mode}", total=None, info="")

        def cb(label: str, done: int, total: int) -> None:
            bar.update(task, description=label, completed=done, total=total, info="")

        worlds = {}
        for w in spec.worlds:
            worlds[w.name] = ensure_world(w, data, workers=workers,
                                          progress=lambda d, t, _n=w.name: cb(f"simulate {_n}", d, t))
        result = run_paper(spec, worlds, progress=cb)
    result["commit"] = commit
    if result["skipped"]:
        err_console.print(escape("skipped: " + "; ".join(f"{n} ({why})" for n, why in result["skipped"].items())),
                          highlight=False, soft_wrap=True)
    with output_dir(out, "benchmark", force=force, inputs=[data]) as work:
        write_outputs(result, command, work)
    if docs is not None:
        write_outputs(result, command, None, docs)
    for name, w in result["worlds"].items():
        for c in w["claims"]:
            mark = "not measured" if c["holds"] is None else ("[green]holds[/]" if c["holds"] else "[red]does not hold[/]")
            console.print(escape(f"{name}: {c['subject']}: {c['claim']}: {c['measured']}") + f" — {mark}", highlight=False)
    console.print(f"{result['seconds'] / 60:.1f} min (load average now {os.getloadavg()[0]:.1f}); wrote "
                  f"{out / 'paper.md'}" + (f" and {docs}" if docs else ""), highlight=False)
