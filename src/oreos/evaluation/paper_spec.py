"""The paper's experiments as one run: its worlds, its sizes, and the paper's own numbers to stand beside them.

``oreos benchmark --mode paper`` (:mod:`oreos.evaluation.paper_run`) runs the
Experiments section of Schaupp et al., "OREOS: Oriented Recognition of 3D
Point Clouds in Outdoor Scenarios" (IROS 2019) on two simulated worlds that
no training, validation or test run uses:

* ``kitti00`` (seed 920): the real KITTI 00 drive through a simulated town,
  HDL-64E, one session; queries revisit a place at least 30 s after the map
  frame (``revisit_split``, 1.5 m). The paper's own split (map = the first
  170 s, queries 3 m apart) leaves only 117 queries on this drive (every 2nd
  pose), so every revisiting frame is a query (about 1.7 m apart).
* ``campus`` (seed 921): an NCLT-like world: a 1.5 km loop driven both ways in
  each of two sessions, long-term change 0.5 between them, an HDL-32E; map =
  session 0, queries = session-1 frames with a map place within 1.5 m, at
  least 3 m apart (the paper's NCLT protocol). The simulator makes towns, not
  campuses: its districts (park, villas, residential, downtown, industrial)
  are drawn from the seed.

``paper-small`` runs every row and the whole sweep on the same two seeds'
worlds made smaller (KITTI 00 at every 8th pose, a 500 m campus loop at every
3rd pose) and 30 queries each: what a shared 2-core machine finishes in about
30 minutes. ``paper-quick`` (seeds 930, 931) runs the same code on small worlds in minutes
(a check that it works, not a result). Seeds of every other run: training
100-165, validation 200-201, 210, 220, test 300-301, the issue-6 evaluation 0-9,
the benchmark 900-902 and 910-912, the demo 20191.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from oreos.errors import ConfigError
from oreos.evaluation.benchmark_worlds import WorldSpec

PAPER_SEEDS: tuple[int, ...] = (920, 921, 930, 931)
"""Evaluation-only seeds of the paper mode's worlds (no training, validation or other evaluation uses them)."""


@dataclass(frozen=True)
class PaperWorld(WorldSpec):
    """A world of the paper mode: a benchmark world with its sensor, its split and the paper's data set it stands for."""

    sensor: str = "hdl64"
    split: str = "revisit"
    """``revisit`` (one session: queries revisit a place >= 30 s later) or ``sessions`` (map = session 0)."""
    paper_dataset: str = "KITTI"
    """``KITTI`` or ``NCLT``: the paper's numbers this world stands beside."""

    def simulate_kwargs(self) -> dict[str, Any]:
        return {**super().simulate_kwargs(), "sensor": self.sensor}


@dataclass(frozen=True)
class PaperMode:
    """One paper run: worlds, queries, the yaw sweep, k, and the FPFH + RANSAC budget."""

    name: str
    worlds: tuple[PaperWorld, ...]
    max_queries: int
    rotation_step_deg: float = 10.0
    max_k: int = 25
    fpfh_queries: int = 15
    """FPFH + RANSAC runs on this many queries of a world (evenly spread, the same every run) ..."""
    fpfh_rotation_step_deg: float = 30.0
    """... at the rotations that are multiples of this."""
    fpfh_iterations: int = 100_000
    """RANSAC iterations at most (Open3D stops earlier at 0.999 confidence)."""
    rerank: int = 50
    """``oreos-eq / rerank``: the first places by ``v`` re-ranked by ``w``, as the localizer does."""
    control_seed: int = 0
    """Seed of every random-initialisation control."""

    def rotations_deg(self) -> tuple[float, ...]:
        """0, step, 2 step, ... up to 180 deg (the paper: 10 deg steps)."""
        n = int(np.floor(180.0 / self.rotation_step_deg + 1e-9))
        return tuple(round(i * self.rotation_step_deg, 6) for i in range(n + 1))

    def with_sizes(self, *, queries: int | None = None, rotation_step_deg: float | None = None,
                   fpfh_queries: int | None = None, fpfh_rotation_step_deg: float | None = None) -> PaperMode:
        """The same mode with other sizes (a reduced run); None keeps the mode's."""
        out = replace(self, max_queries=queries or self.max_queries,
                      rotation_step_deg=rotation_step_deg or self.rotation_step_deg,
                      fpfh_queries=self.fpfh_queries if fpfh_queries is None else fpfh_queries,
                      fpfh_rotation_step_deg=fpfh_rotation_step_deg or self.fpfh_rotation_step_deg)
        if not 0 < out.rotation_step_deg <= 180 or not 0 < out.fpfh_rotation_step_deg <= 180:
            raise ConfigError("rotation steps must be in (0, 180] deg")
        return out


KITTI00 = PaperWorld(
    "kitti00", "the real KITTI 00 drive (every 2nd pose, 5 Hz) through a simulated town, HDL-64E, one session; "
    "queries: frames that revisit a map frame's place (1.5 m) at least 30 s later", "kitti00", 920, 1, 2, 0.0)
