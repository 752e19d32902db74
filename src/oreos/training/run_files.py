"""The files a training run reads back: its YAML config and its ``checkpoint.json``.

Either, malformed (not UTF-8 text, not YAML/JSON, nested too deep, a field
missing or of the wrong type, a tensors file outside the run folder, no
SHA-256 of the tensors), is one :class:`~oreos.errors.ConfigError` /
:class:`~oreos.errors.WeightsError` naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field

from oreos.errors import ConfigError, WeightsError
from oreos.storage.validation import MAX_JSON_BYTES, FileName, Sha256, read_json, validate

CHECKPOINT_FORMAT = "oreos-checkpoint"
Step = Annotated[int, Field(ge=0)]


class CheckpointMeta(BaseModel):
    """What :func:`oreos.training.checkpoint.load_checkpoint` and the resume need of ``checkpoint.json``."""

    model_config = ConfigDict(strict=True, extra="allow")
    format: Literal["oreos-checkpoint"]
    format_version: Annotated[int, Field(ge=1)]
    tensors_file: FileName
    tensors_sha256: Sha256
    param_groups: list[dict[str, Any]]
    config: dict[str, Any]
    epoch: Step
    step: Step
    global_step: Step
    history: list[dict[str, Any]]
    sums: dict[str, float]
    best: dict[str, Any] | None = None


def read_checkpoint_meta(json_path: Path) -> dict[str, Any]:
    """The checked progress record ``checkpoint.json`` of a run folder."""
    meta = read_json(json_path, WeightsError)
    if not isinstance(meta, dict) or meta.get("format") != CHECKPOINT_FORMAT:
        raise WeightsError(f"{json_path} is not an oreos checkpoint")
    validate(CheckpointMeta, meta, WeightsError, f"checkpoint {json_path}")
    return meta


def read_yaml_config(path: Path) -> dict[str, Any]:
    """The ``option: value`` mapping of a YAML training config (empty for an empty file)."""
    if not path.is_file():
        raise ConfigError(f"config file {path} not found")
    try:
        if path.stat().st_size > MAX_JSON_BYTES:
            raise ConfigError(f"config file {path} is too large for a training config")
        text = path.read_bytes().decode("utf-8")
        loaded = yaml.safe_load(text)
    except OSError as exc:
        raise ConfigError(f"config file {path}: cannot read the file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not a text file (not UTF-8); a config is YAML text") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path} is not valid YAML: {' '.join(str(exc).split())}") from None
    except RecursionError:
        raise ConfigError(f"config file {path}: YAML nested too deep") from None
    if loaded is None:
        return {}
    if not isinstance(loaded, dict):
        raise ConfigError(f"config file {path} must hold a mapping of option: value, got {type(loaded).__name__}")
    odd = [k for k in loaded if not isinstance(k, str)]
    if odd:
        raise ConfigError(f"config file {path}: option names must be text, got {odd[0]!r}")
    return loaded
