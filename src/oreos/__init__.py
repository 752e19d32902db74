"""oreos: oriented LiDAR place recognition and 3-DoF metric global localization.

The main entry points are importable from the package (loaded on first use,
so ``import oreos`` stays light)::

    import oreos
    model = oreos.load_model()                        # shipped oreos-eq
    oreos.PlaceMap.build(oreos.open_dataset(path), model).save("map")
    result = oreos.Localizer.load("map").localize(oreos.read_scan("scan.bin"))

The code is one package a stage, in the order the data flows (:data:`STAGES`,
lowest first; ``docs/architecture.md`` draws it): a stage imports only stages
before it, which ``tests/test_architecture.py`` checks on every import.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import sys
import types
import warnings
from typing import Any

__version__ = "0.1.0"

from oreos.errors import OreosError

STAGES: tuple[tuple[str, ...], ...] = (
    ("errors", "geometry", "log"),  # the core every stage may use
    ("storage",),  # safe output: atomic writes, output folders, checked JSON
    ("io",),  # scan file -> points (and points -> files)
    ("sensors",),  # the LiDAR: presets, sensor files, detection, points -> range image
    ("datasets",),  # sequences of scans with poses, behind one factory
    ("sim",),  # simulated worlds and scans (a dataset that is made, not read)
    ("models", "weights"),  # range image -> descriptors (v: place, w: orientation); the shipped weights
    ("baselines",),  # handcrafted and deep descriptors to compare with
    ("registration",),  # ICP; below the map, which stores clouds ready for it
    ("map",),  # the place map: descriptors, clouds, poses, index, on disk
    ("localization",),  # scan -> candidates -> yaw -> verified pose
    ("training",),  # learning the models on datasets
    ("plots",),  # pictures of maps and results
    ("evaluation",),  # benchmarks and protocols over all of the above
    ("distributed",),  # map building on a Ray cluster
    ("service",),  # localization over HTTP
    ("cli",),  # the `oreos` command
)
"""The stages in data-flow order, lowest first. A module may import its own stage and those
before it, never one after it (packages in one tuple are one stage)."""

_LAZY = {
    "read_scan": "oreos.io.readers",
    "open_dataset": "oreos.datasets.factory",
    "get_sensor": "oreos.sensors.lookup",
    "project": "oreos.sensors.projection",
    "PlaceMap": "oreos.map.place_map",
    "Localizer": "oreos.localization.localizer",
    "LocalizationResult": "oreos.localization.result",
    "LocalizerConfig": "oreos.localization.config",
    "load_model": "oreos.models.loading",
}

MOVED: dict[str, str] = {
    "oreos.atomic": "oreos.storage.atomic",
    "oreos.outputs": "oreos.storage.outputs",
    "oreos.validation": "oreos.storage.validation",
    "oreos.sensor_file": "oreos.sensors.file",
    "oreos.sensor_detect": "oreos.sensors.detect",
    "oreos.projection": "oreos.sensors.projection",
    "oreos.manifest": "oreos.map.manifest",
    "oreos.map_store": "oreos.map.store",
    "oreos.map_index": "oreos.map.index",
    "oreos.map_describe": "oreos.map.describe",
    "oreos.mapping": "oreos.map.place_map",
    "oreos.map_ops": "oreos.map.ops",
    "oreos.map_plot": "oreos.plots.map",
    "oreos.localize": "oreos.localization.localizer",
    "oreos.localizer_config": "oreos.localization.config",
    "oreos.localization_result": "oreos.localization.result",
    "oreos.scan_checks": "oreos.localization.scan_checks",
    "oreos.retrieval": "oreos.localization.retrieval",
    "oreos.verification": "oreos.localization.verification",
}
"""Module paths of release 0.1's flat layout and where they live now. Importing an old path still
works for this release, with a :class:`DeprecationWarning`; it goes in the next one."""

__all__ = ["MOVED", "STAGES", "OreosError", "__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'oreos' has no attribute {name!r}")


class _MovedLoader:
    """The loader of an old module path (the import protocol's two methods; not an ``importlib.abc.Loader``
    subclass, whose import costs start-up time)."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.target}; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        new = importlib.import_module(self.target)
        module = types.ModuleType(spec.name, new.__doc__)
        module.__dict__.update({k: v for k, v in vars(new).items() if not k.startswith("__")})  # a thin re-export
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        return None


class _MovedFinder:
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        new = MOVED.get(fullname)
        return None if new is None else importlib.util.spec_from_loader(fullname, _MovedLoader(new))


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedFinder())
