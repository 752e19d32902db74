"""The place map: every place's descriptors, cloud and pose, its search index, on disk.

Modules, from the file format up:

- :mod:`~oreos.map.manifest`: the manifest (format, arrays, digests) and its checks;
- :mod:`~oreos.map.store`: arrays opened without reading them, folder verification;
- :mod:`~oreos.map.index`: the kNN search over ``v`` (faiss, exact or IVF);
- :mod:`~oreos.map.describe`: scans -> range images -> descriptors, as a map and a query both do;
- :mod:`~oreos.map.build`: a dataset described into a map's arrays, and the build record (local and Ray builds);
- :mod:`~oreos.map.folder`: a map's folder written whole, and opened without reading its arrays;
- :mod:`~oreos.map.place_map`: :class:`~oreos.map.place_map.PlaceMap` (build, save, load);
- :mod:`~oreos.map.ops`: ``oreos map merge | add | remove | index``.

Pictures of a map are in :mod:`oreos.plots.map`.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"PlaceMap": "oreos.map.place_map", "DescriptorIndex": "oreos.map.index"}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'oreos.map' has no attribute {name!r}")