CAMPUS = PaperWorld(
    "campus", "NCLT-like: a 1.5 km loop driven both ways in each of two sessions, long-term change 0.5, HDL-32E; "
    "map: session 0; queries: session-1 frames with a map place within 1.5 m, >= 3 m apart", "loop", 921, 2, 2, 0.5,
    loop_length_m=1500.0, sensor="hdl32", split="sessions", paper_dataset="NCLT")

PAPER_MODES: dict[str, PaperMode] = {
    "paper": PaperMode("paper", (KITTI00, CAMPUS), max_queries=300),
    "paper-small": PaperMode(
        "paper-small",
        (replace(KITTI00, description="the real KITTI 00 drive (every 8th pose, 1.25 Hz) through the same simulated "
                 "town, HDL-64E, one session; queries: frames that revisit a map frame's place (1.5 m) at least "
                 "30 s later", every=8),
         replace(CAMPUS, description="NCLT-like: a 500 m loop driven both ways in each of two sessions (every 3rd "
                 "pose), long-term change 0.5, HDL-32E; map: session 0; queries: session-1 frames with a map place "
                 "within 1.5 m, >= 3 m apart", every=3, loop_length_m=500.0)),
        max_queries=30, fpfh_queries=8),
    "paper-quick": PaperMode(
        "paper-quick",
        (PaperWorld("kitti00", "a 300 m loop driven once each way, HDL-64E, one session (a small stand-in for "
                    "the KITTI 00 replay)", "loop", 930, 1, 2, 0.0, loop_length_m=300.0),
         PaperWorld("campus", "a 300 m loop, two sessions with change 0.5, HDL-32E", "loop", 931, 2, 2, 0.5,
                    loop_length_m=300.0, sensor="hdl32", split="sessions", paper_dataset="NCLT")),
        max_queries=40, rotation_step_deg=30.0, fpfh_queries=4, fpfh_rotation_step_deg=90.0),
}
"""``paper``: the full run (hours on a 2-core machine: worlds of 2,271 and 2 x 1,500 scans, 300 queries each).
``paper-small``: the same experiments (every row, every 10 deg, k = 1..25) on the same towns sampled coarser and
30 queries a world, sized for a shared 2-core machine (about 30 min after its worlds are simulated once).
``paper-quick``: minutes, small stand-in worlds: it checks the command, it measures nothing."""


# ----------------------------------------------------------------------------- the paper's own numbers

PAPER_RUNTIME_MS: dict[str, dict[str, dict[str, float]]] = {
    "NCLT": {
        "FPFH": {"feature_extraction": 414.0, "ransac": 3149.0, "icp": 27.0, "total": 3590.0},
        "LocNet (base/++)": {"preprocessing": 56.5, "cnn": 1.0, "nn_search": 1.0, "total": 58.5},
        "OREOS": {"preprocessing": 12.0, "cnn": 2.37, "nn_search": 1.0, "yaw": 1.0, "icp": 25.0, "total": 41.37},
    },
    "KITTI": {
        "FPFH": {"feature_extraction": 564.0, "ransac": 2124.0, "icp": 24.0, "total": 2712.0},
        "LocNet (base/++)": {"preprocessing": 79.4, "cnn": 1.0, "nn_search": 1.0, "total": 81.0},
        "OREOS": {"preprocessing": 19.0, "cnn": 2.89, "nn_search": 1.0, "yaw": 1.0, "icp": 15.0, "total": 39.0},
    },
}
"""Table I (NCLT top, KITTI bottom), ms; a GTX 980 Ti and an i7-4810MQ. Columns: Preprocessing, Feature
Extraction, CNN, NN Loc, FCN (our ``yaw``), RANSAC, ICP, Total."""

PAPER_YAW: dict[str, dict[str, tuple[float, float, float]]] = {
    "NCLT": {"FPFH + RANSAC": (9.47, 26.65, 58.0), "OREOS": (15.95, 21.31, 100.0)},
    "KITTI": {"FPFH + RANSAC": (13.28, 32.19, 97.0), "OREOS": (12.67, 15.23, 100.0)},
}
"""Table II: |yaw error| before ICP, (mean deg, std deg, recall %)."""

PAPER_FIG4: dict[str, str] = {
    "NCLT": "OREOS and LocNet++ about 60 % at small yaw; only OREOS stays high as the yaw grows; LocNet without a "
            "yaw estimate fails; LocNet++ with FPFH + RANSAC 20-40 % for misaligned scans; a rise towards 180 deg "
            "(some sessions drive the campus the other way)",
    "KITTI": "every method higher than on NCLT; OREOS above LocNet (base); LocNet++ with FPFH + RANSAC leads, "
             "FPFH + RANSAC almost 100 %",
}
"""Fig. 4, in the paper's words (the figure gives no numbers in the text)."""

PAPER_FIG5 = ("OREOS outperforms LocNet (base) and is similar to LocNet++ at higher k; LocNet++ has an edge at "
              "small k")
"""Fig. 5, in the paper's words."""

PAPER_NCLT_SMALL_YAW_RECALL = 0.60
"""Fig. 4 (NCLT): 'approximately 60 % localization recall' of OREOS and LocNet++ for small yaw discrepancies."""
PAPER_FR_BAND = (0.20, 0.40)
"""Fig. 4 (NCLT): LocNet++ with FPFH + RANSAC 'between 20 %-40 % for misaligned point clouds'."""
