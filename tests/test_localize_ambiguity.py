"""The ambiguity check: a scan that fits two places far apart nearly as well is refused, with no pose."""

from __future__ import annotations

import math

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, street_world

from oreos.errors import ConfigError
from oreos.geometry import rotate_points_yaw, se2_to_matrix
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.map.place_map import PlaceMap
from oreos.localization.verification import Alignment, ambiguity_reason, distinctness, strongest_rival

FAR_M = 200.0


class StreetWithTwin(StreetDataset):
    """The street's places, and a copy of place 2's scan recorded at a pose ``FAR_M`` further along x."""

    def __init__(self, world: np.ndarray, twin: bool) -> None:
        super().__init__(world, n=6)
        if twin:
            self.frame_ids = list(range(7))
            self.paths = [*self.paths, self.paths[0].with_name("000006.bin")]
            T = self.poses[2]
            self.poses = np.concatenate([self.poses, se2_to_matrix(T[0, 3] + FAR_M, T[1, 3], 0.0, 1.73)[None]])
            self.times_s = np.arange(7, dtype=np.float64)

    def read_points(self, index: int) -> np.ndarray:
        return super().read_points(2 if index == 6 else index)


@pytest.fixture(scope="module")
def maps():
    world, model = street_world(), ProfileModel()
    return {twin: PlaceMap.build(StreetWithTwin(world, twin), model, every_m=None) for twin in (False, True)}, model


def _query(maps) -> np.ndarray:
    return rotate_points_yaw(StreetWithTwin(street_world(), False).read_points(2), 40.0)


def test_a_place_duplicated_far_away_is_refused_with_no_pose(maps):
    pms, model = maps
    res = Localizer(pms[True], model, LocalizerConfig(k=3)).localize(_query(maps))
    assert not res.success and res.status == "not_verified"
    assert res.reason.startswith("ambiguous: place "), res.reason
    assert "place 2" in res.reason and "place 6" in res.reason and f"{FAR_M:.1f} m away" in res.reason
    assert math.isnan(res.x_m) and math.isnan(res.yaw_deg) and res.T_world_scan is None
    assert res.best_guess is not None  # the diagnostic, never the answer
    assert res.icp_tries == 2  # the sure fit, then the twin tried for the check


def test_the_same_map_without_the_twin_localizes(maps):
    pms, model = maps
    res = Localizer(pms[False], model, LocalizerConfig(k=3)).localize(_query(maps))
    assert res.success, res.reason
    assert res.candidate == 2 and abs(res.x_m - 34.0) < 0.1 and abs(res.y_m) < 0.1


def test_with_the_check_off_the_twin_map_localizes_again(maps):
    pms, model = maps
    res = Localizer(pms[True], model, LocalizerConfig(k=3, min_distinctness=0)).localize(_query(maps))
    assert res.success, res.reason
    assert res.candidate in (2, 6) and res.icp_tries == 1


def test_a_rival_is_a_far_pose_and_its_distinctness_decides():
    def at(place: int, fitness: float, x: float) -> Alignment:
        return Alignment(place, fitness, se2_to_matrix(x, 0.0, 0.0))

    best = at(1, 0.9, 0.0)
    tries = [best, at(2, 0.88, 3.0), at(3, 0.5, 40.0), at(4, 0.7, 60.0), at(5, float("nan"), 80.0)]
    assert strongest_rival(best, tries, 5.0).place == 4  # place 2 converged onto (nearly) the same pose
    assert strongest_rival(best, tries[:2], 5.0) is None
    # best explains 2/3 of the 30 % place 4 leaves unexplained, 4/5 of place 3's 50 %
    assert distinctness(best, tries[3]) == pytest.approx(2 / 3) and distinctness(best, tries[2]) == pytest.approx(0.8)
    assert ambiguity_reason(best, tries[3], 0.5) == ""
    assert ambiguity_reason(best, tries[3], 0.7).startswith("ambiguous: place 1 fits 0.90, but place 4 fits 0.70 "
                                                             "at a pose 60.0 m away (distinctness 0.67 < 0.7")
    assert ambiguity_reason(at(1, 0.6, 0.0), at(2, 0.5, 30.0), 0.5) != ""  # 0.2: the unsure look-alike's fit
    assert ambiguity_reason(at(1, 0.6, 0.0), at(2, 1.0, 30.0), 0.5) != ""  # a rival fitting better
    assert ambiguity_reason(best, None, 0.5) == "" and ambiguity_reason(best, tries[3], 0) == ""  # none; off
    with pytest.raises(ConfigError, match="min_distinctness"):
        LocalizerConfig(min_distinctness=1.5)
