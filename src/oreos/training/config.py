"""The training config: :class:`TrainConfig`, read from a YAML file and CLI overrides.

Every malformed value is one :class:`~oreos.errors.ConfigError` naming the
source (the file) and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from oreos.errors import ConfigError, OreosError
from oreos.models.base import ModelConfig
from oreos.sensors.lookup import get_sensor
from oreos.training.augment import KINDS as DAMAGE_KINDS
from oreos.training.run_files import read_yaml_config

class TrainConfig(BaseModel):
    """Everything a training run depends on (YAML file, CLI overrides)."""

    model_config = ConfigDict(extra="forbid")

    arch: str = "oreos"
    sensor: str = "hdl64"
    image_rows: int | None = Field(None, ge=1)
    """Range-image rows (default: the sensor preset's)."""
    image_cols: int | None = Field(None, ge=1)
    """Range-image columns (default: the sensor preset's)."""
    place_dim: int = Field(64, ge=1)
    orient_dim: int = Field(64, ge=1)
    arch_options: dict[str, Any] = Field(default_factory=dict)
    """Architecture hyper-parameters, ``ModelConfig.extra`` (e.g. channels, pools)."""
    loss: Literal["triplet", "contrastive"] = "triplet"
    margin: float = Field(0.5, gt=0)
    yaw_weight: float = Field(1.0, ge=0)
    """Weight of the orientation loss (the paper: 1); 0, or a model without yaw, trains the place loss only."""
    positive_radius_m: float = Field(1.5, gt=0)
    hard_negative_ring_m: tuple[float, float] = (2.0, 5.0)
    stage2_start_epoch: int = Field(5, ge=0)
    """First epoch (0-based) of stage 2, the hard negatives."""
    hard_negative_fraction: float = Field(1.0, ge=0, le=1)
    """Stage 2: share of each batch whose negative comes from the hard ring (the paper: all)."""
    same_world_negative_prob: float = Field(0.0, ge=0, le=1)
    """Probability that a random (stage-1) negative is drawn from the anchor's own world, not the whole pool."""
    cross_session_prob: float = Field(0.5, ge=0, le=1)
    """Probability of taking the positive from another session of the same world, when there is one."""
    augment_yaw: bool = True
    damage_prob: float = Field(0.0, ge=0, le=1)
    """Probability that an anchor image is damaged (:mod:`oreos.training.augment`: drop, sector, rings, noise, crop)."""
    damage_kinds: list[str] = Field(default_factory=lambda: list(DAMAGE_KINDS))
    aligned_weight: float = Field(0.0, ge=0)
    """Weight of the aligned place loss: a triplet hinge on the peak circular correlation of ``w``
    (the similarity the re-ranking of :mod:`oreos.localization.retrieval` uses); 0: off. Needs a model with ``correlation``."""
    aligned_margin: float = Field(0.1, gt=0)
    batch_size: int = Field(16, ge=1)
    lr: float = Field(0.001, gt=0)
    lr_milestones: list[int] = Field(default_factory=list)
    """Epochs (0-based) from which the learning rate is multiplied by ``lr_gamma`` once more (none: constant)."""
    lr_gamma: float = Field(0.1, gt=0, le=1)
    seed: int = 0
    epochs: int = Field(10, ge=1)
    steps_per_epoch: int = Field(200, ge=1)
    checkpoint_every_steps: int = Field(50, ge=1)
    threads: int = Field(1, ge=1)
    device: str = "cpu"
    val_radius_m: float = Field(1.5, gt=0)
    """A retrieved map scan within this distance of the query counts as correct."""
    val_query_spacing_m: float = Field(3.0, ge=0)
    val_max_queries: int = Field(300, ge=1)

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        lo, hi = self.hard_negative_ring_m
        if not 0 <= lo < hi:
            raise ValueError(f"hard_negative_ring_m must be (inner, outer) with 0 <= inner < outer, got {self.hard_negative_ring_m}")
        if lo < self.positive_radius_m:
            raise ValueError(f"hard_negative_ring_m inner radius {lo} must not be inside positive_radius_m {self.positive_radius_m}")
        return self

    def model_cfg(self) -> ModelConfig:
        try:
            s = get_sensor(self.sensor)
        except OreosError as exc:
            raise ConfigError(f"sensor: {exc}") from None
        return ModelConfig(arch=self.arch, sensor=s.name, rows=self.image_rows or s.rows,
                           cols=self.image_cols or s.cols, max_range_m=s.max_range_m,
                           place_dim=self.place_dim, orient_dim=self.orient_dim, extra=dict(self.arch_options))


def _format_validation(source: str, exc: ValidationError) -> str:
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(config)"
        parts.append(f"{loc}: {e['msg']}")
    return f"{source}: " + "; ".join(parts)


def make_config(values: dict[str, Any], source: str = "config") -> TrainConfig:
    """A :class:`TrainConfig` from a dict, with a :class:`ConfigError` naming ``source`` and the field."""
    try:
        return TrainConfig(**values)
    except ValidationError as exc:
        raise ConfigError(_format_validation(source, exc)) from None


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a YAML training config (or the defaults) and apply CLI overrides (None values are skipped)."""
    values: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        values.update(read_yaml_config(path))
    for k, v in (overrides or {}).items():
        if v is not None:
            values[k] = v
    return make_config(values, source)
