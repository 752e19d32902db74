"""Model weights on disk: a ``.safetensors`` file plus a JSON sidecar.

``NAME.safetensors`` holds the tensors of ``model.state_dict()`` (no pickle is
ever read: loading goes through :func:`safetensors.torch.load`). ``NAME.json``
holds what is needed to use them: the architecture, its
:class:`~oreos.models.base.ModelConfig`, the sensor preset, the image size,
the input normalisation, what it was trained on, the format and oreos
versions, and the SHA-256 of the tensor file (a truncated or corrupt file
fails loudly instead of loading garbage).
"""

from __future__ import annotations

import hashlib
import logging
import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

from oreos import __version__
from oreos.storage.atomic import FORMAT_VERSION, atomic_write_bytes, atomic_write_json
from oreos.errors import ConfigError, OreosError, WeightsError
from oreos.models.config import ModelConfig
from oreos.storage.validation import is_sha256, parse_json, read_json, shown

if TYPE_CHECKING:
    import torch

    from oreos.models.base import DescriptorModel

log = logging.getLogger(__name__)

WEIGHTS_FORMAT = "oreos-weights"
NORMALISATION = "range_m / max_range_m through uint16 (oreos.sensors.projection.normalize_range), empty pixels 0"


def weight_paths(path: str | Path) -> tuple[Path, Path]:
    """``(NAME.safetensors, NAME.json)`` for a path given with either suffix or none."""
    path = Path(path)
    if path.suffix in (".safetensors", ".json"):
        path = path.with_suffix("")
    return path.with_name(path.name + ".safetensors"), path.with_name(path.name + ".json")


def _sensor_info(name: str) -> dict[str, Any]:
    from oreos.sensors.lookup import get_sensor

    try:
        s = get_sensor(name)
    except OreosError:
        return {"name": name}
    return {"name": s.name, "rows": s.rows, "cols": s.cols, "fov_up_deg": s.fov_up_deg,
            "fov_down_deg": s.fov_down_deg, "max_range_m": s.max_range_m}


