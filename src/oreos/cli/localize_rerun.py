"""``oreos localize --rerun FILE``: the run as a Rerun recording (:mod:`oreos.plots.rerun_recording`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from oreos.localization.result import LocalizationResult
    from oreos.localization.localizer import Localizer

OnResult = Callable[[int, Any, "LocalizationResult"], None]
Runner = Callable[[OnResult | None], tuple[list["LocalizationResult"], list[Any]]]


def with_recording(path: Path | None, loc: Localizer, run: Runner) -> Runner:
    """``run`` with every result also logged to a recording at ``path`` (None: ``run`` as it is). The file
    appears when the run ends; a failed or interrupted run leaves none."""
    if path is None:
        return run

    def recorded(on_result: OnResult | None) -> tuple[list[LocalizationResult], list[Any]]:
        from oreos.errors import OreosError
        from oreos.plots.rerun_recording import RerunRecording

        recording = RerunRecording(path, loc.map)

        def both(i: int, q: Any, res: LocalizationResult) -> None:
            if on_result is not None:
                on_result(i, q, res)
            try:
                points = q.read() if res.status != "unreadable" else None
            except OreosError:
                points = None
            recording.log_result(i, q.name, res, points)

        try:
            out = run(both)
        except BaseException:
            recording.close(keep=False)
            raise
        recording.close()
        return out

    return recorded
