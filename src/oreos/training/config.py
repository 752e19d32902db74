"""The training config: :class:`TrainConfig`, read from a YAML file and CLI overrides.

Every malformed value is one :class:`~oreos.errors.ConfigError` naming the
source (the file, or the CLI option of an override) and the field.

Every number has bounds a real run can use, so that no value reaches numpy,
torch or the sampler to overflow there or to hang a run before its first line
of output; floats must be finite (NaN and +-inf are refused):

* ``seed``: ``0 <= seed < 2**32``, what every seeding of numpy and torch takes;
* ``threads``: 1 to :data:`MAX_THREADS` (256);
* ``batch_size``: 1 to :data:`MAX_BATCH_SIZE` (1024 triplets: 3072 range images a step);
* ``epochs``, ``stage2_start_epoch``, ``lr_milestones``: up to :data:`MAX_EPOCHS` (10,000; a stage 2
  start or a milestone at or after ``epochs`` never comes);
* ``steps_per_epoch``, ``checkpoint_every_steps``: up to :data:`MAX_STEPS` (1,000,000);
* ``val_max_queries``: up to :data:`MAX_VAL_QUERIES` (100,000);
* ``image_rows``, ``image_cols``: those of a sensor file (:mod:`oreos.sensors.file`), 2048 and 16384;
* ``place_dim``, ``orient_dim``: up to :data:`MAX_DESCRIPTOR_DIM` (4096);
* ``margin``: up to 4 (descriptors are unit vectors: ``d_p^2 - d_n^2`` lies in [-4, 4] and
  ``d`` in [0, 2], so a larger margin is never met); ``aligned_margin``: up to 2 (correlations
  lie in [-1, 1]);
* ``yaw_weight``, ``aligned_weight``: 0 to :data:`MAX_LOSS_WEIGHT` (100);
* ``lr``: above 0, up to :data:`MAX_LR` (1); ``lr_gamma``: above 0, up to 1;
* ``positive_radius_m``, ``val_radius_m``: above 0, up to :data:`MAX_PLACE_RADIUS_M` (100 m: a place);
* ``hard_negative_ring_m``, ``val_query_spacing_m``: 0 to :data:`MAX_DISTANCE_M` (1000 m);
* the probabilities and ``hard_negative_fraction``: 0 to 1.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from oreos.errors import ConfigError, OreosError
from oreos.models.config import ModelConfig
from oreos.sensors.lookup import get_sensor
from oreos.training.augment import KINDS as DAMAGE_KINDS
from oreos.training.run_files import read_yaml_config

from oreos.training.limits import (  # noqa: F401 (re-exported: the bounds live where the CLI reads them cheaply)
    MAX_BATCH_SIZE,
    MAX_DESCRIPTOR_DIM,
    MAX_DISTANCE_M,
    MAX_EPOCHS,
    MAX_LOSS_WEIGHT,
    MAX_LR,
    MAX_PLACE_RADIUS_M,
    MAX_STEPS,
    MAX_THREADS,
    MAX_VAL_QUERIES,
    SEED_END,
)

Epoch = Annotated[int, Field(ge=0, le=MAX_EPOCHS)]
RingRadius = Annotated[float, Field(ge=0, le=MAX_DISTANCE_M)]
Probability = Annotated[float, Field(ge=0, le=1)]


class TrainConfig(BaseModel):
    """Everything a training run depends on (YAML file, CLI overrides)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    arch: str = "oreos"
    sensor: str = "hdl64"
    image_rows: int | None = Field(None, ge=1, le=2048)
    """Range-image rows (default: the sensor preset's)."""
    image_cols: int | None = Field(None, ge=1, le=16384)
    """Range-image columns (default: the sensor preset's)."""
    place_dim: int = Field(64, ge=1, le=MAX_DESCRIPTOR_DIM)
    orient_dim: int = Field(64, ge=1, le=MAX_DESCRIPTOR_DIM)
    arch_options: dict[str, Any] = Field(default_factory=dict)
    """Architecture hyper-parameters, ``ModelConfig.extra`` (e.g. channels, pools)."""
    loss: Literal["triplet", "contrastive"] = "triplet"
    margin: float = Field(0.5, gt=0, le=4)
    yaw_weight: float = Field(1.0, ge=0, le=MAX_LOSS_WEIGHT)
    """Weight of the orientation loss (the paper: 1); 0, or a model without yaw, trains the place loss only."""
    positive_radius_m: float = Field(1.5, gt=0, le=MAX_PLACE_RADIUS_M)
    hard_negative_ring_m: tuple[RingRadius, RingRadius] = (2.0, 5.0)
    stage2_start_epoch: Epoch = 5
    """First epoch (0-based) of stage 2, the hard negatives."""
    hard_negative_fraction: Probability = 1.0
    """Stage 2: share of each batch whose negative comes from the hard ring (the paper: all)."""
    same_world_negative_prob: Probability = 0.0
    """Probability that a random (stage-1) negative is drawn from the anchor's own world, not the whole pool."""
    cross_session_prob: Probability = 0.5
    """Probability of taking the positive from another session of the same world, when there is one."""
    augment_yaw: bool = True
    damage_prob: Probability = 0.0
    """Probability that an anchor image is damaged (:mod:`oreos.training.augment`: drop, sector, rings, noise, crop)."""
    damage_kinds: list[str] = Field(default_factory=lambda: list(DAMAGE_KINDS))
    aligned_weight: float = Field(0.0, ge=0, le=MAX_LOSS_WEIGHT)
    """Weight of the aligned place loss: a triplet hinge on the peak circular correlation of ``w``
    (the similarity the re-ranking of :mod:`oreos.localization.retrieval` uses); 0: off. Needs a model with ``correlation``."""
    aligned_margin: float = Field(0.1, gt=0, le=2)
    batch_size: int = Field(16, ge=1, le=MAX_BATCH_SIZE)
    lr: float = Field(0.001, gt=0, le=MAX_LR)
    lr_milestones: list[Epoch] = Field(default_factory=list, max_length=MAX_EPOCHS)
    """Epochs (0-based) from which the learning rate is multiplied by ``lr_gamma`` once more (none: constant)."""
    lr_gamma: float = Field(0.1, gt=0, le=1)
    seed: int = Field(0, ge=0, lt=SEED_END)
    epochs: int = Field(10, ge=1, le=MAX_EPOCHS)
    steps_per_epoch: int = Field(200, ge=1, le=MAX_STEPS)
    checkpoint_every_steps: int = Field(50, ge=1, le=MAX_STEPS)
    threads: int = Field(1, ge=1, le=MAX_THREADS)
    device: str = "cpu"
    val_radius_m: float = Field(1.5, gt=0, le=MAX_PLACE_RADIUS_M)
    """A retrieved map scan within this distance of the query counts as correct."""
    val_query_spacing_m: float = Field(3.0, ge=0, le=MAX_DISTANCE_M)
    val_max_queries: int = Field(300, ge=1, le=MAX_VAL_QUERIES)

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