def state_tensors(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The model's state as contiguous CPU tensors (what safetensors needs)."""
    return {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}


def save_weights(model: DescriptorModel, path: str | Path, meta: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``model`` to ``NAME.safetensors`` + ``NAME.json``; returns both paths.

    ``meta`` is stored in the sidecar; its ``"training"`` entry (data, seeds,
    epochs, validation figures) is kept under ``training_data``.
    """
    from safetensors.torch import save

    if getattr(model, "fused", False):
        raise WeightsError("cannot save a model fused for inference (fuse_for_inference changed its layers)")
    config: ModelConfig = model.config
    st_path, json_path = weight_paths(path)
    tensors = state_tensors(model)
    header_meta = {"format": WEIGHTS_FORMAT, "format_version": str(FORMAT_VERSION), "arch": config.arch}
    data = save(tensors, metadata=header_meta)
    meta = dict(meta or {})
    sidecar = {
        "format": WEIGHTS_FORMAT,
        "format_version": FORMAT_VERSION,
        "oreos_version": __version__,
        "arch": config.arch,
        "model_config": config.to_dict(),
        "sensor": _sensor_info(config.sensor),
        "image_size": [config.rows, config.cols],
        "normalisation": {"method": NORMALISATION, "max_range_m": config.max_range_m},
        "training_data": meta.pop("training", None),
        "meta": meta,
        "weights_file": st_path.name,
        "weights_sha256": hashlib.sha256(data).hexdigest(),
        "weights_bytes": len(data),
        "num_parameters": int(sum(p.numel() for p in model.parameters())),
    }
    atomic_write_bytes(st_path, data)
    atomic_write_json(json_path, sidecar)
    return st_path, json_path


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """The parsed JSON sidecar of a weights file (validated)."""
    st_path, json_path = weight_paths(path)
    if not json_path.is_file():
        raise WeightsError(f"weights description {json_path} not found (it must sit beside {st_path.name})")
    info = read_json(json_path, WeightsError)
    if not isinstance(info, dict) or info.get("format") != WEIGHTS_FORMAT:
        raise WeightsError(f"{json_path} is not an oreos weights description (format != {WEIGHTS_FORMAT!r})")
    version = info.get("format_version")
    if type(version) is not int or not 1 <= version <= FORMAT_VERSION:
        raise WeightsError(f"{json_path} has format version {shown(version, 40)}; this oreos reads versions 1..{FORMAT_VERSION}")
    for key in ("arch", "model_config", "weights_sha256"):
        if key not in info:
            raise WeightsError(f"{json_path} lacks the field {key!r}")
    if not isinstance(info["arch"], str):
        raise WeightsError(f"{json_path}: arch must be text, got {type(info['arch']).__name__}")
    if not is_sha256(info["weights_sha256"]):
        # null or anything else must not switch the integrity check of the tensors off
        raise WeightsError(f"{json_path}: weights_sha256 must be the SHA-256 of {st_path.name} (64 hex digits), "
                           f"got {str(info['weights_sha256'])[:70]!r}")
    return info


def _header_metadata(data: bytes, st_path: Path) -> dict[str, str]:
    if len(data) < 8:
        raise WeightsError(f"weights file {st_path} is truncated ({len(data)} bytes)")
    (n,) = struct.unpack("<Q", data[:8])
    if n > len(data) - 8:
        raise WeightsError(f"weights file {st_path} is truncated or not a safetensors file (header of {n} bytes)")
    header = parse_json(data[8 : 8 + n], f"weights file {st_path}: its safetensors header", WeightsError)
    meta = header.get("__metadata__", {}) if isinstance(header, dict) else None
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise WeightsError(f"weights file {st_path} is corrupt: its safetensors header is not a table of tensors")
    return meta


def read_tensors(
    path: str | Path, expected_sha256: str | None = None
) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Load the tensors and header metadata of a safetensors file, unpickling nothing."""
    from safetensors.torch import load

    st_path, _ = weight_paths(path)
    if not st_path.is_file():
        raise WeightsError(f"weights file {st_path} not found")
    try:
        data = st_path.read_bytes()
    except OSError as exc:
        raise WeightsError(f"weights file {st_path}: cannot read the file ({exc.strerror or exc})") from None
    if expected_sha256 is not None and hashlib.sha256(data).hexdigest() != expected_sha256:
        raise WeightsError(
            f"weights file {st_path} is corrupt or truncated: its SHA-256 does not match {st_path.with_suffix('.json').name}"
        )
    header_meta = _header_metadata(data, st_path)
    try:
        return load(data), header_meta
    except Exception as exc:  # safetensors raises its own SafetensorError
        raise WeightsError(f"weights file {st_path} is corrupt or truncated: {exc}") from None


def load_weights(
    path: str | Path,
    *,
    arch: str | None = None,
    device: str | torch.device = "cpu",
    for_inference: bool = True,
) -> DescriptorModel:
    """Rebuild a model from ``NAME.safetensors`` + ``NAME.json``.

    ``arch``: if given, a file of another architecture is refused. With
    ``for_inference`` (default) the model is in eval mode and, where the
    architecture supports it, fused for speed (``fuse_for_inference``); pass
    ``False`` to get a trainable model.
    """
    from oreos.models.registry import build_model

    st_path, json_path = weight_paths(path)
    if not st_path.is_file():
        raise WeightsError(f"weights file {st_path} not found")
    info = read_sidecar(st_path)
    if arch is not None and info["arch"] != arch:
        raise WeightsError(f"weights file {st_path} holds a {info['arch']!r} model, not {arch!r}")
    tensors, header_meta = read_tensors(st_path, info["weights_sha256"])
    header_arch = header_meta.get("arch")
    if header_arch is not None and header_arch != info["arch"]:
        raise WeightsError(f"{st_path} holds a {header_arch!r} model but {json_path.name} says {info['arch']!r}")
    try:
        config = ModelConfig.from_dict(info["model_config"], f"{json_path}: model_config")
    except ConfigError as exc:
        raise WeightsError(str(exc)) from None
    if config.arch != info["arch"]:
        raise WeightsError(f"{json_path}: model_config.arch {config.arch!r} differs from arch {info['arch']!r}")
    try:
        model = build_model(config)
    except OreosError as exc:
        raise WeightsError(f"cannot rebuild the model of {st_path}: {exc}") from None
    load_state(model, tensors, st_path)
    model.to(device)
    model.eval()
    if for_inference and hasattr(model, "fuse_for_inference"):
        model.fuse_for_inference()
    model.weights_info = info  # type: ignore[attr-defined]
    return model


def load_state(model: torch.nn.Module, tensors: dict[str, torch.Tensor], source: Path | str) -> None:
    """``model.load_state_dict(tensors)`` with a :class:`WeightsError` naming ``source`` on mismatch."""
    own = model.state_dict()
    missing = sorted(set(own) - set(tensors))
    unexpected = sorted(set(tensors) - set(own))
    if missing or unexpected:
        raise WeightsError(
            f"{source} does not fit the {getattr(getattr(model, 'config', None), 'arch', type(model).__name__)!r} model: "
            f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, unexpected {unexpected[:5]}"
            f"{'...' if len(unexpected) > 5 else ''}"
        )
    for k, v in tensors.items():
        if tuple(v.shape) != tuple(own[k].shape):
            raise WeightsError(f"{source}: tensor {k!r} has shape {tuple(v.shape)}, the model needs {tuple(own[k].shape)}")
    model.load_state_dict(tensors, strict=True)


def default_weights_path(arch: str = "oreos") -> Path:
    """Where the shipped weights of ``arch`` live inside the package (a folder of files, as safetensors and
    ONNX Runtime read them; not ``importlib.resources``, whose import costs start-up time)."""
    import oreos.weights

    return Path(oreos.weights.__file__).parent / f"{arch}.safetensors"


def load_default(arch: str = "oreos", *, device: str | torch.device = "cpu", for_inference: bool = True) -> DescriptorModel:
    """The shipped default model of ``arch`` (``src/oreos/weights/<arch>.safetensors``)."""
    path = default_weights_path(arch)
    if not path.is_file():
        raise WeightsError(f"no shipped weights for architecture {arch!r} (expected {path})")
    return load_weights(path, arch=arch, device=device, for_inference=for_inference)
