"""A model's configuration (:class:`ModelConfig`): what rebuilds it and feeds it, stored with its weights.

Torch-free, so that the inference runtime (:mod:`oreos.models.onnx_runtime`) and the map and
localization stages can read a model's description without importing torch; the torch model
class is :class:`oreos.models.base.DescriptorModel`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from oreos.errors import ConfigError
from oreos.storage.validation import shown


@dataclass
class ModelConfig:
    """Everything needed to rebuild a model and feed it (stored with the weights)."""

    arch: str
    sensor: str = "hdl64"
    rows: int = 64
    cols: int = 900
    max_range_m: float = 80.0
    place_dim: int = 64
    orient_dim: int = 64
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, source: str = "model config") -> ModelConfig:
        """A config from its stored dict; a field missing, unknown or of the wrong type
        (text for a number, a bool for an int, a non-positive size) is a :class:`ConfigError`."""
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: must be a mapping of field: value, got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in d if k not in names)
        if unknown:
            raise ConfigError(f"{source}: unknown field(s) {unknown}; known: {sorted(names)}")
        if "arch" not in d:
            raise ConfigError(f"{source}: lacks the field 'arch'")
        for name, value in d.items():
            problem = _field_problem(name, value)
            if problem:
                raise ConfigError(f"{source}: {name} {problem}, got {shown(value)}")
        return cls(**d)


_INT_FIELDS = ("rows", "cols", "place_dim", "orient_dim")


def _field_problem(name: str, value: Any) -> str | None:
    """What is wrong with ``value`` for the :class:`ModelConfig` field ``name`` (None: fine)."""
    if name in ("arch", "sensor"):
        return None if isinstance(value, str) else "must be text"
    if name in _INT_FIELDS:
        return None if type(value) is int and 1 <= value <= 1 << 20 else "must be a whole number in 1..2**20"
    if name == "max_range_m":
        ok = type(value) in (int, float) and math.isfinite(value) and value > 0
        return None if ok else "must be a positive number"
    if name == "extra":
        return None if isinstance(value, dict) and all(isinstance(k, str) for k in value) else "must be a mapping"
    return None
