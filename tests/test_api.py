"""The package-level API: the names the README promises resolve to the real objects."""

from __future__ import annotations

import subprocess
import sys

import pytest

import oreos


def test_lazy_names_resolve():
    from oreos.localization.localizer import Localizer, load_model
    from oreos.map.place_map import PlaceMap

    assert oreos.Localizer is Localizer and oreos.PlaceMap is PlaceMap and oreos.load_model is load_model
    assert set(oreos.__all__) >= {"read_scan", "open_dataset", "project", "PlaceMap", "Localizer", "load_model"}
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        oreos.nope  # noqa: B018


def test_import_oreos_does_not_load_torch():
    code = "import sys, oreos; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
