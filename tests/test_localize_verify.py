"""The localizer's ``k`` (how many candidate places it verifies) and its refusal of an ICP that moved too far
(``max_correction_m``), on the synthetic street with the exact hand-made model of ``localize_helpers``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, scan_at, street_world

from oreos.geometry import wrap_deg
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.localization.verification import judge_alignment
from oreos.map.place_map import PlaceMap

PLACE_X_M = 46.0
"""Map place 3 of the 8-place street (x = 10 + 12 * 3 m, y = 0)."""
QUERY = (47.5, 1.5, 30.0)
"""x, y, yaw of the query: 1.5 m along and 1.5 m across from place 3, so ICP moves it hypot(1.5, 1.5) = 2.12 m."""


@pytest.fixture(scope="module")
def world() -> np.ndarray:
    return street_world()


@pytest.fixture(scope="module")
def street(world):
    model = ProfileModel()
    return PlaceMap.build(StreetDataset(world, n=8), model, every_m=None), model


# ---------------------------------------------------------------------------- k
def test_k_sets_how_many_candidates_are_verified(street, world):
    pm, model = street
    loc = Localizer(pm, model, LocalizerConfig(k=5))
    scan = scan_at(world, 46.5, 0.4, 30.0)
    for k, want in ((1, 1), (2, 2), (3, 3), (8, 8), (20, 8), (None, 5)):  # None: the config's; at most the map
        res = loc.localize(scan, k)
        idx = [c.index for c in res.candidates]
        assert res.success and len(idx) == len(set(idx)) == want, (k, idx)
        assert res.candidate == 3 and res.candidate in idx
        tried = [c.index for c in res.candidates if math.isfinite(c.fitness)]
        assert 1 <= len(tried) <= want  # only candidates are tried
    ones = loc.localize(scan, 1)
    assert ones.icp_tries == 1 and ones.candidates[0].index == 3  # the only candidate, tried once
    assert [c.index for c in loc.localize(scan, 3).candidates] == [c.index for c in loc.localize(scan, 8).candidates][:3]


# ---------------------------------------------------------------------------- max_correction_m
def test_an_icp_that_moved_more_than_the_bound_is_refused(street, world):
    pm, model = street
    scan = scan_at(world, *QUERY)
    free = Localizer(pm, model, LocalizerConfig(max_correction_m=20.0)).localize(scan)
    assert free.success and free.candidate == 3, free.reason
    moved = math.hypot(free.x_m - PLACE_X_M, free.y_m - 0.0)
    assert moved == pytest.approx(math.hypot(1.5, 1.5), abs=0.1)

    refused = Localizer(pm, model, LocalizerConfig(max_correction_m=2.0)).localize(scan)
    assert not refused.success and refused.status == "not_verified"
    assert refused.reason == f"ICP moved {moved:.1f} m from place 3, more than 2 m"
    assert math.isnan(refused.x_m) and refused.T_world_scan is None  # no pose: only the best guess
    guess = refused.best_guess
    assert guess is not None and guess.candidate == 3
    assert guess.x_m == pytest.approx(QUERY[0], abs=0.1) and guess.y_m == pytest.approx(QUERY[1], abs=0.1)


def test_an_icp_just_inside_the_bound_is_accepted(street, world):
    pm, model = street
    res = Localizer(pm, model, LocalizerConfig(max_correction_m=2.3)).localize(scan_at(world, *QUERY))
    assert res.success and res.reason == "ok" and res.candidate == 3
    assert res.x_m == pytest.approx(QUERY[0], abs=0.1) and res.y_m == pytest.approx(QUERY[1], abs=0.1)
    assert abs(wrap_deg(res.yaw_deg - QUERY[2])) < 0.5


def test_the_default_bound_is_20_m_either_side_of_the_verdict():
    """The shipped ``max_correction_m`` (20 m) on the verdict alone: 20.5 m refused, 19.5 m accepted."""
    cfg = LocalizerConfig()
    T = np.eye(4)
    assert judge_alignment(0.9, 20.5, T, 7, 1, cfg) == "ICP moved 20.5 m from place 7, more than 20 m"
    assert judge_alignment(0.9, 19.5, T, 7, 1, cfg) == ""
    assert judge_alignment(0.9, 20.0, T, 7, 1, cfg) == ""  # the bound itself is inside
