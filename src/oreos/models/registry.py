"""The architectures oreos knows, by name: ``build_model(config)``.

Each entry is imported lazily, so that an architecture whose module is
missing or broken does not break the others.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

import torch

from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel, ModelConfig
from oreos.storage.validation import shown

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


OPTION_DEFAULTS: dict[str, str] = {"oreos": "DEFAULTS", "oreos-eq": "DEFAULT_EXTRA"}
"""Architecture name -> the name, in its module, of the dict of its ``ModelConfig.extra`` defaults."""
MAX_MODEL_BYTES = 1 << 30
"""A config declaring a model of more parameters and buffers than this is refused before it is built."""


def build_model(config: ModelConfig) -> DescriptorModel:
    """A freshly initialised model of ``config.arch`` built from ``config``.

    The options (``config.extra``) must be numbers, booleans or lists of them,
    of the kinds of the architecture's defaults; the model is first built on
    torch's ``meta`` device (nothing allocated) and refused if it would be
    larger than :data:`MAX_MODEL_BYTES`. Anything wrong is a :class:`ConfigError`.
    """
    cls = model_class(config.arch)
    check_options(config)
    try:
        with torch.device("meta"):
            probe = cls(config)
    except (ValueError, TypeError, RuntimeError, ZeroDivisionError, IndexError, KeyError) as exc:
        raise ConfigError(f"cannot build a {config.arch!r} model from its config: {exc}") from None
    n_bytes = sum(t.numel() * t.element_size() for t in (*probe.parameters(), *probe.buffers()))
    if n_bytes > MAX_MODEL_BYTES:
        raise ConfigError(
            f"the {config.arch!r} config declares a model of {n_bytes / 2**30:.1f} GiB, more than the "
            f"{MAX_MODEL_BYTES / 2**30:.0f} GiB oreos builds; check its sizes (extra: {config.extra})"
        )
    return cls(config)


def check_options(config: ModelConfig) -> None:
    """Refuse architecture options (``config.extra``) of the wrong kind, e.g. text for a list of channels."""
    defaults: dict[str, Any] = {}
    if config.arch in OPTION_DEFAULTS:
        module_name = ARCHS[config.arch].split(":")[0]
        defaults = getattr(importlib.import_module(module_name), OPTION_DEFAULTS[config.arch], {})
    for key, value in config.extra.items():
        problem = _kind_problem(value, defaults.get(key))
        if problem:
            raise ConfigError(f"{config.arch} model option {key!r} is {shown(value)}: {problem}")


def _kind_problem(value: Any, default: Any) -> str | None:
    """Why ``value`` cannot stand for an option whose default is ``default`` (None: it can)."""
    if isinstance(value, list):
        if default is not None and not isinstance(default, list):
            return f"expected {_kind(default)}, not a list"
        item = default[0] if isinstance(default, list) and default else None
        return next((f"item {k}: {p}" for k, p in enumerate(_kind_problem(v, item) for v in value) if p), None)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if isinstance(value, bool) and (default is None or isinstance(default, bool)):
            return None
        return f"expected {_kind(default) if default is not None else 'a number, true/false or a list of them'}"
    if not math.isfinite(value):
        return "expected a finite number"
    if isinstance(default, list):
        return f"expected {_kind(default)}"
    if isinstance(default, bool) or (type(default) is int and type(value) is not int):
        return f"expected {_kind(default)}"
    return None


def _kind(default: Any, plural: bool = False) -> str:
    if isinstance(default, list):
        inner = _kind(default[0], True) if default else "numbers"
        return f"lists of {inner}" if plural else f"a list of {inner}"
    if isinstance(default, bool):
        return "true/false values" if plural else "true or false"
    if isinstance(default, int):
        return "whole numbers" if plural else "a whole number"
    return "numbers" if plural else "a number"


def has_yaw(model: DescriptorModel) -> bool:
    """Whether a model estimates yaw (LocNet does not: ``has_yaw = False``)."""
    return bool(getattr(model, "has_yaw", True))
