"""The shipped weights must earn their place: they beat the same architecture at random initialisation.

On a small simulated world made here (seed 930, used by nothing else) and on the real KITTI 00 frames of
``../shared/data``, damaged queries (a 90 deg sector occluded, half the rings, 30 % of the points, at
random headings) are ranked by the shipped ``oreos-eq`` (v search, aligned re-ranking) and by two random
initialisations of it. The test fails if the shipped weights were swapped for random ones.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation.benchmark import ModelRow, evaluate_world, prepare_world, random_control
from oreos.evaluation.benchmark_report import mean_of
from oreos.evaluation.benchmark_real import REAL_HEADINGS_DEG, real_cases
from oreos.evaluation.benchmark_worlds import session_split
from oreos.evaluation.damage import get_conditions
from oreos.localization.localizer import load_model

CONDITIONS = ("sector90", "rings_half", "drop30")


@pytest.fixture(scope="module")
def rows() -> list[ModelRow]:
    torch.set_num_threads(1)
    shipped = load_model(arch="oreos-eq")
    return [ModelRow("shipped", "oreos-eq", shipped, False)] + [
        ModelRow(f"random-{s}", "oreos-eq", random_control(shipped, s), True) for s in (0, 1)]


@pytest.fixture(scope="module")
def sim_world(tmp_path_factory):
    from oreos.sim.sessions import simulate
    from oreos.sim.trajectory import LoopSpec
    from oreos.training.data import open_world

    out = tmp_path_factory.mktemp("learn") / "world"
    simulate(out, trajectory="loop", sessions=2, every=3, seed=930, change=0.3, workers=2,
             loop_spec=LoopSpec(length_m=180.0, laps=2))
    return open_world(out)


def recall_by_row(split, rows, world: str, headings=None) -> dict[str, float]:
    conds = get_conditions(list(CONDITIONS))
    sc = ScanContextMethod()
    data = prepare_world(split, conds, sensor="hdl64", max_range_m=80.0, sc=sc, world=world, headings_deg=headings)
    res = evaluate_world(split, data, rows, sc, conds, rerank_n=25)
    return {name: mean_of(per) for name, per in res.items()}


def test_shipped_weights_beat_random_init_on_simulated_damage(sim_world, rows):
    split = session_split(sim_world, max_queries=40, name="learn")
    r = recall_by_row(split, rows, "test-learning")
    # measured (shipped stage c, gaps filled): 97.5 % (rerank) / 81 % (v), random 87.5 % (rerank, the same
    # architecture with its gap filling) / 21 % (v); 120 trials (one is 0.8 points). The measure: the
    # shipped weights cut the random control's error by at least half.
    best_random = max(r["random-0 / rerank"], r["random-1 / rerank"])
    assert 1.0 - r["shipped / rerank"] <= 0.5 * (1.0 - best_random), r
    assert r["shipped / v"] >= max(r["random-0 / v"], r["random-1 / v"]) + 0.3, r


def test_shipped_weights_beat_random_init_on_real_kitti(shared_data, rows):
    split = next(c.split for c in real_cases(shared_data) if c.name == "kitti00")
    headings = np.tile(np.asarray(REAL_HEADINGS_DEG), len(split.query_refs) // len(REAL_HEADINGS_DEG))
    r = recall_by_row(split, rows, "test-learning-real", headings)
    # 6 real places, 5 queries x 4 headings x 3 damages = 60 trials (one is 1.7 points): random weights
    # re-rank 87-93 % right, the shipped ones must do strictly better and reach 95 %
    assert r["shipped / rerank"] > max(r["random-0 / rerank"], r["random-1 / rerank"]), r
    assert r["shipped / rerank"] >= 0.95, r
