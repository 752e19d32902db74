"""oreos: oriented LiDAR place recognition and 3-DoF metric global localization."""

from __future__ import annotations

__version__ = "0.1.0"

from oreos.errors import OreosError

__all__ = ["OreosError", "__version__"]
