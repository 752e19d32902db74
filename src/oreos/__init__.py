"""oreos: oriented LiDAR place recognition and 3-DoF metric global localization.

The main entry points are importable from the package (loaded on first use,
so ``import oreos`` stays light)::

    import oreos
    model = oreos.load_model()                        # shipped oreos-eq
    oreos.PlaceMap.build(oreos.open_dataset(path), model).save("map")
    result = oreos.Localizer.load("map").localize(oreos.read_scan("scan.bin"))
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

from oreos.errors import OreosError

_LAZY = {
    "read_scan": "oreos.io.readers",
    "open_dataset": "oreos.datasets.factory",
    "get_sensor": "oreos.sensors",
    "project": "oreos.projection",
    "PlaceMap": "oreos.mapping",
    "Localizer": "oreos.localize",
    "LocalizationResult": "oreos.localize",
    "load_model": "oreos.localize",
}

__all__ = ["OreosError", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'oreos' has no attribute {name!r}")
