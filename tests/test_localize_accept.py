"""When a fit ends the search: at once from ``sure_fitness``, after its round of candidates from ``accept_fitness``
(the best fit of the round wins), never below ``min_fitness``. ICP is replaced by a scripted one (the slide and
ambiguity checks off: they are tested on their own)."""

from __future__ import annotations

import numpy as np
import pytest
from localize_helpers import ProfileModel, StreetDataset, street_world

import oreos.localization.localizer as localize_mod
from oreos.errors import ConfigError
from oreos.localization.localizer import Localizer, LocalizerConfig
from oreos.map.place_map import PlaceMap
from oreos.registration import RegistrationResult


@pytest.fixture(scope="module")
def street():
    ds = StreetDataset(street_world(), n=6)
    model = ProfileModel()
    return ds, PlaceMap.build(ds, model, every_m=None), model


def _scripted(monkeypatch, fits: list[float]) -> list[int]:
    """ICP answers ``fits`` in call order (the identity alignment each time); returns the list of tries made."""
    tries: list[int] = []

    def fake_register(target, source, T0, config):
        i = len(tries)
        tries.append(i)
        return RegistrationResult(np.eye(4) @ T0, fits[min(i, len(fits) - 1)], 0.1, 5, True, 100, 100, 1.0)

    monkeypatch.setattr(localize_mod, "register", fake_register)
    return tries


def test_a_sure_fit_ends_the_search_at_once(street, monkeypatch):
    ds, pm, model = street
    tries = _scripted(monkeypatch, [0.9, 0.95])
    res = Localizer(pm, model, LocalizerConfig(k=3, max_slide_ratio=0, min_distinctness=0)).localize(ds.read_points(2))
    assert res.success and res.fitness == 0.9 and len(tries) == 1 and res.icp_tries == 1


def test_an_unsure_fit_lets_the_round_finish_and_the_best_of_it_wins(street, monkeypatch):
    ds, pm, model = street
    tries = _scripted(monkeypatch, [0.66, 0.88, 0.6, 0.99])
    res = Localizer(pm, model, LocalizerConfig(k=3, max_slide_ratio=0, min_distinctness=0)).localize(ds.read_points(2))
    # round 1: the 3 candidates' own yaw estimates; 0.88 is sure and ends it at the second try
    assert res.success and res.fitness == 0.88 and len(tries) == 2
    assert res.candidate == res.candidates[1].index
    tries = _scripted(monkeypatch, [0.66, 0.6, 0.62, 0.99])
    res = Localizer(pm, model, LocalizerConfig(k=3, max_slide_ratio=0, min_distinctness=0)).localize(ds.read_points(2))
    # no sure fit in round 1: all 3 tried, the best (0.66, the first) wins; round 2 (the 0.99) is not tried
    assert res.success and res.fitness == 0.66 and len(tries) == 3 and res.candidate == res.candidates[0].index


def test_the_old_behaviour_is_a_sure_fitness_at_the_accept_fitness(street, monkeypatch):
    ds, pm, model = street
    tries = _scripted(monkeypatch, [0.66, 0.88])
    cfg = LocalizerConfig(k=3, max_slide_ratio=0, min_distinctness=0, sure_fitness=0.55)
    res = Localizer(pm, model, cfg).localize(ds.read_points(2))
    assert res.fitness == 0.66 and len(tries) == 1
    with pytest.raises(ConfigError, match="accept_fitness <= sure_fitness"):
        LocalizerConfig(accept_fitness=0.8, sure_fitness=0.7)
