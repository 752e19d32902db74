"""The architectures oreos knows, by name: ``build_model(config)``.

Each entry is imported lazily, so that an architecture whose module is
missing or broken does not break the others.
"""

from __future__ import annotations

import importlib

from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel, ModelConfig

ARCHS: dict[str, str] = {
    "oreos": "oreos.models.oreos:OreosNet",
    "oreos-eq": "oreos.models.oreos_eq:OreosEq",
    "locnet": "oreos.models.locnet:LocNet",
}
"""Architecture name -> ``module:class`` of its :class:`DescriptorModel`."""


def model_class(arch: str) -> type[DescriptorModel]:
    """The model class of ``arch`` (imported on first use)."""
    try:
        target = ARCHS[arch]
    except KeyError:
        raise ConfigError(f"unknown architecture {arch!r}; choose one of: {', '.join(ARCHS)}") from None
    module_name, cls_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"architecture {arch!r} is not available: cannot import {module_name} ({exc})") from exc
    try:
        return getattr(module, cls_name)
    except AttributeError:
        raise ConfigError(f"architecture {arch!r} is not available: {module_name} has no {cls_name}") from None


def build_model(config: ModelConfig) -> DescriptorModel:
    """A freshly initialised model of ``config.arch`` built from ``config``."""
    return model_class(config.arch)(config)


def has_yaw(model: DescriptorModel) -> bool:
    """Whether a model estimates yaw (LocNet does not: ``has_yaw = False``)."""
    return bool(getattr(model, "has_yaw", True))
