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
    from oreos.localization.result import LocalizationResult
    from oreos.localization.localizer import Localizer

log = logging.getLogger(__name__)

Runner = Callable[[Callable[[int, Any, "LocalizationResult"], None]], tuple[list["LocalizationResult"], list[Any]]]


def run_with_pictures(plot: Path, loc: Localizer, map_dir: Path, inputs: Sequence[Path | None],
                      run: Runner) -> tuple[list[LocalizationResult], list[Any]]:
    """``run(on_result)`` with a picture written after each scan, then the batch's trajectory picture."""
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
            png = scan_figure(q.name, res, points, place_picture(loc.map, res))
            atomic_write_bytes(tmp / picture_name(i, q.name), png)

        results, runs = run(on_result)
        if len(runs) > 1:
            png = trajectory_figure(f"{map_dir} ({len(loc.map)} places)", loc.map.positions_xy(),
                                    [q.name for q in runs], results)
            atomic_write_bytes(tmp / TRAJECTORY_PNG, png)
        log.info("wrote %d pictures to %s", len(runs) + (len(runs) > 1), plot)
    return results, runs
