"""Localization: one scan -> candidate places -> yaw -> a verified pose, or an honest failure.

Modules, in the order a query goes through them:

- :mod:`~oreos.localization.config`: :class:`~oreos.localization.config.LocalizerConfig`;
- :mod:`~oreos.localization.scan_checks`: is this scan fit for this map's sensor and model;
- :mod:`~oreos.localization.retrieval`: kNN over ``v``, re-ranked by ``w``'s correlation;
- :mod:`~oreos.localization.verification`: when an ICP alignment counts (fit, slide, rivals);
- :mod:`~oreos.localization.result`: :class:`~oreos.localization.result.LocalizationResult`;
- :mod:`~oreos.localization.localizer`: :class:`~oreos.localization.localizer.Localizer`, the pipeline.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "Localizer": "oreos.localization.localizer",
    "LocalizerConfig": "oreos.localization.config",
    "LocalizationResult": "oreos.localization.result",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'oreos.localization' has no attribute {name!r}")
