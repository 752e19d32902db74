"""``oreos localize --plot DIR``: the pictures of a run, written into an oreos output folder.

The folder is checked, locked and built in a hidden temp sibling like every
oreos output (:func:`oreos.storage.outputs.output_dir`): it appears whole at the end of
the run, a Ctrl-C leaves the old one, and a folder holding the user's files is
refused before anything is localized.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from oreos.cli.localize_judge import RunJudge
    from oreos.localization.result import LocalizationResult
    from oreos.plots.localization import TruthPicture
    from oreos.localization.localizer import Localizer

log = logging.getLogger(__name__)

Runner = Callable[[Callable[[int, Any, "LocalizationResult"], None]], tuple[list["LocalizationResult"], list[Any]]]


def truth_picture(judge: RunJudge | None, i: int, res: LocalizationResult) -> TruthPicture | None:
    """What scan ``i``'s pictures show of its truth (None without one)."""
    from oreos.plots.localization import TruthPicture

    if judge is None or judge.truth is None:
        return None
    e = judge.error(i, res)
    where = f"{judge.right_m:g} m, {judge.right_deg:g} deg"
    if e is None:
        return TruthPicture(judge.truth.poses[i], thresholds=where)
    return TruthPicture(judge.truth.poses[i], e.error_m, e.error_yaw_deg, e.right, where)


def run_with_pictures(plot: Path, loc: Localizer, map_dir: Path, inputs: Sequence[Path | None],
                      run: Runner, judge: RunJudge | None = None) -> tuple[list[LocalizationResult], list[Any]]:
    """``run(on_result)`` with a picture written after each scan, then the batch's trajectory picture;
    ``judge``: the scans' turns and truth, drawn too."""
    from oreos.storage.atomic import atomic_write_bytes
    from oreos.errors import OreosError
    from oreos.storage.outputs import output_dir
    from oreos.plots.localization import (TRAJECTORY_PNG, picture_name, place_picture, scan_figure,
                                          trajectory_figure)

    with output_dir(plot, "plots", inputs=inputs, option="--plot") as tmp:
        def on_result(i: int, q: Any, res: LocalizationResult) -> None:
            try:
                points = q.read() if res.status != "unreadable" else None
            except OreosError:
                points = None
            turn = judge.turns_deg[i] if judge is not None and judge.turns_deg is not None else None
            png = scan_figure(q.name, res, points, place_picture(loc.map, res), truth=truth_picture(judge, i, res),
                              turn_deg=turn)
            atomic_write_bytes(tmp / picture_name(i, q.name), png)

        results, runs = run(on_result)
        if len(runs) > 1:
            truths = None
            if judge is not None and judge.truth is not None:
                truths = [truth_picture(judge, i, res) for i, res in enumerate(results)]
            png = trajectory_figure(f"{map_dir} ({len(loc.map)} places)", loc.map.positions_xy(),
                                    [q.name for q in runs], results, truths)
            atomic_write_bytes(tmp / TRAJECTORY_PNG, png)
        log.info("wrote %d pictures to %s", len(runs) + (len(runs) > 1), plot)
    return results, runs