def _format_validation(source: str, exc: ValidationError, options: Mapping[str, str] | None = None) -> str:
    """One line: ``source: field: why; ...``, where a field given by a CLI option is ``--option: why``."""
    options = options or {}
    in_source, by_option = [], []
    for e in exc.errors():
        loc = [str(x) for x in e["loc"]]
        if loc and loc[0] in options:
            by_option.append(options[loc[0]] + "".join(f"[{x}]" for x in loc[1:]) + f": {e['msg']}")
        else:
            in_source.append(f"{'.'.join(loc) or '(config)'}: {e['msg']}")
    return "; ".join(([f"{source}: " + "; ".join(in_source)] if in_source else []) + by_option)


def make_config(values: dict[str, Any], source: str = "config", options: Mapping[str, str] | None = None) -> TrainConfig:
    """A :class:`TrainConfig` from a dict, with a :class:`ConfigError` naming ``source`` and the field.

    ``options``: the fields that came from CLI options, and the options' names (an error names those).
    """
    try:
        return TrainConfig(**values)
    except ValidationError as exc:
        raise ConfigError(_format_validation(source, exc, options)) from None


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a YAML training config (or the defaults) and apply CLI overrides (None values are skipped).

    An override is checked as a value of the file would be; an error in it names its option
    (``steps_per_epoch`` -> ``--steps-per-epoch``).
    """
    values: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        values.update(read_yaml_config(path))
    options: dict[str, str] = {}
    for k, v in (overrides or {}).items():
        if v is not None:
            values[k] = v
            options[k] = "--" + k.replace("_", "-")
    return make_config(values, source, options)
